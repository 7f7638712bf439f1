"""The goal-conditioned 3-D diffusion low level (the paper's modified DP3)."""

from learning.policies.goal_diffusion.config import GoalDiffusionPolicyConfig
from learning.policies.goal_diffusion.model import GoalDiffusionPolicy

__all__ = ["GoalDiffusionPolicy", "GoalDiffusionPolicyConfig"]
