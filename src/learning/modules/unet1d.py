"""FiLM-conditioned 1-D temporal UNet for denoising action chunks.

The network maps a noisy chunk ``[B, H, Da]`` (horizon ``H`` along the convolution axis), a diffusion step
and a global condition ``[B, Dc]`` to a tensor of the chunk's shape (the predicted noise). Every residual
block applies FiLM: a per-channel scale and bias computed from ``[step embedding | global condition]``
modulate the features after the block's first convolution. Convolutions use GroupNorm and Mish, as in
Diffusion Policy and DP3.

FiLM is computed for all blocks at once, ``W_s mish(step) + W_g mish(cond) + b``, which is exactly a per-block
``Linear(mish([step | cond]))`` with the blocks' weights stacked (Mish acts elementwise, so it splits over the
concatenation). Stacking replaces one Mish + matmul per residual block (8-12 blocks) by two per pass, and
splitting off the condition term lets a sampler compute it once per chunk
(:meth:`ConditionalUnet1D.condition_film`) instead of once per denoising step: at batch 1 on a CPU the per-op
overhead and reading the FiLM weights are a large share of a pass (about 10% of a chunk, measured).

Layout: for ``down_dims = (d0, d1, d2)`` the encoder runs at horizons ``H, H/2, H/4`` with widths
``d0, d1, d2`` (two residual blocks per level, a stride-2 convolution between levels), two more blocks at
``d2`` in the middle, and a decoder that upsamples (transposed convolution) and fuses the encoder output of
each finer level. ``H`` must therefore be divisible by ``2 ** (len(down_dims) - 1)``.
"""

from __future__ import annotations

import itertools
import math

import torch
from torch import Tensor, nn
from torch.nn import functional

__all__ = ["ConditionalResidualBlock1D", "ConditionalUnet1D", "SinusoidalStepEmbedding"]


class SinusoidalStepEmbedding(nn.Module):
    """Sinusoidal embedding of integer (or real) diffusion steps: ``[B] -> [B, dim]``."""

    def __init__(self, dim: int, max_period: float = 10000.0) -> None:
        super().__init__()
        if dim % 2:
            raise ValueError(f"step embedding dim must be even, got {dim}")
        half = dim // 2
        freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32) / half)
        self.register_buffer("freqs", freqs, persistent=False)

    def forward(self, steps: Tensor) -> Tensor:
        """Args: steps ``[B]``. Returns ``[B, dim]`` as ``[sin | cos]``."""
        angles = steps.to(self.freqs.dtype).unsqueeze(-1) * self.freqs
        return torch.cat((angles.sin(), angles.cos()), dim=-1)


def _conv_block(in_ch: int, out_ch: int, kernel_size: int, n_groups: int) -> nn.Sequential:
    """Conv1d -> GroupNorm -> Mish, length-preserving (odd kernel, same padding)."""
    return nn.Sequential(
        nn.Conv1d(in_ch, out_ch, kernel_size, padding=kernel_size // 2),
        nn.GroupNorm(n_groups, out_ch),
        nn.Mish(),
    )


class ConditionalResidualBlock1D(nn.Module):
    """Two conv blocks with FiLM between them and a residual connection (1x1 conv when widths differ).

    The FiLM parameters come from the owning UNet (see the module docstring), ``2 * out_ch`` per block.
    """

    def __init__(self, in_ch: int, out_ch: int, kernel_size: int = 5, n_groups: int = 8) -> None:
        super().__init__()
        if out_ch % n_groups:
            raise ValueError(f"{out_ch} channels cannot be split into {n_groups} groups")
        self.out_ch = out_ch
        self.block1 = _conv_block(in_ch, out_ch, kernel_size, n_groups)
        self.block2 = _conv_block(out_ch, out_ch, kernel_size, n_groups)
        self.residual = nn.Conv1d(in_ch, out_ch, 1) if in_ch != out_ch else nn.Identity()

    def forward(self, x: Tensor, film: Tensor) -> Tensor:
        """Args: x ``[B, Cin, L]``, film ``[B, 2 * Cout]`` as ``[scale | bias]``. Returns ``[B, Cout, L]``."""
        scale, bias = film.unsqueeze(-1).chunk(2, dim=1)  # each [B, Cout, 1]
        h = self.block1(x) * (1.0 + scale) + bias
        return self.block2(h) + self.residual(x)


class ConditionalUnet1D(nn.Module):
    """Noise-prediction UNet over the action horizon.

    Args:
        action_dim: channels ``Da`` of each action.
        global_cond_dim: size ``Dc`` of the observation condition.
        down_dims: widths per resolution level (paper: 512, 1024, 2048).
        kernel_size: temporal kernel (odd; paper 5).
        n_groups: GroupNorm groups (paper 8).
        step_embed_dim: diffusion-step embedding size (paper 128).
    """

    def __init__(
        self,
        action_dim: int,
        global_cond_dim: int,
        down_dims: tuple[int, ...] = (512, 1024, 2048),
        kernel_size: int = 5,
        n_groups: int = 8,
        step_embed_dim: int = 128,
    ) -> None:
        super().__init__()
        if kernel_size % 2 == 0:
            raise ValueError(f"kernel_size must be odd to keep the horizon length, got {kernel_size}")
        if not down_dims:
            raise ValueError("down_dims must not be empty")
        self.action_dim = action_dim
        self.global_cond_dim = global_cond_dim
        self.down_dims = tuple(down_dims)
        self.step_encoder = nn.Sequential(
            SinusoidalStepEmbedding(step_embed_dim),
            nn.Linear(step_embed_dim, 4 * step_embed_dim),
            nn.Mish(),
            nn.Linear(4 * step_embed_dim, step_embed_dim),
        )

        def block(i: int, o: int) -> ConditionalResidualBlock1D:
            return ConditionalResidualBlock1D(i, o, kernel_size, n_groups)

        widths = (action_dim, *self.down_dims)
        levels = len(self.down_dims)
        self.down = nn.ModuleList()
        for level, (i, o) in enumerate(itertools.pairwise(widths)):
            last = level == levels - 1
            sample = nn.Identity() if last else nn.Conv1d(o, o, 3, stride=2, padding=1)
            self.down.append(nn.ModuleList([block(i, o), block(o, o), sample]))
        self.mid = nn.ModuleList([block(widths[-1], widths[-1]), block(widths[-1], widths[-1])])
        self.up = nn.ModuleList()
        # One decoder level per halving: upsample the deeper features (width o), concatenate the encoder
        # skip at that resolution (width i) and come back to width i.
        for i, o in reversed(list(itertools.pairwise(widths[1:]))):
            upsample = nn.ConvTranspose1d(o, o, 4, stride=2, padding=1)
            self.up.append(nn.ModuleList([upsample, block(o + i, i), block(i, i)]))
        self.head = nn.Sequential(
            _conv_block(self.down_dims[0], self.down_dims[0], kernel_size, n_groups),
            nn.Conv1d(self.down_dims[0], action_dim, 1),
        )
        # Blocks in the order denoise() visits them; their FiLM slices are laid out in the same order.
        blocks = [
            *(b for level in self.down for b in level[:2]),
            *self.mid,
            *(b for level in self.up for b in level[1:]),
        ]
        self._film_sizes = [2 * b.out_ch for b in blocks]
        total = sum(self._film_sizes)
        self.film_step = nn.Linear(step_embed_dim, total)
        self.film_cond = nn.Linear(global_cond_dim, total, bias=False)
        # Start as the identity modulation (scale 1, bias 0) so an untrained condition cannot derail early
        # training; the gradients of both weights are non-zero from the first step.
        for layer in (self.film_step, self.film_cond):
            nn.init.zeros_(layer.weight)
        nn.init.zeros_(self.film_step.bias)

    @property
    def horizon_multiple(self) -> int:
        """The horizon must be a multiple of this (one halving per level below the top)."""
        return 2 ** (len(self.down_dims) - 1)

    def condition_film(self, global_cond: Tensor) -> Tensor:
        """Condition term of every block's FiLM parameters, ``[B, Dc] -> [B, sum(2 * C_block)]``.

        Compute it once per observation and pass it to :meth:`denoise` for each denoising step.
        """
        return self.film_cond(functional.mish(global_cond))

    def denoise(self, sample: Tensor, timestep: Tensor | int, cond_film: Tensor) -> Tensor:
        """Predict the noise in ``sample`` given a precomputed :meth:`condition_film`.

        Args:
            sample: ``[B, H, Da]`` noisy action chunk.
            timestep: ``[B]`` (or a scalar) diffusion step.
            cond_film: ``[B, sum(2 * C_block)]`` from :meth:`condition_film`.

        Returns:
            ``[B, H, Da]``.
        """
        B, H, _ = sample.shape
        if H % self.horizon_multiple:
            raise ValueError(f"horizon {H} is not a multiple of {self.horizon_multiple}")
        steps = torch.as_tensor(timestep, device=sample.device)
        if steps.dim() == 0:
            steps = steps.expand(B)
        film = self.film_step(functional.mish(self.step_encoder(steps))) + cond_film
        films = iter(film.split(self._film_sizes, dim=1))

        x = sample.transpose(1, 2)  # [B, Da, H]: convolve over time
        skips: list[Tensor] = []
        for block_a, block_b, downsample in self.down:
            x = block_a(x, next(films))
            x = block_b(x, next(films))
            skips.append(x)
            x = downsample(x)
        for block in self.mid:
            x = block(x, next(films))
        skips.pop()  # the deepest level's output feeds the middle directly, not a skip
        for upsample, block_a, block_b in self.up:
            x = torch.cat((upsample(x), skips.pop()), dim=1)
            x = block_a(x, next(films))
            x = block_b(x, next(films))
        return self.head(x).transpose(1, 2)

    def forward(self, sample: Tensor, timestep: Tensor | int, global_cond: Tensor) -> Tensor:
        """Predict the noise in ``sample``.

        Args:
            sample: ``[B, H, Da]`` noisy action chunk.
            timestep: ``[B]`` (or a scalar) diffusion step.
            global_cond: ``[B, Dc]`` observation condition.

        Returns:
            ``[B, H, Da]``.
        """
        return self.denoise(sample, timestep, self.condition_film(global_cond))
