"""The DP3-PT baseline's model (the canonical low level, goal zeroed) and how it acts: alone, LEAP actions out."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from dexcraft_pb.robots.canonical import CANONICAL_ACTION_DIM
from learning.policies.dp3.config import DP3Config
from learning.policies.hierarchical import HierarchicalPolicy
from learning.policies.hp_pretrain.low import CanonicalDiffusionConfig, CanonicalDiffusionPolicy, CanonicalLow
from learning.policies.registry import ActOptions


@dataclass
class DP3PTConfig(DP3Config, CanonicalDiffusionConfig):
    """DP3's config (``zero_goal`` always on) in the canonical hand space (28-D actions, ``hand``,
    ``mask_unused_slots``): a goal-zeroed pretraining run's network is this one's, so ``--transfer full`` fits."""

    action_dim: int = CANONICAL_ACTION_DIM  # DP3Config's inherited field (22) would otherwise win over the canonical


class DP3PTPolicy(CanonicalDiffusionPolicy):
    """The canonical low level trained and run with an all-zero goal. Its runs are of kind ``dp3_pt``, so neither
    a ``dp3`` run (22-D) nor an ``hp_pretrain`` low level (goal-conditioned) is evaluated as DP3-PT; it starts
    from a pretraining run made with ``dexcraft pretrain --zero-goal`` (``initialise_from`` refuses another)."""

    kind = "dp3_pt"
    config_class = DP3PTConfig
    config: DP3PTConfig


class DP3PTFactory:
    """Picklable policy factory for ``learning.eval.rollout.evaluate``: ``RUN/low``, no high level; the 28-D
    chunks go back to LEAP through the canonical adapter (``dexcraft_pb.robots.canonical``)."""

    def __init__(self, run: str, task: str, options: ActOptions | None = None) -> None:
        self.run, self.task, self.options = run, task, options or ActOptions()

    def __call__(self, env: Any) -> HierarchicalPolicy:
        torch.set_num_threads(1)
        policy = DP3PTPolicy.from_run(Path(self.run) / "low", task=self.task, device=self.options.device)
        return HierarchicalPolicy(CanonicalLow(policy, "leap"), seed=self.options.seed,  # type: ignore[arg-type]
                                  execute_steps=self.options.execute_steps)
