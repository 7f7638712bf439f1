"""Opening a LEAP demo dataset for learning: the checks every trainer and evaluator makes before reading it."""

from __future__ import annotations

from pathlib import Path

from dexcraft_pb.demos.dataset import DemoDataset
from dexcraft_pb.errors import DexcraftError
from learning.data.keys import LOW_OBS_KEYS


def open_demos(path: str | Path, task: str | None, required_keys: tuple[str, ...] = LOW_OBS_KEYS,
               num_demos: int | None = None) -> DemoDataset:
    """A LEAP demo dataset of ``task`` holding ``required_keys``, or one clear error.

    ``num_demos``: only the set's first ``num_demos`` trajectories in stored order (:meth:`DemoDataset.head`), so
    every sampler built on it sees those alone and budgets cut from one set are nested; None: all of them.
    """
    dataset = DemoDataset(path, required_keys=required_keys)
    if dataset.meta.get("hand") != "leap":
        raise DexcraftError(f"{path}: holds {dataset.meta.get('hand')!r}-hand demos; the policy needs 'leap'")
    if task is not None and dataset.meta.get("task") != task:
        raise DexcraftError(f"{path}: holds {dataset.meta.get('task')!r} demos, not {task!r}")
    if len(dataset) == 0:
        raise DexcraftError(f"{path}: the dataset holds no trajectories")
    if num_demos is not None:
        if num_demos > len(dataset):
            raise DexcraftError(f"--num-demos {num_demos}: {path} holds only {len(dataset)} trajectories")
        dataset = dataset.head(num_demos)
    return dataset
