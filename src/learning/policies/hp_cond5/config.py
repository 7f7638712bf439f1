"""Configuration of the Cond-5 levels: HP-Scratch's configs (same laptop and paper presets) with K = 5 keypoints."""

from __future__ import annotations

from dataclasses import dataclass

from learning.data.cond5 import N_COND5_KEYPOINTS
from learning.policies.dense_gmm import SubgoalPolicyConfig
from learning.policies.goal_diffusion import GoalDiffusionPolicyConfig


def _check_keypoints(num_keypoints: int) -> None:
    if num_keypoints != N_COND5_KEYPOINTS:
        raise ValueError(f"the Cond-5 levels use {N_COND5_KEYPOINTS} keypoints, got num_keypoints={num_keypoints}")


@dataclass
class Cond5SubgoalConfig(SubgoalPolicyConfig):
    """Every field as in ``SubgoalPolicyConfig`` (its presets and training schedules); the high level reads
    and predicts ``num_keypoints`` = 5 keypoints (``learning.data.cond5``)."""

    num_keypoints: int = N_COND5_KEYPOINTS

    def __post_init__(self) -> None:
        _check_keypoints(self.num_keypoints)
        super().__post_init__()


@dataclass
class Cond5DiffusionConfig(GoalDiffusionPolicyConfig):
    """Every field as in ``GoalDiffusionPolicyConfig`` (its presets and training schedules); the low level is
    conditioned on 5 current and 5 goal keypoints (``learning.data.cond5``)."""

    num_keypoints: int = N_COND5_KEYPOINTS

    def __post_init__(self) -> None:
        _check_keypoints(self.num_keypoints)
        super().__post_init__()
