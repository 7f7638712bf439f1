"""Min-max normalizers to [-1, 1], fitted on a dataset and stored in every checkpoint (as plain tensors)."""

from __future__ import annotations

import torch
from torch import nn

from dexcraft_pb.errors import DexcraftError


class NormalizerError(DexcraftError, ValueError):
    """Data a normalizer cannot be fitted on (NaN or inf entries)."""


class MinMaxNormalizer(nn.Module):
    """Maps each feature from its [low, high] range to [-1, 1]; constant features map to 0.

    The range is a buffer, so it travels inside the policy's ``state_dict`` and loads with ``weights_only``.
    ``eps`` is the smallest span a feature is scaled by. For actions a tiny one is right (a joint the demos never
    move is predicted as a constant); for observations it must be a physical scale, because a feature that is
    nearly constant in the demos (an unused finger's target, a joint pinned by contact) still drifts by a few
    milliradians in a rollout, and dividing that by a span of 1e-4 feeds the network values in the hundreds.
    """

    def __init__(self, dim: int, eps: float = 1e-4) -> None:
        super().__init__()
        self.register_buffer("low", -torch.ones(dim))
        self.register_buffer("high", torch.ones(dim))
        self.eps = eps

    @torch.no_grad()
    def fit(self, data: torch.Tensor) -> MinMaxNormalizer:
        """Fit on data (..., dim): per-feature min and max over every leading dimension."""
        flat = data.reshape(-1, data.shape[-1]).to(torch.float32)
        if not torch.isfinite(flat).all():
            bad = sorted({int(i) for i in (~torch.isfinite(flat)).nonzero()[:, 1].tolist()})
            raise NormalizerError(f"cannot fit a normalizer on data with NaN or inf (features {bad})")
        self.low.copy_(flat.min(0).values)
        self.high.copy_(flat.max(0).values)
        return self

    def _scale(self) -> tuple[torch.Tensor, torch.Tensor]:
        span = (self.high - self.low).clamp_min(self.eps)
        return (self.high + self.low) / 2, span / 2

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        centre, half = self._scale()
        return (x - centre) / half

    def unnormalize(self, x: torch.Tensor) -> torch.Tensor:
        centre, half = self._scale()
        return x * half + centre
