"""The one training loop of every policy, readable in one place.

A model exposes ``compute_loss(batch) -> scalar tensor``; a ``sample_batch()`` callable draws batches (torchrl
replay buffers draw from torch's global generator). Every ``checkpoint_every`` steps the loop writes the run's
checkpoint (``learning.checkpoints``) atomically: weights, EMA weights, optimizer, LR scheduler, step and
torch's RNG state. Rerunning the same command resumes from it and, because the RNG state comes back, draws the
same batches an uninterrupted run would have drawn — the final weights are identical.

``device`` moves the model (normalisers included) and each batch there; batches are still drawn, and every
augmentation's random numbers still come, from torch's CPU generator (``learning.device``), so the checkpoint's
CPU RNG state is all a resume needs. Weights are saved as they are and loaded onto the CPU
(``learning.checkpoints``), so a run trained on a GPU resumes or acts on any device.

Launched by ``torchrun`` (``WORLD_SIZE`` > 1) the loop trains data-parallel (``learning.train.distributed``):
``torch.distributed`` with gloo on the CPU or nccl on CUDA (rank r on ``cuda:LOCAL_RANK``), the model's loss
wrapped in ``DistributedDataParallel``, and ``config.batch_size`` still the global batch: each rank trains on
its ``batch_size // world_size`` rows of the batch every rank draws, and the loss's random numbers are drawn at
the global size and sliced the same way, so the ranks together compute the one-process step (same batches,
same noise, the same averaged gradient of the mean losses) and keep identical weights, EMA and RNG state. Only
rank 0 writes the run folder (run.json, loss.csv with the global batch's loss, checkpoints, the plot) and shows
the progress bar; every rank resumes from the same checkpoint, so a run may resume with another process count.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import random
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.io import write_atomic, writing_folder
from learning.checkpoints import checkpoint_meta, checkpoint_path, load_checkpoint, save_checkpoint
from learning.device import autocast, backward_step, check_amp, grad_scaler, to_device
from learning.optim import TrainConfig, cosine_with_warmup, make_ema, make_optimizer, update_ema
from learning.train.distributed import (
    GlobalBatchDraws,
    Ranks,
    barrier,
    check_batch_split,
    data_parallel,
    launched_ranks,
    mean_over_ranks,
    process_group,
    rank_share,
)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def train(model: nn.Module, sample_batch: Callable[[], Any], config: TrainConfig, run_dir: str | Path,
          run_meta: dict[str, Any] | None = None, progress: bool = True,
          stop_after: int | None = None, device: str | torch.device = "cpu", amp: str = "off") -> dict[str, Any]:
    """Train (or resume) ``model`` into ``run_dir``; returns a summary with the final loss and timings.

    ``device``: where the model and each batch go (``learning.device.resolve_device``). ``amp``: ``"bf16"`` or
    ``"fp16"`` (CUDA only) runs the loss under autocast (fp16 with a gradient scaler, kept in the checkpoint).

    ``stop_after`` ends this call early after that many steps (the run can be resumed later). Build the
    model after ``seed_everything(config.seed)``: its initial weights come from the generator at that time.
    The run folder is locked while it trains (``dexcraft_pb.io.FolderLock``): a second training into the same
    folder waits for this one, then resumes from its last checkpoint.

    Under ``torchrun`` (``WORLD_SIZE`` > 1) every rank calls this with the same arguments and the run trains
    data-parallel (module docstring); ``config.batch_size`` must split evenly over the ranks.
    """
    ranks = launched_ranks()
    check_batch_split(config.batch_size, ranks)
    # rank 0 holds the folder's lock; the others read the checkpoint only once it does (the barrier)
    with (process_group(ranks, torch.device(device)) as rank_device,
          writing_folder(run_dir) if ranks.main else contextlib.nullcontext()):
        barrier(ranks)
        return _train(model, sample_batch, config, Path(run_dir), run_meta, progress, stop_after, rank_device,
                      amp, ranks)


def _train(model: nn.Module, sample_batch: Callable[[], Any], config: TrainConfig, run_dir: Path,
           run_meta: dict[str, Any] | None, progress: bool, stop_after: int | None, device: torch.device,
           amp: str, ranks: Ranks) -> dict[str, Any]:
    check_amp(amp, device)
    ckpt_path = checkpoint_path(run_dir)
    model.to(device)  # before the optimizer and the EMA copy, so their state lives there too
    scaler = grad_scaler(device, amp)
    optimizer = make_optimizer(model, config)
    scheduler = cosine_with_warmup(optimizer, config.warmup_steps, config.steps)
    ema = make_ema(model, config.ema_max_decay) if config.ema_max_decay > 0 else None
    meta = {"train_config": asdict(config), **(run_meta or {})}
    step = 0
    if ckpt_path.exists():
        state = load_checkpoint(ckpt_path)
        if checkpoint_meta(state).get("train_config") != json.loads(json.dumps(meta["train_config"])):
            raise DexcraftError(f"{run_dir}: holds a run with another training config; use a new --out")
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        step = int(state["step"])
        if ema is not None:
            ema.module.load_state_dict(state["ema"])
            ema.n_averaged.fill_(step + 1)
        if scaler is not None and "grad_scaler" in state:
            scaler.load_state_dict(state["grad_scaler"])
        torch.set_rng_state(state["torch_rng"])
    else:
        seed_everything(config.seed)
        if ranks.main:
            run_dir.mkdir(parents=True, exist_ok=True)
            write_atomic(run_dir / "run.json", json.dumps(meta, indent=2) + "\n")
    log_path = run_dir / "loss.csv"
    if ranks.main and step == 0:
        log_path.unlink(missing_ok=True)  # a run killed before its first checkpoint starts over, log included
    elif ranks.main:
        _truncate_log(log_path, step)
    share = config.batch_size // ranks.world
    loss_of = data_parallel(model) if ranks.distributed else model.compute_loss
    bar = None
    if progress and ranks.main:
        from tqdm import tqdm

        bar = tqdm(total=config.steps, initial=step, desc=meta.get("name", "train"), unit="step")
    start, start_step = time.perf_counter(), step
    last_loss = math.nan
    model.train()
    with log_path.open("a", newline="") if ranks.main else contextlib.nullcontext() as log_file:
        writer = csv.writer(log_file) if log_file is not None else None
        if writer is not None and log_path.stat().st_size == 0:  # fresh, or a kill left it before its header
            writer.writerow(["step", "loss", "lr"])
            log_file.flush()
        while step < config.steps and (stop_after is None or step - start_step < stop_after):
            batch = to_device(rank_share(sample_batch(), ranks, share), device)
            with autocast(device, amp), (GlobalBatchDraws(ranks, share) if ranks.distributed
                                           else contextlib.nullcontext()):
                loss = loss_of(batch)
            global_loss = mean_over_ranks(loss, ranks)  # every rank sees it, so all stop together on a NaN
            if not torch.isfinite(global_loss):
                raise DexcraftError(f"loss became {global_loss.item()} at step {step}: check the data and the "
                                    "learning rate")
            optimizer.zero_grad(set_to_none=True)
            backward_step(loss, model, optimizer, scaler, config.grad_clip)
            scheduler.step()
            step += 1
            if ema is not None:
                update_ema(ema, model)
            last_loss = float(global_loss)
            if writer is not None and (step % config.log_every == 0 or step == config.steps):
                writer.writerow([step, f"{last_loss:.6g}", f"{scheduler.get_last_lr()[0]:.3g}"])
                log_file.flush()
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{last_loss:.4f}")
            if ranks.main and (step % config.checkpoint_every == 0 or step == config.steps):
                save_checkpoint(ckpt_path, {
                    "model": model.state_dict(), "ema": ema.module.state_dict() if ema is not None else {},
                    "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(), "step": step,
                    "torch_rng": torch.get_rng_state(), "meta": json.dumps(meta),
                    **({"grad_scaler": scaler.state_dict()} if scaler is not None else {}),
                })
    if bar is not None:
        bar.close()
    elapsed = time.perf_counter() - start
    done = step >= config.steps
    if done and ranks.main:
        plot_loss(log_path, run_dir / "loss.png")
    return {"step": step, "done": done, "final_loss": last_loss, "wall_time_s": round(elapsed, 2),
            "steps_per_s": round((step - start_step) / elapsed, 3) if elapsed > 0 else 0.0}


def _truncate_log(path: Path, step: int) -> None:
    """Drop log rows past ``step`` (a resumed run redoes the steps after its last checkpoint)."""
    if not path.exists():
        return
    rows = list(csv.reader(path.open()))
    kept = [rows[0]] + [r for r in rows[1:] if r and r[0].isdigit() and int(r[0]) <= step] if rows else []
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", newline="") as f:
        csv.writer(f).writerows(kept)
    os.replace(tmp, path)


def plot_loss(csv_path: Path, png_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(csv_path.open()))
    if not rows:
        return
    steps = [int(r["step"]) for r in rows]
    losses = [float(r["loss"]) for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(steps, losses)
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    if min(losses) > 0:  # NLL losses can be negative; only positive curves get a log axis
        ax.set_yscale("log")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = png_path.with_name(f".{png_path.stem}.tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, png_path)
