"""Dense per-point Gaussian mixture over hand-keypoint sub-goals (the paper's high-level output).

Every input point ``p_i`` predicts a displacement ``Delta_i`` (``K,3``) to the K hand keypoints and a
mixture logit ``w_i``. Component i has mean ``mu_i = p_i + Delta_i`` and an isotropic covariance
``sigma^2 I`` over the ``K*3`` flattened coordinates; the mixture weights are ``softmax_i(w)``. Training
minimises the negative log likelihood (`gmm_nll`, combined over several fixed sigmas in
`learning.objectives.gmm_nll`); inference picks one anchor and returns its mean without extra noise
(`sample_subgoal`, or `mode_subgoal` for the argmax).

Shapes: ``B`` batch, ``N`` points (scene + hand), ``K`` keypoints (16, or 5 for the ablation), metres.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from learning.modules.rng import Generators, multinomial

__all__ = [
    "DenseGMMHead",
    "DenseGMMNet",
    "gmm_nll",
    "keypoint_sq_dist",
    "mixture_log_weights",
    "mode_subgoal",
    "sample_subgoal",
]


class DenseGMMHead(nn.Module):
    """Per-point linear output layer (the paper's final ``Conv1D(128, C)``, ``C = 3K + 1``).

    ``forward(xyz B,N,3, feats B,N,D) -> (means B,N,K,3, logits B,N)``. The layer is initialised with small
    weights and zero bias, so at the start every component sits on its own anchor point with uniform weight;
    this keeps the first NLL values (which scale with 1/sigma^2) moderate.
    """

    def __init__(self, in_dim: int, num_keypoints: int = 16, init_scale: float = 0.01) -> None:
        super().__init__()
        self.num_keypoints = int(num_keypoints)
        self.proj = nn.Linear(in_dim, 3 * self.num_keypoints + 1)
        with torch.no_grad():
            self.proj.weight.mul_(init_scale)
            self.proj.bias.zero_()

    def forward(self, xyz: Tensor, feats: Tensor) -> tuple[Tensor, Tensor]:
        out = self.proj(feats)
        B, N, _ = out.shape
        displacement = out[..., :-1].reshape(B, N, self.num_keypoints, 3)
        return xyz.unsqueeze(2) + displacement, out[..., -1]


class DenseGMMNet(nn.Module):
    """A point backbone followed by `DenseGMMHead`.

    ``backbone(xyz B,N,3, features B,N,F) -> B,N,D`` must keep the point order (row i = input point i).
    ``forward(xyz, features) -> (means B,N,K,3, logits B,N)``.
    """

    def __init__(self, backbone: nn.Module, head: DenseGMMHead) -> None:
        super().__init__()
        self.backbone = backbone
        self.head = head

    def forward(self, xyz: Tensor, features: Tensor | None = None) -> tuple[Tensor, Tensor]:
        return self.head(xyz, self.backbone(xyz, features))


def mixture_log_weights(logits: Tensor, uniform_weights: bool = False, mask: Tensor | None = None) -> Tensor:
    """Log mixture weights ``B,N`` from logits ``B,N``.

    ``uniform_weights=True`` gives every (valid) component weight ``1/N`` regardless of the logits (the
    auxiliary loss that trains the displacements of low-weight points). ``mask`` (``B,N`` bool, True = valid
    anchor) removes components, e.g. padding points.
    """
    if uniform_weights:
        logits = torch.zeros_like(logits)
    if mask is not None:
        logits = logits.masked_fill(~mask, float("-inf"))
    return torch.log_softmax(logits, dim=-1)


def keypoint_sq_dist(means: Tensor, target: Tensor) -> Tensor:
    """Squared distance ``||vec(target) - vec(mu_i)||^2`` per component.

    ``means`` ``B,N,K,3`` and ``target`` ``B,K,3`` -> ``B,N``.
    """
    if means.dim() != 4 or means.shape[-1] != 3:
        raise ValueError(f"means must be B,N,K,3, got {tuple(means.shape)}")
    expected = (means.shape[0], means.shape[2], 3)
    if tuple(target.shape) != expected:
        raise ValueError(f"target must be B,K,3 = {expected}, got {tuple(target.shape)}")
    return (means - target.unsqueeze(1)).square().sum(dim=(-1, -2))


def gmm_nll(
    means: Tensor,
    logits: Tensor,
    target: Tensor,
    sigma: float,
    uniform_weights: bool = False,
    mask: Tensor | None = None,
    sq_dist: Tensor | None = None,
) -> Tensor:
    """Per-sample negative log likelihood of ``target`` under the dense isotropic GMM.

    ``-log sum_i pi_i N(vec(target); vec(means_i), sigma^2 I)`` over the ``D = 3K`` flattened coordinates,
    with the full Gaussian normaliser ``D log sigma + D/2 log 2 pi`` (so values are true NLLs in nats; the
    normaliser does not change gradients). Computed in log space with log-sum-exp over components, which is
    stable even when every component is many sigmas away.

    Args:
        means: ``B,N,K,3`` component means.
        logits: ``B,N`` mixture logits.
        target: ``B,K,3`` ground-truth keypoints.
        sigma: component standard deviation (metres).
        uniform_weights: ignore the logits, weight components uniformly.
        mask: optional ``B,N`` bool of valid components.
        sq_dist: optional precomputed `keypoint_sq_dist` (``B,N``), so that a loss over several sigmas
            computes the distances once.

    Returns:
        ``B`` NLL per sample.
    """
    if sq_dist is None:
        sq_dist = keypoint_sq_dist(means, target)
    dim = means.shape[2] * 3
    log_norm = dim * math.log(sigma) + 0.5 * dim * math.log(2.0 * math.pi)
    log_comp = -0.5 * sq_dist / (sigma * sigma) - log_norm
    log_w = mixture_log_weights(logits, uniform_weights, mask)
    return -torch.logsumexp(log_w + log_comp, dim=-1)


def _pick(means: Tensor, idx: Tensor) -> Tensor:
    """``means`` ``B,N,K,3`` at per-sample component ``idx`` (``B``) -> ``B,K,3``."""
    return means[torch.arange(means.shape[0], device=means.device), idx]


def sample_subgoal(
    means: Tensor,
    logits: Tensor,
    generator: Generators = None,
    mask: Tensor | None = None,
) -> Tensor:
    """Draw an anchor ``i ~ Categorical(softmax(logits))`` per sample and return its mean ``B,K,3``.

    No Gaussian noise is added: the paper uses the selected mean directly. Pass a seeded ``generator`` for
    reproducible draws (or one per row, ``learning.modules.rng``). ``means`` ``B,N,K,3``, ``logits`` ``B,N``,
    optional ``mask`` ``B,N`` bool.
    """
    probs = mixture_log_weights(logits, mask=mask).exp()
    idx = multinomial(probs, generator).squeeze(-1)
    return _pick(means, idx)


def mode_subgoal(means: Tensor, logits: Tensor, mask: Tensor | None = None) -> Tensor:
    """Mean of the highest-weight component per sample.

    ``means`` ``B,N,K,3``, ``logits`` ``B,N``, optional ``mask`` ``B,N`` bool -> ``B,K,3``.
    """
    if mask is not None:
        logits = logits.masked_fill(~mask, float("-inf"))
    return _pick(means, logits.argmax(dim=-1))
