"""Evaluation episodes as Ray tasks: the local workers' chunks of seeds, on a cluster without a shared filesystem.

Each chunk of seeds (``rollout._chunks``, the split the local workers get) is one Ray task that steps
``batch_envs`` environments exactly as a local worker does (``rollout.episode_stream``) and streams every finished
episode back to the driver (a Ray generator task), which journals and aggregates it as the local path does; an
episode's GIF comes back as bytes and is written by the driver. The policy factory travels pickled in the task.

A run folder is not assumed visible to the workers: :class:`ShippedRun` is a method's factory whose folders (the
run's levels, the oracle's demos) are packed once into a tar, put in the object store (``ray.put``) and unpacked in
a temporary folder inside each task, where the method's own factory is rebuilt on them. The weights thus load
exactly as locally (same files, same code), so the results are the local path's.
"""

from __future__ import annotations

import dataclasses
import io
import os
import shutil
import tarfile
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from dexcraft_pb.cluster import ray_module
from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.io import LOCK_NAME, output_error
from learning.policies.registry import ActOptions, get_method

VIDEO_BYTES = "video_gif"  # a result's GIF on its way from a task to the driver


class ShippedRun:
    """``method``'s policy factory on ``run`` (``Method.actor``), whose folders travel with the Ray tasks.

    Called locally it is the method's own factory on the run. :meth:`folders` names what a worker needs;
    :meth:`at` is the same factory on those folders unpacked under another root.
    """

    def __init__(self, method: str, run: str, task: str, options: ActOptions) -> None:
        self.method, self.run, self.task, self.options = method, str(run), task, options

    def folders(self) -> dict[str, str]:
        """Name in the shipment -> local folder: the levels the method evaluates (and the oracle's demos)."""
        levels = get_method(self.method).needed_levels()
        folders = {f"run/{level}": str(Path(self.run) / level) for level in levels}
        if self.options.demos is not None:
            folders["demos"] = self.options.demos
        return folders

    def at(self, root: str | os.PathLike[str]) -> Callable[[Any], Any]:
        """The method's factory on the folders unpacked under ``root``."""
        root = Path(root)
        options = self.options
        if options.demos is not None:
            options = dataclasses.replace(options, demos=str(root / "demos"))
        return get_method(self.method).actor(str(root / "run"), self.task, options)

    def __call__(self, env: Any) -> Any:
        return get_method(self.method).actor(self.run, self.task, self.options)(env)


def pack_folders(folders: dict[str, str]) -> bytes:
    """A tar (in memory) of each folder under its name; lock files of a writer stay behind."""
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w") as tar:
        for name, folder in folders.items():
            if not Path(folder).is_dir():
                raise DexcraftError(f"{folder}: no such folder to send to the Ray workers")
            tar.add(folder, arcname=name, filter=lambda m: None if Path(m.name).name == LOCK_NAME else m)
    return buffer.getvalue()


def unpack(data: bytes, root: str | os.PathLike[str]) -> None:
    """Unpack a tar made by :func:`pack_folders` (or a matrix cell) under ``root``; no member leaves it."""
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(root, filter="data")


def ray_run_all(address: str, task: str, factory: Any, chunks: list[list[int]], video_dir: str | None,
                video_seeds: set[int], env_kwargs: dict[str, Any], batch_envs: int,
                finished: Callable[[dict[str, Any]], None]) -> None:
    """Every chunk of seeds as one Ray task; each result is handed to ``finished`` as it arrives."""
    if not chunks:
        return
    ray = ray_module(address)
    shipment = ray.put(pack_folders(factory.folders())) if isinstance(factory, ShippedRun) else None
    remote = ray.remote(num_cpus=1)(_chunk_task)
    live = [remote.remote(task, factory, shipment, chunk, video_dir is not None, video_seeds & set(chunk),
                          env_kwargs, batch_envs) for chunk in chunks]
    try:
        while live:
            (ready,), _ = ray.wait(live, num_returns=1)
            try:
                result = ray.get(next(ready))
            except StopIteration:
                live.remove(ready)
                continue
            except ray.exceptions.RayTaskError as err:
                if isinstance(err.cause, DexcraftError):
                    raise DexcraftError(str(err.cause)) from None
                raise RuntimeError(f"an evaluation task failed:\n{err}") from None
            finished(_received(result, video_dir))
    finally:
        for generator in live:  # an error or Ctrl-C here: the other chunks stop too
            ray.cancel(generator, force=True)


def _chunk_task(task: str, factory: Any, shipment: bytes | None, seeds: list[int], videos: bool,
                video_seeds: set[int], env_kwargs: dict[str, Any], batch_envs: int) -> Iterator[dict[str, Any]]:
    """One chunk on a worker (a Ray generator task): the run unpacked in a temporary folder, GIFs as bytes."""
    root = Path(tempfile.mkdtemp(prefix="dexcraft_eval_"))
    try:
        if shipment is not None:
            unpack(shipment, root / "inputs")
            factory = factory.at(root / "inputs")
        video_dir = str(root / "videos") if videos else None
        from learning.eval.rollout import episode_stream

        for result in episode_stream(task, factory, seeds, video_dir, video_seeds, env_kwargs, batch_envs):
            if "video" in result:
                result[VIDEO_BYTES] = Path(result.pop("video")).read_bytes()
            yield result
    finally:
        shutil.rmtree(root, ignore_errors=True)


def _received(result: dict[str, Any], video_dir: str | None) -> dict[str, Any]:
    """A task's result as the local path has it: its GIF written to ``video_dir`` under the local name."""
    gif = result.pop(VIDEO_BYTES, None)
    if gif is not None and video_dir is not None:
        path = Path(video_dir) / f"eval_episode_{result['seed']}.gif"
        write_bytes(path, gif)
        result["video"] = str(path)
    return result


def write_bytes(path: Path, data: bytes) -> None:
    """``data`` to ``path`` through a temporary file and a rename (never half a file)."""
    tmp = path.with_name(f".{path.name}.part")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise output_error(path, err) from None
