"""Point-cloud input transforms shared by both policy levels: random point subsets and Gaussian jitter."""

from __future__ import annotations

import torch
from torch import Tensor


def random_point_subset(points: Tensor, labels: Tensor, keep: int,
                        generator: torch.Generator | None = None) -> tuple[Tensor, Tensor]:
    """``keep`` random points of each cloud: ``points`` (B, ..., N, 3) and ``labels`` (B, ..., N, C).

    One subset per batch element, shared by its middle dimensions (the ``To`` frames of a window), so a window
    keeps looking at the same points. ``keep`` of 0, or at least N, returns the inputs unchanged.
    """
    B, N = points.shape[0], points.shape[-2]
    if not keep or keep >= N:
        return points, labels
    order = torch.rand(B, N, generator=generator).argsort(dim=1)[:, :keep]
    index = order.view(B, *([1] * (points.dim() - 3)), keep, 1).expand(*points.shape[:-2], keep, 1)
    return (points.gather(-2, index.expand(*index.shape[:-1], points.shape[-1])),
            labels.gather(-2, index.expand(*index.shape[:-1], labels.shape[-1])))


def jitter(points: Tensor, std: float) -> Tensor:
    """Gaussian noise of ``std`` metres on every coordinate (training augmentation); ``std`` 0 is a no-op."""
    return points + std * torch.randn_like(points) if std > 0 else points
