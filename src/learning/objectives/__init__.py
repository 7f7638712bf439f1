"""Training losses; each calls only the public functions of the model modules."""

from learning.objectives.gmm_nll import PAPER_SIGMAS, PAPER_UNIFORM_WEIGHT, GMMNLLLoss, high_level_gmm_loss

__all__ = ["PAPER_SIGMAS", "PAPER_UNIFORM_WEIGHT", "GMMNLLLoss", "high_level_gmm_loss"]
