"""Run folders and their checkpoints: where a run keeps its weights, and how they are saved and loaded safely.

A run folder holds ``checkpoints/last.pt`` (written atomically by the trainer), ``run.json``, ``loss.csv`` and
``loss.png``. Checkpoints hold only tensors and plain containers, so they load with
``torch.load(..., weights_only=True)``: a checkpoint can never run code. They load onto the CPU whatever device
trained them (``map_location="cpu"``); the loaders move the weights where they are asked to run. An fp16 run
(``--amp fp16``) also keeps its gradient scaler's state (``grad_scaler``, plain numbers).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import torch

from dexcraft_pb.errors import DexcraftError


def checkpoint_path(run: str | Path) -> Path:
    """The checkpoint a run folder trains into and is loaded from."""
    return Path(run) / "checkpoints" / "last.pt"


def file_digest(path: str | Path) -> str:
    """The sha256 of a file (a checkpoint's identity in evaluation records and transfer provenance)."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def has_checkpoint(run: str | Path) -> bool:
    return checkpoint_path(run).is_file()


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` through a temporary file and a rename: a killed writer leaves the last good one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)


# What the trainer stores in a checkpoint, with the type each entry must have.
CHECKPOINT_FIELDS: dict[str, type | tuple[type, ...]] = {
    "model": dict, "ema": dict, "optimizer": dict, "scheduler": dict, "step": int, "torch_rng": torch.Tensor,
    "meta": str,
}


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """A checkpoint, loaded safely (``weights_only``) and checked: the trainer's fields with their types, run
    metadata that is a JSON object, finite weights; bad files raise one clear error."""
    path = Path(path)
    if not path.is_file():
        raise DexcraftError(f"{path}: no such checkpoint")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for corrupt or foreign files
        raise DexcraftError(f"{path}: not a readable checkpoint ({type(err).__name__})") from None
    if not isinstance(state, dict):
        raise DexcraftError(f"{path}: not a dexcraft checkpoint (a {type(state).__name__}, not a dict)")
    for key, kind in CHECKPOINT_FIELDS.items():
        if not isinstance(state.get(key), kind) or isinstance(state.get(key), bool):
            raise DexcraftError(f"{path}: not a dexcraft checkpoint ({key!r} missing or of the wrong type)")
    _parse_meta(state["meta"], path)
    for group in ("model", "ema"):
        for name, value in state[group].items():
            if not isinstance(value, torch.Tensor):
                raise DexcraftError(f"{path}: {group} entry {name!r} is not a tensor")
            if value.is_floating_point() and not bool(torch.isfinite(value).all()):
                raise DexcraftError(f"{path}: {group} weights {name!r} hold NaN or inf")
    return state


def _parse_meta(text: str, where: object) -> dict[str, Any]:
    try:
        meta = json.loads(text)
    except json.JSONDecodeError:
        raise DexcraftError(f"{where}: the checkpoint's run metadata is not JSON") from None
    if not isinstance(meta, dict):
        raise DexcraftError(f"{where}: the checkpoint's run metadata is not a JSON object")
    return meta


def checkpoint_meta(state: dict[str, Any]) -> dict[str, Any]:
    """The run metadata a checkpoint carries (``kind``, ``task``, ``policy_config``, ``train_config``, ...)."""
    return _parse_meta(state["meta"], "checkpoint")
