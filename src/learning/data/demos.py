"""Opening a LEAP demo dataset for learning: the checks every trainer and evaluator makes before reading it."""

from __future__ import annotations

from pathlib import Path

from dexcraft_pb.demos.dataset import DemoDataset
from dexcraft_pb.errors import DexcraftError
from learning.data.keys import LOW_OBS_KEYS


def open_demos(path: str | Path, task: str | None, required_keys: tuple[str, ...] = LOW_OBS_KEYS) -> DemoDataset:
    """A LEAP demo dataset of ``task`` holding ``required_keys``, or one clear error."""
    dataset = DemoDataset(path, required_keys=required_keys)
    if dataset.meta.get("hand") != "leap":
        raise DexcraftError(f"{path}: holds {dataset.meta.get('hand')!r}-hand demos; the policy needs 'leap'")
    if task is not None and dataset.meta.get("task") != task:
        raise DexcraftError(f"{path}: holds {dataset.meta.get('task')!r} demos, not {task!r}")
    if len(dataset) == 0:
        raise DexcraftError(f"{path}: the dataset holds no trajectories")
    return dataset
