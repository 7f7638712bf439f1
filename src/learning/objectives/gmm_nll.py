"""High-level sub-goal loss: dense-GMM NLL summed over fixed sigmas, plus a uniform-weight auxiliary term.

``L = mean_batch sum_{sigma in sigmas} [NLL_sigma(w) + lambda * NLL_sigma(uniform)]`` with the paper's
``sigmas = (0.01, 0.05, 0.1, 0.25, 0.5)`` (metres, standard deviations) and ``lambda = 0.1``. The small sigmas
sharpen the best components; the large ones give every component a gradient from the start, and the uniform
term trains the displacements of points that currently have low mixture weight.
"""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn

from learning.modules.dense_gmm import gmm_nll, keypoint_sq_dist

__all__ = ["PAPER_SIGMAS", "PAPER_UNIFORM_WEIGHT", "GMMNLLLoss", "high_level_gmm_loss"]

PAPER_SIGMAS: tuple[float, ...] = (0.01, 0.05, 0.1, 0.25, 0.5)
PAPER_UNIFORM_WEIGHT: float = 0.1


def high_level_gmm_loss(
    means: Tensor,
    logits: Tensor,
    target: Tensor,
    sigmas: Sequence[float] = PAPER_SIGMAS,
    uniform_weight: float = PAPER_UNIFORM_WEIGHT,
    mask: Tensor | None = None,
) -> Tensor:
    """Scalar loss from ``means`` ``B,N,K,3``, ``logits`` ``B,N`` and ``target`` ``B,K,3`` (see module doc).

    ``mask`` (``B,N`` bool, True = valid anchor) is passed through to `gmm_nll`.
    """
    if len(sigmas) == 0:
        raise ValueError("need at least one sigma")
    sq_dist = keypoint_sq_dist(means, target)  # shared by every term
    total = None
    for sigma in sigmas:
        term = gmm_nll(means, logits, target, sigma, mask=mask, sq_dist=sq_dist)
        if uniform_weight:
            uniform = gmm_nll(means, logits, target, sigma, uniform_weights=True, mask=mask, sq_dist=sq_dist)
            term = term + uniform_weight * uniform
        total = term if total is None else total + term
    return total.mean()


class GMMNLLLoss(nn.Module):
    """`high_level_gmm_loss` with its sigmas and uniform weight fixed at construction.

    ``forward(means B,N,K,3, logits B,N, target B,K,3, mask=None) -> scalar``.
    """

    def __init__(
        self,
        sigmas: Sequence[float] = PAPER_SIGMAS,
        uniform_weight: float = PAPER_UNIFORM_WEIGHT,
    ) -> None:
        super().__init__()
        self.sigmas = tuple(float(s) for s in sigmas)
        self.uniform_weight = float(uniform_weight)

    def forward(self, means: Tensor, logits: Tensor, target: Tensor, mask: Tensor | None = None) -> Tensor:
        return high_level_gmm_loss(means, logits, target, self.sigmas, self.uniform_weight, mask)

    def extra_repr(self) -> str:
        return f"sigmas={self.sigmas}, uniform_weight={self.uniform_weight}"
