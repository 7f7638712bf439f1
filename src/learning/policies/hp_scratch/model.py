"""How a trained ``hp_scratch`` run acts: both levels loaded from the run folder in each evaluation worker."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from learning.policies.dense_gmm import SubgoalPolicy
from learning.policies.goal_diffusion import GoalDiffusionPolicy
from learning.policies.hierarchical import HierarchicalPolicy
from learning.policies.registry import ActOptions


class HierarchicalFactory:
    """Picklable policy factory for ``learning.eval.rollout.evaluate``: loads ``RUN/high`` and ``RUN/low``."""

    def __init__(self, run: str, task: str, options: ActOptions | None = None) -> None:
        self.run, self.task, self.options = run, task, options or ActOptions()

    def __call__(self, env: Any) -> HierarchicalPolicy:
        torch.set_num_threads(1)
        low = GoalDiffusionPolicy.from_run(Path(self.run) / "low", task=self.task, device=self.options.device)
        high = SubgoalPolicy.from_run(Path(self.run) / "high", task=self.task, device=self.options.device)
        o = self.options
        return HierarchicalPolicy(low, high, subgoal_filter=o.subgoal_filter, seed=o.seed,
                                  subgoal_mode=o.subgoal_mode, execute_steps=o.execute_steps)
