"""The dense-GMM sub-goal predictor (the paper's high level)."""

from learning.policies.dense_gmm.config import SubgoalPolicyConfig
from learning.policies.dense_gmm.model import SubgoalPolicy

__all__ = ["SubgoalPolicy", "SubgoalPolicyConfig"]
