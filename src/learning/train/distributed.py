"""Data-parallel training under ``torchrun``: the process group, each rank's share of a batch, and the loss's draws.

``torchrun --nproc-per-node N ...`` starts N copies of a training command with ``WORLD_SIZE``, ``RANK`` and
``LOCAL_RANK`` set; the trainer (``learning.train.trainer``) then trains one model with
``DistributedDataParallel`` (gloo on the CPU, nccl on CUDA; rank r on ``cuda:LOCAL_RANK``).

Every rank trains exactly what one process would at the same global batch, step for step:

* every rank seeds (or restores) torch's global generator identically, draws the full global batch and keeps
  its contiguous slice (:func:`rank_share`), so the ranks' slices are, together, the one-process batch;
* the loss's own random numbers (point subsets, jitter, sub-goal noise, diffusion noise and steps) are drawn
  at the global batch's size as well and sliced the same way (:class:`GlobalBatchDraws`), so the ranks'
  generators advance exactly as the one process's does and a checkpoint's single RNG state resumes every rank
  (with any number of ranks, one included);
* the losses are means over equally sized shares, so DDP's gradient average is the one-process gradient.

What this costs (laptop low level, batch 64 over 2 ranks, 1 thread each, a 0.41-0.49 s step): each rank draws
and gathers the whole batch, 28 ms instead of 12 ms for its own half, and the loss's draws at the global size
add ~15 ms; a G2D set that re-renders its point clouds renders the whole batch on every rank. What stays
per-rank: BatchNorm statistics (the high level's PointNet++) are each rank's share's, as in any DDP run without
``SyncBatchNorm`` (torch's is GPU-only), so that level's run is a different run from one process's (10 steps
at batch 8 on the tiny test set: final loss -235.8 against -221.7).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn
from torch.nn import functional
from torch.overrides import TorchFunctionMode

from dexcraft_pb.errors import DexcraftError


@dataclass(frozen=True)
class Ranks:
    """This process's place among the training processes (one process: rank 0 of 1)."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        """Rank 0 writes the run folder (log, checkpoints, run.json) and shows the progress bar."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world > 1


def launched_ranks() -> Ranks:
    """The ranks ``torchrun`` set in the environment (``WORLD_SIZE``, ``RANK``, ``LOCAL_RANK``)."""
    try:
        world = int(os.environ.get("WORLD_SIZE", "1"))
        if world <= 1:
            return Ranks()
        return Ranks(int(os.environ["RANK"]), world, int(os.environ.get("LOCAL_RANK", os.environ["RANK"])))
    except (KeyError, ValueError) as err:
        raise DexcraftError(f"WORLD_SIZE={os.environ.get('WORLD_SIZE')} but RANK/LOCAL_RANK are missing or not "
                            f"integers ({err}); start data-parallel training with torchrun") from None


def check_batch_split(batch_size: int, ranks: Ranks) -> int:
    """Each rank's share of the global ``batch_size``; a batch that does not split evenly is refused."""
    if batch_size % ranks.world:
        raise DexcraftError(f"a batch of {batch_size} does not split over {ranks.world} processes: choose a "
                            f"--batch-size divisible by {ranks.world}")
    return batch_size // ranks.world


@contextlib.contextmanager
def process_group(ranks: Ranks, device: torch.device) -> Iterator[torch.device]:
    """Join the ranks' process group for the block (nothing for one process); yields this rank's device
    (``cuda:LOCAL_RANK`` when ``device`` is a CUDA device)."""
    if not ranks.distributed:
        yield device
        return
    import torch.distributed as dist

    backend = "nccl" if device.type == "cuda" else "gloo"
    if not dist.is_available() or not dist.is_backend_available(backend):
        raise DexcraftError(f"data-parallel training on {device.type} needs torch.distributed's {backend} backend, "
                            f"which this torch {torch.__version__} lacks")
    if device.type == "cuda":
        if ranks.local_rank >= torch.cuda.device_count():
            raise DexcraftError(f"LOCAL_RANK {ranks.local_rank} has no GPU: torch sees "
                                f"{torch.cuda.device_count()}; start at most that many processes per machine")
        device = torch.device("cuda", ranks.local_rank)
        torch.cuda.set_device(device)
    created = not dist.is_initialized()
    if created:
        dist.init_process_group(backend, rank=ranks.rank, world_size=ranks.world)
    try:
        yield device
    finally:
        if created:
            dist.destroy_process_group()


def barrier(ranks: Ranks) -> None:
    if ranks.distributed:
        import torch.distributed as dist

        dist.barrier()


def rank_share(batch: Any, ranks: Ranks, share: int) -> Any:
    """Rank r's rows ``[r * share, (r + 1) * share)`` of a global batch (a TensorDict, a tensor, or a dict,
    tuple or list of them)."""
    if not ranks.distributed:
        return batch
    rows = slice(ranks.rank * share, (ranks.rank + 1) * share)
    if isinstance(batch, dict):
        return {key: rank_share(value, ranks, share) for key, value in batch.items()}
    if isinstance(batch, tuple | list):
        return type(batch)(rank_share(value, ranks, share) for value in batch)
    return batch[rows]


class LossModule(nn.Module):
    """``forward(batch)`` is ``model.compute_loss(batch)``: DDP syncs gradients of what runs through forward."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, batch: Any) -> torch.Tensor:
        return self.model.compute_loss(batch)


def data_parallel(model: nn.Module) -> nn.Module:
    """``model``'s loss as a DDP module (its gradients averaged over the ranks after backward).

    ``static_graph``: every step's loss uses the same parameters, so DDP finds any unused ones once instead of
    walking the graph every step; the inputs are already on the device (``device_ids`` None: DDP would turn a
    TensorDict batch into a dict when moving it); buffers (normalisers) are the same on every rank, so they are
    not broadcast each step.
    """
    from torch.nn.parallel import DistributedDataParallel

    return DistributedDataParallel(LossModule(model), static_graph=True)


def mean_over_ranks(loss: torch.Tensor, ranks: Ranks) -> torch.Tensor:
    """The global batch's loss: the mean of the ranks' (detached) losses over equally sized shares."""
    if not ranks.distributed:
        return loss.detach()
    import torch.distributed as dist

    total = loss.detach().clone()
    dist.all_reduce(total)
    return total / ranks.world


_FACTORIES = (torch.rand, torch.randn, torch.randint)
_LIKE = (torch.rand_like, torch.randn_like, torch.randint_like)
_IN_PLACE = (torch.Tensor.normal_, torch.Tensor.uniform_, torch.Tensor.random_, torch.Tensor.exponential_,
             torch.Tensor.cauchy_, torch.Tensor.log_normal_, torch.Tensor.geometric_)
# Draws whose numbers depend on per-row inputs: their global-batch draw needs the other ranks' rows.
_REFUSED = (torch.bernoulli, torch.Tensor.bernoulli, torch.Tensor.bernoulli_, torch.multinomial,
            torch.Tensor.multinomial, torch.normal, torch.poisson, torch.randperm, functional.rrelu)
_DROPOUTS = (functional.dropout, functional.dropout1d, functional.dropout2d, functional.dropout3d,
             functional.alpha_dropout, functional.feature_alpha_dropout, torch.dropout, torch.alpha_dropout,
             torch.feature_dropout, torch.feature_alpha_dropout)


class GlobalBatchDraws(TorchFunctionMode):
    """Inside one rank's loss, each random draw is made at the global batch's size and the rank keeps its rows.

    A draw of leading size L (a multiple of the rank's share ``share``: one row per sample, or ``To`` rows per
    sample, batch-major) is drawn as ``L * world`` rows from the same generator and sliced to rows
    ``[rank * L, (rank + 1) * L)``: the numbers one process draws for these samples, and the generator ends
    where that process's ends. A draw that does not scale with the batch, or that depends on per-row inputs
    (multinomial, bernoulli, dropout), is refused with the function's name.
    """

    def __init__(self, ranks: Ranks, share: int) -> None:
        super().__init__()
        self.ranks, self.share = ranks, share

    def __torch_function__(self, func: Any, types: Any, args: tuple = (), kwargs: dict | None = None) -> Any:
        kwargs = dict(kwargs or {})
        if func in _FACTORIES:
            return self._factory(func, args, kwargs)
        if func in _LIKE:
            return self._rows(func(self._full_like(args[0]), *args[1:], **kwargs), args[0].shape)
        if func in _IN_PLACE:
            full = self._full_like(args[0])
            func(full, *args[1:], **kwargs)
            with torch.no_grad():
                args[0].copy_(self._rows(full, args[0].shape))
            return args[0]
        if func in _REFUSED or (func in _DROPOUTS and _drops(args, kwargs)):
            raise DexcraftError(f"the loss draws with {getattr(func, '__name__', func)}, which data-parallel "
                                "training cannot split into what one process draws; train with one process")
        return func(*args, **kwargs)

    def _factory(self, func: Any, args: tuple, kwargs: dict) -> torch.Tensor:
        if "size" in kwargs:
            shape, prefix = tuple(kwargs.pop("size")), args
        elif func is torch.randint:
            shape, prefix = tuple(args[-1]), args[:-1]
        elif len(args) == 1 and not isinstance(args[0], int):
            shape, prefix = tuple(args[0]), ()
        else:
            shape, prefix = tuple(args), ()
        return self._rows(func(*prefix, self._global(shape), **kwargs), shape)

    def _global(self, shape: tuple[int, ...]) -> tuple[int, ...]:
        if not shape or shape[0] % self.share:
            raise DexcraftError(f"the loss draws a random {tuple(shape)} tensor, which does not scale with the "
                                f"rank's {self.share} samples; data-parallel training cannot split it")
        return (shape[0] * self.ranks.world, *shape[1:])

    def _full_like(self, tensor: torch.Tensor) -> torch.Tensor:
        return torch.empty(self._global(tuple(tensor.shape)), dtype=tensor.dtype, device=tensor.device)

    def _rows(self, full: torch.Tensor, shape: tuple[int, ...]) -> torch.Tensor:
        return full[self.ranks.rank * shape[0]:(self.ranks.rank + 1) * shape[0]]


def _drops(args: tuple, kwargs: dict) -> bool:
    """Whether a dropout call draws: p > 0 in training (positional or keyword, either function family)."""
    p = args[1] if len(args) > 1 else kwargs.get("p", 0.5)
    training = args[2] if len(args) > 2 else kwargs.get("training", kwargs.get("train", True))
    return bool(training) and float(p) > 0
