"""Random draws with one generator per batch row, so a batch of episodes draws what each would draw alone.

Batched evaluation runs several episodes through one policy call. Each episode keeps its own
``torch.Generator`` (seeded from the policy seed and the episode seed); a draw for the batch takes each row's
share from that row's generator, in row order, with the same shape the row would have drawn on its own (a batch
of one). So an episode's random stream — and with it its point subsets, sub-goal anchors and diffusion noise —
does not depend on which other episodes share its batch.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor

# One generator for the whole batch (or the global one, None), or one per batch row.
Generators = torch.Generator | Sequence[torch.Generator] | None


def per_row(generator: Generators) -> bool:
    """Whether ``generator`` is one generator per row."""
    return isinstance(generator, list | tuple)


def draw(sample: Callable[..., Tensor], shape: tuple[int, ...], generator: Generators, **kwargs: object) -> Tensor:
    """``sample(shape, generator=...)`` (``torch.rand``, ``torch.randn``), rows split over per-row generators.

    With per-row generators the leading dimension is split evenly: row ``i`` draws ``shape[0] // len(generator)``
    leading entries from ``generator[i]``.
    """
    if not per_row(generator):
        return sample(shape, generator=generator, **kwargs)
    rows = len(generator)  # type: ignore[arg-type]
    if shape[0] % rows:
        raise ValueError(f"a leading dimension of {shape[0]} does not split over {rows} row generators")
    part = (shape[0] // rows, *shape[1:])
    return torch.cat([sample(part, generator=g, **kwargs) for g in generator])  # type: ignore[union-attr]


def multinomial(probs: Tensor, generator: Generators) -> Tensor:
    """One index per row of ``probs`` (B, N), drawn as ``torch.multinomial(probs, 1)`` -> (B, 1)."""
    if not per_row(generator):
        return torch.multinomial(probs, 1, generator=generator)
    if len(generator) != probs.shape[0]:  # type: ignore[arg-type]
        raise ValueError(f"{len(generator)} row generators for {probs.shape[0]} rows")  # type: ignore[arg-type]
    return torch.cat([torch.multinomial(probs[i:i + 1], 1, generator=g)
                      for i, g in enumerate(generator)])  # type: ignore[arg-type]
