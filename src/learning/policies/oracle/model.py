"""How the ``oracle`` method acts: the hierarchical policy with the demo's stage-end keypoints as its sub-goals."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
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
        return OraclePolicy(low, self.options.demos, env, execute_steps=self.options.execute_steps,
                            rule=self.options.oracle_rule)


class OraclePolicy:
    """The hierarchical policy fed the ground-truth sub-goals of the demo recorded from the same seed."""

    def __init__(self, low: GoalDiffusionPolicy, demos: str, env: Any, execute_steps: int | None = None,
                 rule: str = "reach") -> None:
        self.low, self.env, self.execute_steps, self.rule = low, env, execute_steps, rule
        dataset = DemoDataset(demos)
        self.by_seed = {}
        for index, seed in enumerate(dataset.meta["seeds"]):
            td = dataset.trajectory(index)
            frames = stage_end_frames(td["stage"].numpy(), subgoal_rule(dataset.meta), td["tool_pose"].numpy(),
                                      td["goal_pose"].numpy())
            self.by_seed[int(seed)] = td["hand_kp"].numpy()[frames]
        self.inner: HierarchicalPolicy | None = None

    def reset(self, episode_seed: int | None = None) -> None:
        seed = self.env.seed
        if seed not in self.by_seed:
            raise DexcraftError(f"oracle mode needs a demo recorded from seed {seed}; evaluate on the demo seeds")
        self.inner = HierarchicalPolicy(self.low, oracle=self.by_seed[seed], execute_steps=self.execute_steps,
                                        oracle_rule=self.rule)
        self.inner.reset(episode_seed)

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> np.ndarray:
        assert self.inner is not None
        return self.inner.act(obs, info)
