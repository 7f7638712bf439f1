"""How the ``oracle`` method acts: the hierarchical policy with the demo's stage-end keypoints as its sub-goals."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from dexcraft_pb.demos.dataset import DemoDataset, subgoal_rule
from dexcraft_pb.demos.subgoals import stage_end_frames
from dexcraft_pb.errors import DexcraftError
from learning.policies.goal_diffusion import GoalDiffusionPolicy
from learning.policies.hierarchical import HierarchicalPolicy
from learning.policies.registry import ActOptions


class OracleFactory:
    """Picklable policy factory for ``learning.eval.rollout.evaluate``: ``RUN/low`` + the demos in ``options``."""

    def __init__(self, run: str, task: str, options: ActOptions) -> None:
        if options.demos is None:
            raise DexcraftError("the oracle method needs demos with ground-truth sub-goals (--oracle DEMOS)")
        self.run, self.task, self.options = run, task, options

    def __call__(self, env: Any) -> OraclePolicy:
        torch.set_num_threads(1)
        low = GoalDiffusionPolicy.from_run(Path(self.run) / "low", task=self.task, device=self.options.device)
        assert self.options.demos is not None
        return OraclePolicy(low, self.options.demos, execute_steps=self.options.execute_steps,
                            rule=self.options.oracle_rule)


class OraclePolicy(HierarchicalPolicy):
    """The hierarchical policy fed the ground-truth sub-goals of the demo recorded from the same seed."""

    def __init__(self, low: GoalDiffusionPolicy, demos: str, execute_steps: int | None = None,
                 rule: str = "reach") -> None:
        dataset = DemoDataset(demos)
        by_seed = {}
        for index, seed in enumerate(dataset.meta["seeds"]):
            td = dataset.trajectory(index)
            frames = stage_end_frames(td["stage"].numpy(), subgoal_rule(dataset.meta), td["tool_pose"].numpy(),
                                      td["goal_pose"].numpy())
            by_seed[int(seed)] = td["hand_kp"].numpy()[frames]
        super().__init__(low, oracle=by_seed, execute_steps=execute_steps, oracle_rule=rule)
