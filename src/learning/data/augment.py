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


def perturb_keypoints(keypoints: Tensor, position_std: float, rotation_std_deg: float,
                      generator: torch.Generator | None = None) -> Tensor:
    """A random rigid motion of each keypoint set (B, K, 3): a rotation about its centroid (axis uniform, angle
    Gaussian of ``rotation_std_deg``) and a Gaussian translation of ``position_std`` metres; both 0 is a no-op."""
    if position_std <= 0 and rotation_std_deg <= 0:
        return keypoints
    from pytorch_kinematics.transforms import axis_angle_to_quaternion, quaternion_to_matrix

    B = keypoints.shape[0]
    axis = torch.randn(B, 3, generator=generator)
    axis = axis / axis.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    angle = torch.randn(B, 1, generator=generator) * torch.deg2rad(torch.tensor(rotation_std_deg))
    rotation = quaternion_to_matrix(axis_angle_to_quaternion(axis * angle)).to(keypoints.dtype)
    centroid = keypoints.mean(dim=1, keepdim=True)
    shift = torch.randn(B, 1, 3, generator=generator).to(keypoints.dtype) * position_std
    return (keypoints - centroid) @ rotation.transpose(1, 2) + centroid + shift
