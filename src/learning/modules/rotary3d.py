"""3-D rotary position encoding (RoPE over x, y, z) for point attention.

The feature dimension of a query/key is cut into three equal groups of channel pairs, one group per axis.
Pair ``i`` of the group for axis ``a`` is rotated by the angle ``omega_i * p_a``, where ``p`` is the point
position in metres and the angular frequencies ``omega_i = 2 pi / lambda_i`` have wavelengths ``lambda_i``
spaced geometrically between ``min_wavelength`` and ``max_wavelength``. Every rotation is orthogonal and
rotations about one angle compose additively, so the attention logit of a rotated query and key,
``<R(p) q, R(p') k> = <q, R(p' - p) k>``, depends on the two positions only through their difference. This
gives translation-equivariant attention between hand keypoints and scene points, as in Act3D.

Channels left over when the dimension is not a multiple of 6 are passed through unrotated; they contribute a
position-independent term to the dot product, which keeps the relative property exact.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

__all__ = ["RotaryPositionEncoding3D", "apply_rotary"]


class RotaryPositionEncoding3D(nn.Module):
    """Angles for 3-D rotary encoding of ``dim``-channel features.

    Args:
        dim: channels of the features to rotate (per attention head); ``dim // 6`` pairs per axis rotate.
        min_wavelength: shortest wavelength in metres (finest spatial resolution of the logits).
        max_wavelength: longest wavelength in metres; keep it above the workspace size so that no two points
            in the scene alias to the same relative angle on the lowest frequency.
    """

    def __init__(self, dim: int, min_wavelength: float = 0.02, max_wavelength: float = 4.0) -> None:
        super().__init__()
        if dim < 6:
            raise ValueError(f"rotary 3-D encoding needs at least 6 channels, got {dim}")
        if not 0.0 < min_wavelength < max_wavelength:
            raise ValueError("need 0 < min_wavelength < max_wavelength")
        self.dim = dim
        self.pairs_per_axis = dim // 6
        n = self.pairs_per_axis
        # Geometric spacing, finest first; a single pair gets the longest wavelength (safest for aliasing).
        if n == 1:
            wavelengths = torch.tensor([max_wavelength], dtype=torch.float64)
        else:
            ratio = torch.arange(n, dtype=torch.float64) / (n - 1)
            wavelengths = min_wavelength * (max_wavelength / min_wavelength) ** ratio
        omega = (2.0 * math.pi / wavelengths).to(torch.float32)
        # Not persistent: a pure function of the constructor arguments, so checkpoints need not carry it.
        self.register_buffer("omega", omega, persistent=False)

    @property
    def rotated_dim(self) -> int:
        """Number of leading channels that are rotated (``6 * pairs_per_axis``)."""
        return 6 * self.pairs_per_axis

    def forward(self, xyz: Tensor) -> tuple[Tensor, Tensor]:
        """Cosines and sines of the rotation angles.

        Args:
            xyz: ``[..., L, 3]`` positions in metres.

        Returns:
            ``(cos, sin)``, each ``[..., L, 3 * pairs_per_axis]``, laid out axis-major ``[x pairs | y | z]``.
        """
        if xyz.shape[-1] != 3:
            raise ValueError(f"positions must end in 3 coordinates, got shape {tuple(xyz.shape)}")
        angles = xyz.unsqueeze(-1) * self.omega.to(xyz.dtype)  # [..., L, 3, n]
        angles = angles.flatten(-2)  # [..., L, 3n]
        return angles.cos(), angles.sin()


def apply_rotary(x: Tensor, cos: Tensor, sin: Tensor) -> Tensor:
    """Rotate channel pairs ``(x[2i], x[2i+1])`` of ``x`` by the angles whose cos/sin are given.

    Args:
        x: ``[..., L, C]`` features; only the first ``2 * cos.shape[-1]`` channels are rotated.
        cos: ``[..., L, P]`` from :class:`RotaryPositionEncoding3D`, broadcastable against ``x`` (e.g. with
            a head axis inserted as ``cos.unsqueeze(1)`` for ``x`` of shape ``[B, H, L, C]``).
        sin: same shape as ``cos``.

    Returns:
        Tensor of the shape of ``x``.
    """
    n_rot = 2 * cos.shape[-1]
    if n_rot > x.shape[-1]:
        raise ValueError(f"{n_rot} channels to rotate but features have only {x.shape[-1]}")
    rot, passthrough = x[..., :n_rot], x[..., n_rot:]
    pairs = rot.unflatten(-1, (-1, 2))
    even, odd = pairs[..., 0], pairs[..., 1]
    rotated = torch.stack((even * cos - odd * sin, even * sin + odd * cos), dim=-1).flatten(-2)
    if passthrough.shape[-1] == 0:
        return rotated
    return torch.cat((rotated, passthrough), dim=-1)
