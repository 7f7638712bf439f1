"""Point-cloud input transforms shared by both policy levels: random point subsets and Gaussian jitter.

Their random numbers come from a CPU generator (torch's global one, or the one passed), wherever the points
are, and move to the points' device: a GPU run draws what a CPU run draws, and resuming needs only the CPU
generator's state.
"""

from __future__ import annotations

import torch
from torch import Tensor

from learning.modules.rng import Generators, draw


def random_point_subset(points: Tensor, labels: Tensor, keep: int, generator: Generators = None,
                        object_share: float = 0.0) -> tuple[Tensor, Tensor]:
    """``keep`` random points of each cloud: ``points`` (B, ..., N, 3) and ``labels`` (B, ..., N, C).

    One subset per batch element, shared by its middle dimensions (the ``To`` frames of a window), so a window
    keeps looking at the same points. ``keep`` of 0, or at least N, returns the inputs unchanged.

    ``object_share`` > 0 reserves up to that share of the subset for object points (label channel 0), filling
    the rest with the other points (and with more object points when those run out). The hand fills most of
    the cloud around a small tool (a pen: ~60 object points of 1024), so a uniform subset keeps few of the
    points that locate the tool and the goal; 0 gives the uniform subset.

    ``generator`` may be one generator per batch element (``learning.modules.rng``): each element then draws its
    subset as it would alone.
    """
    B, N = points.shape[0], points.shape[-2]
    if not keep or keep >= N:
        return points, labels
    if object_share > 0:
        return _object_share_subset(points, labels, keep, generator, object_share)
    order = draw(torch.rand, (B, N), generator).argsort(dim=1)[:, :keep].to(points.device)
    index = order.view(B, *([1] * (points.dim() - 3)), keep, 1).expand(*points.shape[:-2], keep, 1)
    return (points.gather(-2, index.expand(*index.shape[:-1], points.shape[-1])),
            labels.gather(-2, index.expand(*index.shape[:-1], labels.shape[-1])))


def _object_share_subset(points: Tensor, labels: Tensor, keep: int, generator: Generators,
                         object_share: float) -> tuple[Tensor, Tensor]:
    """`random_point_subset` with object points reserved; one subset per cloud (the frames of a window hold
    different points, so each frame picks its own object points)."""
    lead, N = points.shape[:-2], points.shape[-2]
    flat_points, flat_labels = points.reshape(-1, N, points.shape[-1]), labels.reshape(-1, N, labels.shape[-1])
    key = draw(torch.rand, (flat_points.shape[0], N), generator).to(points.device)
    is_object = flat_labels[..., 0] > 0.5
    object_rank = key.masked_fill(~is_object, 2.0).argsort(dim=1).argsort(dim=1)  # 0, 1, ... over object points
    reserved = is_object & (object_rank < round(object_share * keep))
    # Sort by tier, then by the random key: reserved object points, then the rest, then spare object points.
    tier = torch.where(reserved, 0.0, torch.where(is_object, 2.0, 1.0))
    order = (key + 2.0 * tier).argsort(dim=1)[:, :keep, None]
    return (flat_points.gather(1, order.expand(-1, -1, points.shape[-1])).reshape(*lead, keep, points.shape[-1]),
            flat_labels.gather(1, order.expand(-1, -1, labels.shape[-1])).reshape(*lead, keep, labels.shape[-1]))


def jitter(points: Tensor, std: float) -> Tensor:
    """Gaussian noise of ``std`` metres on every coordinate (training augmentation); ``std`` 0 is a no-op."""
    return points + std * torch.randn_like(points, device="cpu").to(points.device) if std > 0 else points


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
    rotation = quaternion_to_matrix(axis_angle_to_quaternion(axis * angle)).to(keypoints)
    centroid = keypoints.mean(dim=1, keepdim=True)
    shift = torch.randn(B, 1, 3, generator=generator).to(keypoints) * position_std
    return (keypoints - centroid) @ rotation.transpose(1, 2) + centroid + shift
