"""The canonical low level: the goal-diffusion policy with 28-D actions and the 91-D canonical state.

The same network as ``goal_diffusion`` (same presets), sized for the canonical hand space
(``dexcraft_pb.robots.canonical``), so one set of weights trains on G2D-Pretrain (Shadow) and fine-tunes on
LEAP demos. Batches arrive already in the canonical layout (``learning.data.canonical``); at rollout
:class:`CanonicalLow` converts a hand's observations in and, for LEAP, the 28-D actions back out.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import Tensor

from dexcraft_pb.demos.dataset import DemoDataset
from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.robots.canonical import (
    CANONICAL_ACTION_DIM,
    CANONICAL_STATE_DIM,
    canonical_to_leap_action,
    check_hand,
    loss_mask,
    state_to_canonical,
)
from learning.data.canonical import CanonicalDemoWindows
from learning.data.keys import ACTION, OBS, POLICY_STATE_KEYS
from learning.modules.diffusion import GoalDiffusionConfig
from learning.modules.rng import Generators
from learning.policies.goal_diffusion import GoalDiffusionPolicy, GoalDiffusionPolicyConfig


@dataclass
class CanonicalDiffusionConfig(GoalDiffusionPolicyConfig):
    """``GoalDiffusionPolicyConfig`` in the canonical space. Extra attributes:
    hand: whose data this level trains on: "shadow" (G2D-Pretrain) or "leap" (a task's demos).
    mask_unused_slots: leave the six canonical action slots LEAP does not fill out of the diffusion loss
        (default off: the paper embeds LEAP actions with zeros there and computes the loss on all 28).
    """

    action_dim: int = CANONICAL_ACTION_DIM
    hand: str = "leap"
    mask_unused_slots: bool = False

    def __post_init__(self) -> None:
        check_hand(self.hand)
        if self.action_dim != CANONICAL_ACTION_DIM:
            raise ValueError(f"the canonical low level has action_dim {CANONICAL_ACTION_DIM}, got {self.action_dim}")
        if self.network is None:
            factory = GoalDiffusionConfig.laptop if self.preset == "laptop" else GoalDiffusionConfig.paper
            self.network = factory(action_dim=self.action_dim, num_keypoints=self.num_keypoints,
                                   state_dim=CANONICAL_STATE_DIM,
                                   point_feature_dim=2 if self.use_point_labels else 0)
            self.network.encoder.zero_goal = self.zero_goal
        super().__post_init__()

    def architecture(self) -> dict[str, Any]:
        """What weights must agree on to move between runs: the network config."""
        assert self.network is not None
        return json_ready(dataclasses.asdict(self.network))


def json_ready(value: Any) -> Any:
    """Tuples as lists (a config read back from JSON compares equal to one built in memory)."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    return value


class CanonicalDiffusionPolicy(GoalDiffusionPolicy):
    """(canonical observation window, sub-goal keypoints) -> canonical 28-D action chunk."""

    config_class = CanonicalDiffusionConfig
    config: CanonicalDiffusionConfig
    fine_tunes = True  # `dexcraft pretrain` trains it on G2D shards; on task demos it starts from that run

    @classmethod
    def make_sampler(cls, dataset: DemoDataset, config: CanonicalDiffusionConfig,  # type: ignore[override]
                     batch_size: int) -> CanonicalDemoWindows:
        net = config.network
        assert net is not None
        if dataset.meta.get("hand") != config.hand:
            raise DexcraftError(f"a {config.hand}-hand level cannot train on {dataset.meta.get('hand')!r} demos")
        return CanonicalDemoWindows(dataset, n_obs=net.n_obs_steps, horizon=net.horizon, batch_size=batch_size)

    @classmethod
    def from_run(cls, run: str | Path, task: str | None = None, use_ema: bool = True,
                 device: str | torch.device | None = None) -> CanonicalDiffusionPolicy:
        try:
            return super().from_run(run, task=task, use_ema=use_ema, device=device)
        except (TypeError, ValueError) as err:  # a 22-D (hp_scratch) or otherwise foreign low level
            raise DexcraftError(f"{run}: not a canonical (28-D) low level ({err})") from None

    def compute_loss(self, batch: TensorDictBase) -> Tensor:
        if not (self.config.mask_unused_slots and self.config.hand == "leap"):
            return super().compute_loss(batch)
        action = self.action_norm.normalize(batch[ACTION].to(torch.float32))
        goal = self.training_goal(batch)
        mask = torch.as_tensor(loss_mask(self.config.hand), device=action.device)
        return self.net.compute_loss(action, **self._inputs(batch[OBS], goal, train=True), action_mask=mask)

    def initialise_from(self, run: str | Path, transfer: str = "full", normalizer: str = "task") -> dict[str, Any]:
        """Load a pretraining run's weights (``learning.policies.hp_pretrain.transfer``); returns the record."""
        from learning.policies.hp_pretrain.transfer import initialise_from

        return initialise_from(self, run, transfer, normalizer)


class CanonicalLow:
    """A canonical low level acting for one hand: observations converted in, actions converted out.

    Duck-types the low level ``HierarchicalPolicy`` drives (``config``, ``predict_chunk``); a LEAP window
    (22-D states) becomes canonical, and the 28-D chunk goes back to 22-D LEAP actions. For the Shadow hand the
    actions stay 28-D.
    """

    def __init__(self, policy: CanonicalDiffusionPolicy, hand: str) -> None:
        check_hand(hand)
        self.policy, self.hand = policy, hand
        self.config = policy.config

    def predict_chunk(self, obs: TensorDictBase, goal_hand_kp: Tensor,
                      generator: Generators = None) -> Tensor:
        window = obs.clone(recurse=False)
        for key, value in state_to_canonical({k: obs[k] for k in POLICY_STATE_KEYS}, self.hand).items():
            window[key] = value
        chunk = self.policy.predict_chunk(window, goal_hand_kp, generator=generator)
        return canonical_to_leap_action(chunk) if self.hand == "leap" else chunk
