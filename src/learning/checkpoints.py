"""Run folders and their checkpoints: where a run keeps its weights, and how they are saved and loaded safely.

A run folder holds ``checkpoints/last.pt`` (written atomically by the trainer), ``run.json``, ``loss.csv`` and
``loss.png``. Checkpoints hold only tensors and plain containers, so they load with
``torch.load(..., weights_only=True)``: a checkpoint can never run code.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch

from dexcraft_pb.errors import DexcraftError


def checkpoint_path(run: str | Path) -> Path:
    """The checkpoint a run folder trains into and is loaded from."""
    return Path(run) / "checkpoints" / "last.pt"


def has_checkpoint(run: str | Path) -> bool:
    return checkpoint_path(run).is_file()


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    """Write ``payload`` through a temporary file and a rename: a killed writer leaves the last good one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """A checkpoint, loaded safely (``weights_only``); bad files raise one clear error."""
    path = Path(path)
    if not path.is_file():
        raise DexcraftError(f"{path}: no such checkpoint")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for corrupt or foreign files
        raise DexcraftError(f"{path}: not a readable checkpoint ({type(err).__name__})") from None


def checkpoint_meta(state: dict[str, Any]) -> dict[str, Any]:
    """The run metadata a checkpoint carries (``kind``, ``task``, ``policy_config``, ``train_config``, ...)."""
    return json.loads(state["meta"])
