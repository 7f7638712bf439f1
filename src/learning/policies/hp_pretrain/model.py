"""How a trained ``hp_pretrain`` run acts: the high level and the canonical low level, LEAP actions out."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from learning.policies.dense_gmm import SubgoalPolicy
from learning.policies.hierarchical import HierarchicalPolicy
from learning.policies.hp_pretrain.low import CanonicalDiffusionPolicy, CanonicalLow
from learning.policies.registry import ActOptions


class PretrainedHierarchicalFactory:
    """Picklable policy factory for ``learning.eval.rollout.evaluate``: loads ``RUN/high`` and ``RUN/low``; the
    low level's 28-D chunks are mapped back to LEAP (``dexcraft_pb.robots.canonical``)."""

    def __init__(self, run: str, task: str, options: ActOptions | None = None) -> None:
        self.run, self.task, self.options = run, task, options or ActOptions()

    def __call__(self, env: Any) -> HierarchicalPolicy:
        torch.set_num_threads(1)
        o = self.options
        low = CanonicalLow(CanonicalDiffusionPolicy.from_run(Path(self.run) / "low", task=self.task, device=o.device),
                           "leap")
        high = SubgoalPolicy.from_run(Path(self.run) / "high", task=self.task, device=o.device)
        return HierarchicalPolicy(low, high, subgoal_filter=o.subgoal_filter, seed=o.seed,  # type: ignore[arg-type]
                                  subgoal_mode=o.subgoal_mode, execute_steps=o.execute_steps)
