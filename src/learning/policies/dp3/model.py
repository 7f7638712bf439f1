"""The DP3 baseline's model (the low level, goal zeroed) and how it acts: alone, one chunk at a time."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from learning.policies.dp3.config import DP3Config
from learning.policies.goal_diffusion import GoalDiffusionPolicy
from learning.policies.hierarchical import HierarchicalPolicy
from learning.policies.registry import ActOptions


class DP3Policy(GoalDiffusionPolicy):
    """The goal-diffusion low level trained and run with an all-zero goal; its runs are of kind ``dp3``, so an
    HP-Scratch low level is never evaluated as DP3 (or the other way round)."""

    kind = "dp3"
    config_class = DP3Config


class DP3Factory:
    """Picklable policy factory for ``learning.eval.rollout.evaluate``: ``RUN/low``, no high level."""

    def __init__(self, run: str, task: str, options: ActOptions | None = None) -> None:
        self.run, self.task, self.options = run, task, options or ActOptions()

    def __call__(self, env: Any) -> HierarchicalPolicy:
        torch.set_num_threads(1)
        low = DP3Policy.from_run(Path(self.run) / "low", task=self.task, device=self.options.device)
        return HierarchicalPolicy(low, seed=self.options.seed, execute_steps=self.options.execute_steps)
