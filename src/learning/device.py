"""Where the networks run: ``--device`` and ``--amp`` of every learning command, parsed and resolved in one place.

``--device auto`` (the default) is ``cuda`` when torch sees a CUDA GPU and ``cpu`` otherwise; ``cpu``, ``cuda``
and ``cuda:N`` name one. Whatever the device, torch's CPU generator draws the batches and every training
augmentation (``learning.data.augment``, the diffusion noise), so a CPU run is what it always was and a resumed
run draws what an uninterrupted one would have. ``--amp`` runs the forward pass under ``torch.autocast``: bf16 on
CUDA or the CPU, fp16 (with a gradient scaler) on CUDA only. On the CPU, bf16 paid on this project's 2-core AMD
EPYC with AVX512-BF16 (``dexcraft bench train --device cpu``, laptop preset, 1 thread, medians of 3: low level
97 -> 122 samples/s, 1.26x; high level 17.0 -> 23.8, 1.4x); a CPU without native bf16 may be slower.

Parsing imports no torch (``--help`` stays fast); resolving does.
"""

from __future__ import annotations

import argparse
import contextlib
import re
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

from dexcraft_pb.errors import DexcraftError

if TYPE_CHECKING:
    import torch

DEVICE_PATTERN = re.compile(r"auto|cpu|cuda(:\d+)?")
AMP_MODES = ("off", "bf16", "fp16")
DEVICE_HELP = ("where the networks run: auto, cpu, cuda or cuda:N; auto is cuda when torch sees a CUDA GPU, "
               "else cpu (default: auto)")
AMP_HELP = ("mixed precision of the forward pass (torch.autocast): bf16 on CUDA or the CPU (measured 1.26x the "
            "low level's and 1.4x the high level's training samples/s on an AVX512-BF16 CPU; slower on CPUs "
            "without native bf16), fp16 with a gradient scaler on CUDA only (default: off, full float32)")


def device_name(value: str) -> str:
    """argparse type of ``--device``: the spelling only (whether the GPU exists is checked when it is used)."""
    if not DEVICE_PATTERN.fullmatch(value):
        raise argparse.ArgumentTypeError(f"must be auto, cpu, cuda or cuda:N, got {value!r}")
    return value


def add_device_flags(parser: argparse.ArgumentParser, amp: bool = False) -> None:
    """``--device`` (and, for training commands, ``--amp``), the same on every command."""
    parser.add_argument("--device", type=device_name, default="auto", metavar="{auto,cpu,cuda,cuda:N}",
                        help=DEVICE_HELP)
    if amp:
        parser.add_argument("--amp", choices=AMP_MODES, default="off", help=AMP_HELP)


def resolve_device(name: str) -> torch.device:
    """``auto``, ``cpu``, ``cuda`` or ``cuda:N`` as a ``torch.device``; a GPU that is not there is one clear error."""
    import torch

    if not DEVICE_PATTERN.fullmatch(name):
        raise DexcraftError(f"--device {name}: must be auto, cpu, cuda or cuda:N")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cpu":
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise DexcraftError(f"--device {name}: torch sees no CUDA GPU (torch {torch.__version__}, "
                            f"torch.cuda.is_available() is False); use --device cpu or auto")
    index = int(name.split(":")[1]) if ":" in name else 0  # the first visible GPU, as torch's "cuda" means
    if index >= torch.cuda.device_count():
        raise DexcraftError(f"--device {name}: torch sees {torch.cuda.device_count()} CUDA GPU(s), "
                            f"cuda:0..cuda:{torch.cuda.device_count() - 1}")
    return torch.device("cuda", index)


def check_amp(amp: str, device: torch.device) -> None:
    """``--amp fp16`` needs a CUDA device (its gradient scaler and fp16 kernels are CUDA's); bf16 runs anywhere."""
    if amp not in AMP_MODES:
        raise DexcraftError(f"--amp {amp}: must be one of {', '.join(AMP_MODES)}")
    if amp == "fp16" and device.type != "cuda":
        raise DexcraftError(f"--amp fp16 runs on CUDA only (this run is on {device}); use --amp bf16 or off")


@contextlib.contextmanager
def autocast(device: torch.device, amp: str) -> Iterator[None]:
    """The forward pass's mixed-precision context: ``torch.autocast`` for bf16/fp16, nothing for ``off``."""
    import torch

    if amp == "off":
        yield
        return
    with torch.autocast(device_type=device.type, dtype=torch.bfloat16 if amp == "bf16" else torch.float16):
        yield


def grad_scaler(device: torch.device, amp: str) -> torch.amp.GradScaler | None:
    """fp16's gradient scaler (fp16 gradients underflow without it); None for ``off`` and bf16."""
    import torch

    return torch.amp.GradScaler(device.type) if amp == "fp16" else None


def backward_step(loss: torch.Tensor, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
                  scaler: torch.amp.GradScaler | None = None, grad_clip: float = 0.0) -> None:
    """Backward, optional gradient-norm clipping, optimizer step; with a scaler the gradients are unscaled
    before clipping and a step whose scaled gradients overflowed is skipped (the scale then drops)."""
    import torch

    if scaler is None:
        loss.backward()
        if grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
        optimizer.step()
        return
    scaler.scale(loss).backward()
    if grad_clip > 0:
        scaler.unscale_(optimizer)
        torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
    scaler.step(optimizer)
    scaler.update()


def synchronize(device: torch.device) -> None:
    """Wait for the device's queued work (CUDA runs asynchronously, so a timer must wait before it reads)."""
    import torch

    if device.type == "cuda":
        torch.cuda.synchronize(device)


def to_device(batch: Any, device: torch.device) -> Any:
    """A batch (TensorDict, tensor, or a dict, tuple or list of them) on ``device``; on the CPU the very same
    objects."""
    if device.type == "cpu":
        return batch
    if isinstance(batch, dict):
        return {key: to_device(value, device) for key, value in batch.items()}
    if isinstance(batch, tuple | list):
        return type(batch)(to_device(value, device) for value in batch)
    return batch.to(device) if hasattr(batch, "to") else batch
