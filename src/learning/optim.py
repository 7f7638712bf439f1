"""Training hyperparameters, the optimiser, the learning-rate schedule and the EMA: one home for all policies.

Every policy config carries a :class:`TrainConfig` preset (laptop and paper values); the trainer
(``learning.train.trainer``) and the benchmarks build their optimiser, schedule and EMA here, so what is
measured is what trains.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import torch
from torch import Tensor, nn
from torch.optim.lr_scheduler import LambdaLR
from torch.optim.swa_utils import AveragedModel


@dataclass(frozen=True)
class TrainConfig:
    """Attributes:
    steps: optimizer steps in total.
    batch_size: samples per step (windows for the low level, frames for the high level).
    lr, betas, weight_decay: AdamW (paper: 1e-4, (0.95, 0.999), 1e-6 for the low level).
    warmup_steps: linear warm-up before the cosine decay (paper: 500); :meth:`for_run` caps it at a tenth of
        the run, so a short run still spends most of its steps at a useful learning rate.
    ema_max_decay: EMA decay cap (paper: 0.9999); 0 disables the EMA.
    checkpoint_every, log_every: in steps.
    seed: seeds torch, numpy and random at the start of a fresh run.
    grad_clip: max gradient norm (0: off).
    """

    steps: int = 1000
    batch_size: int = 32
    lr: float = 1e-4
    betas: tuple[float, float] = (0.95, 0.999)
    weight_decay: float = 1e-6
    warmup_steps: int = 500
    ema_max_decay: float = 0.9999
    checkpoint_every: int = 200
    log_every: int = 10
    seed: int = 0
    grad_clip: float = 0.0

    def for_run(self, steps: int | None = None, batch_size: int | None = None, seed: int = 0) -> TrainConfig:
        """This preset for one run (None: the preset's steps / batch size): warm-up capped at a tenth of the
        run, ten checkpoints per run."""
        steps = steps or self.steps
        return replace(self, steps=steps, batch_size=batch_size or self.batch_size, seed=seed,
                       warmup_steps=min(self.warmup_steps, steps // 10), checkpoint_every=max(steps // 10, 1))


def steps_for_epochs(epochs: int, frames: int, batch_size: int) -> int:
    """Optimizer steps of ``epochs`` passes over ``frames`` training samples at ``batch_size``."""
    return math.ceil(epochs * frames / batch_size)


def make_optimizer(model: nn.Module, config: TrainConfig, fused: bool = False) -> torch.optim.AdamW:
    """AdamW over all of ``model``'s parameters."""
    return torch.optim.AdamW(model.parameters(), lr=config.lr, betas=config.betas,
                             weight_decay=config.weight_decay, fused=fused or None)


def cosine_with_warmup(optimizer: torch.optim.Optimizer, warmup: int, total: int) -> LambdaLR:
    """Linear warm-up then cosine decay to 0 (the schedule Diffusion Policy and LeRobot use)."""
    from diffusers.optimization import get_cosine_schedule_with_warmup

    return get_cosine_schedule_with_warmup(optimizer, num_warmup_steps=min(warmup, max(total - 1, 0)),
                                           num_training_steps=total)


def ema_decay(step: int, power: float = 0.75, inv_gamma: float = 1.0, max_decay: float = 0.9999) -> float:
    """Power warm-up EMA decay ``1 - (1 + step / inv_gamma) ** -power``, clamped to ``[0, max_decay]``.

    Early in training the average follows the weights closely (decay 0.41 at step 1, 0.97 at step 100 for
    power 0.75) and only approaches ``max_decay`` after about 2e5 updates.
    """
    if step <= 0:
        return 0.0
    return min(max_decay, max(0.0, 1.0 - (1.0 + step / inv_gamma) ** -power))


# torch.optim.swa_utils.AveragedModel holds the EMA: it is part of torch (no API drift between diffusers
# releases), it is a complete runnable copy of the module (``ema.module.predict_chunk(...)`` works), and its
# ``n_averaged`` counter is the step the decay warm-up needs.
def make_ema(model: nn.Module, max_decay: float, power: float = 0.75) -> AveragedModel:
    """EMA copy of ``model`` (its current weights); call :func:`update_ema` after every optimiser step.

    The n-th update averages with ``ema_decay(n)`` (0.41 at the first), counting from the copy.
    """

    def average(averaged: Sequence[Tensor], current: Sequence[Tensor], num_averaged: Tensor | int) -> None:
        decay = ema_decay(int(num_averaged), power=power, max_decay=max_decay)
        for avg, cur in zip(averaged, current, strict=True):
            avg.mul_(decay).add_(cur, alpha=1.0 - decay)

    ema = AveragedModel(model, multi_avg_fn=average)
    ema.n_averaged.fill_(1)  # the copy counts as the first average, so the first update uses ema_decay(1)
    for p in ema.parameters():
        p.requires_grad_(False)
    return ema


@torch.no_grad()
def update_ema(ema: AveragedModel, model: nn.Module) -> None:
    """Average ``model``'s parameters into ``ema``; buffers (normalisers) are copied as they are."""
    ema.update_parameters(model)
