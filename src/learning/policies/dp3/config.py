"""Configuration of the DP3 baseline: the low level's config with the goal input zeroed (``zero_goal``)."""

from __future__ import annotations

from dataclasses import dataclass

from learning.policies.goal_diffusion.config import GoalDiffusionPolicyConfig


@dataclass
class DP3Config(GoalDiffusionPolicyConfig):
    """Every field as in ``GoalDiffusionPolicyConfig`` (laptop and paper presets, the same training presets);
    ``zero_goal`` is always on: the paper's DP3 row is the modified DP3 "with the goal keypoints set to zero"."""

    zero_goal: bool = True

    def __post_init__(self) -> None:
        if not self.zero_goal:
            raise ValueError("DP3 is the low level with its goal zeroed: zero_goal must stay True")
        super().__post_init__()
