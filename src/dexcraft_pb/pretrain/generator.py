"""G2D-Pretrain at scale: a generation job (grasp source, seed, settings) run into a resumable dataset folder.

:func:`generate` validates the job, opens the folder (:mod:`~dexcraft_pb.pretrain.folder` describes its layout;
:class:`~dexcraft_pb.pretrain.storage.PretrainStore` writes it), streams work units
(:mod:`~dexcraft_pb.pretrain.tasks`) through local or Ray workers (:mod:`~dexcraft_pb.pretrain.workers`) and
writes their outcomes strictly in attempt order, stopping at exactly ``num`` accepted trajectories. So the same
settings give bitwise-identical shards whatever the worker count, and a rerun after ``kill -9`` continues at
the first attempt not yet written. :class:`~dexcraft_pb.pretrain.reader.PretrainDataset` reads the result.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dexcraft_pb.pretrain.dexonomy import iter_dexonomy_grasps
from dexcraft_pb.pretrain.folder import GenerationError
from dexcraft_pb.pretrain.grasp_types import TYPE_WEIGHTS
from dexcraft_pb.pretrain.objects import default_cache_dir
from dexcraft_pb.pretrain.storage import PretrainStore
from dexcraft_pb.pretrain.tasks import SYNTH_SOURCES, AttemptResult, JobSpec
from dexcraft_pb.pretrain.trajectory_config import TrajectoryConfig
from dexcraft_pb.pretrain.workers import TaskIter, local_results, ray_results

SOURCES = ("synth", "dexonomy", "graspxl-style")
DEFAULT_SHARD_SIZE = 256
# Attempts per synthesized object: one 48-candidate batch often yields 30+ accepted grasps, so 32 wastes few;
# ~20 accepted trajectories per object is near Dexonomy's grasps-per-object ratio. Measured over a full type
# cycle: 2,450 valid trajectories per CPU core-hour with 32, 1,852 with 16 (the latter on a busier machine).
DEFAULT_SYNTH_GROUP = 32


@dataclass(frozen=True)
class GenerateConfig:
    """A generation job.

    Attributes:
        source: ``"synth"`` (the built-in synthesizer on procedural objects), ``"dexonomy"``, or
            ``"graspxl-style"`` (the synthesizer restricted to power grasps with widely sampled approach
            directions, :mod:`~dexcraft_pb.pretrain.graspxl_style`; not GraspXL data).
        source_path: the Dexonomy folder (``dexonomy`` only).
        num: accepted trajectories wanted in the folder.
        out: the dataset folder (reopened folders resume).
        workers: local worker processes (1 runs in this process).
        seed: the generation seed.
        ray_address: run on a Ray cluster at this address instead (``"auto"`` for the local one).
        approach_only: trajectories end at the grasp.
        store_pointcloud: keep float16 clouds per step instead of regenerating them at load time.
        shard_size: accepted trajectories per shard.
        synth_group: synthesizer attempts that share one object, grasp type and synthesis call.
        max_attempts: stop after this many attempts in total (default: 20 x num + 100).
        trajectory: the per-trajectory settings.
        type_weights: how the synthesizer picks grasp types (``grasp_types.TYPE_WEIGHTS``): ``"uniform"``
            cycles the 31 types; ``"paper"`` draws them in the proportions of the paper's Table 10.
    """

    source: str
    num: int
    out: str | Path
    source_path: str | Path | None = None
    workers: int = 1
    seed: int = 0
    ray_address: str | None = None
    approach_only: bool = False
    store_pointcloud: bool = False
    shard_size: int = DEFAULT_SHARD_SIZE
    synth_group: int = DEFAULT_SYNTH_GROUP
    max_attempts: int | None = None
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    type_weights: str = "uniform"

    def effective_trajectory(self) -> TrajectoryConfig:
        t = self.trajectory
        return TrajectoryConfig(t.motion, t.scene, t.filter, t.planner, self.approach_only, self.store_pointcloud)

    @property
    def group_size(self) -> int:
        return self.synth_group if self.source in SYNTH_SOURCES else 1


def _validate(config: GenerateConfig) -> tuple[str | None, tuple[str, ...]]:
    """Check the job before anything is written; returns (resolved source root, grasp files)."""
    if config.source not in SOURCES:
        raise GenerationError(f"unknown grasp source {config.source!r}; sources: {', '.join(SOURCES)}")
    if config.num < 1:
        raise GenerationError(f"--num must be at least 1, got {config.num}")
    if config.workers < 1:
        raise GenerationError(f"--workers must be at least 1, got {config.workers}")
    if config.type_weights not in TYPE_WEIGHTS:
        raise GenerationError(f"unknown --type-weights {config.type_weights!r}; choices: {', '.join(TYPE_WEIGHTS)}")
    if config.type_weights != "uniform" and config.source != "synth":
        raise GenerationError("--type-weights applies to --source synth (Dexonomy files carry their own types)")
    if config.shard_size < 1 or config.synth_group < 1:
        raise GenerationError("shard size and synthesizer group must be at least 1")
    if config.source in SYNTH_SOURCES:
        if config.source_path is not None:
            raise GenerationError(f"--source {config.source} takes no path (it synthesizes grasps of procedural "
                                  "objects)")
        try:
            import dexcraft_pb.pretrain.synth  # noqa: F401
        except ImportError as err:
            raise GenerationError(f"the grasp synthesizer is not available ({err})") from None
        return None, ()
    if config.source_path is None:
        raise GenerationError("--source dexonomy needs the Dexonomy folder: --source dexonomy PATH")
    root = Path(config.source_path)
    if not root.exists():
        raise GenerationError(f"{root}: no such Dexonomy folder")
    if not root.is_dir():
        raise GenerationError(f"{root}: not a folder")
    bad: list[str] = []
    files = tuple(str(r.source_path.resolve().relative_to(root.resolve()))
                  for r in iter_dexonomy_grasps(root, on_error=lambda e: bad.append(str(e))))
    if not files:
        detail = f" ({len(bad)} unreadable, e.g. {bad[0]})" if bad else ""
        raise GenerationError(f"{root}: holds no Dexonomy grasp files{detail}")
    return str(root.resolve()), files


def _identity(config: GenerateConfig, source_root: str | None, files: tuple[str, ...]) -> dict[str, Any]:
    """The settings a folder is bound to: a rerun must repeat them to resume it (JSON-normal: lists, not
    tuples, so it compares equal to what a folder's pretrain.json holds)."""
    weights = {} if config.type_weights == "uniform" else {"type_weights": config.type_weights}  # as before
    return json.loads(json.dumps({
        **weights,
        "source": config.source,
        "source_path": source_root,
        "num_source_grasps": len(files),
        "seed": int(config.seed),
        "approach_only": bool(config.approach_only),
        "store_pointcloud": bool(config.store_pointcloud),
        "shard_size": int(config.shard_size),
        "group_size": int(config.group_size),
        "trajectory": config.effective_trajectory().to_dict(),
    }))


def _tasks(first_attempt: int, group: int, max_attempts: int) -> TaskIter:
    """(task, first attempt to run) from the first attempt not yet written."""
    task = first_attempt // group
    first = first_attempt
    while task * group < max_attempts:
        yield task, first
        task += 1
        first = task * group


def generate(config: GenerateConfig, progress: bool = True) -> dict[str, Any]:
    """Fill ``config.out`` with ``config.num`` accepted trajectories (resuming what is there); a summary.

    The folder is locked while it is written: a second generation into it waits for this one, then resumes.
    """
    source_root, files = _validate(config)
    if config.ray_address is not None:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise GenerationError("--ray needs the optional 'cluster' extra (ray is not installed here); "
                                  "run without --ray for local worker processes") from None
    identity = _identity(config, source_root, files)
    store = PretrainStore(config.out, identity, config.num)
    max_attempts = config.max_attempts or 20 * config.num + 100
    job = JobSpec(config.source, source_root, files, int(config.seed), config.group_size,
                  config.effective_trajectory(), str(default_cache_dir() / "meshes"), config.type_weights)
    started, wall0 = time.time(), time.perf_counter()
    attempts0, accepted0 = store.num_attempts, store.num_accepted
    cpu_s, errors = 0.0, 0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=config.num, initial=min(store.num_accepted, config.num), unit="traj", desc="G2D-Pretrain",
                   file=sys.stderr, dynamic_ncols=True, smoothing=0.05)
    done = store.num_accepted >= config.num or store.num_attempts >= max_attempts
    stream: Iterator[list[AttemptResult]] | None = None
    failed = True  # until the loop ends normally: then a failure to write the run's log is the error to report
    try:
        if not done:
            tasks = _tasks(store.num_attempts, config.group_size, max_attempts)
            if config.ray_address is not None:
                stream = ray_results(job, tasks, config.workers, config.ray_address)
            else:
                stream = local_results(job, tasks, config.workers)
            for results in stream:
                for result in results:
                    cpu_s += result.cpu_s
                    if result.outcome.reason == "error":
                        errors += 1
                        if errors <= 3:
                            print(f"dexcraft: attempt {result.attempt} failed with an error:\n"
                                  f"{result.outcome.info.get('traceback', result.outcome.info.get('error'))}",
                                  file=sys.stderr)
                    if store.add(result) and bar is not None:
                        bar.update(1)
                    if bar is not None:
                        bar.set_postfix(accept=f"{store.num_accepted / max(store.num_tried, 1):.0%}",
                                        attempts=store.num_attempts, refresh=False)
                    if store.num_accepted >= config.num or store.num_attempts >= max_attempts:
                        done = True
                        break
                if done:
                    break
        failed = False
    finally:
        if stream is not None:
            with contextlib.suppress(Exception):
                stream.close()  # type: ignore[attr-defined]
        if bar is not None:
            bar.close()
        wall = time.perf_counter() - wall0
        accepted = store.num_accepted - accepted0
        run = {"started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(started)), "wall_s": round(wall, 2),
               "workers": config.workers, "ray": config.ray_address, "attempts": store.num_attempts - attempts0,
               "accepted": accepted, "cpu_s": round(cpu_s, 2), "errors": errors, "host": platform.node(),
               "cpu_count": os.cpu_count(),
               "trajectories_per_core_hour": round(accepted / (cpu_s / 3600.0), 1) if cpu_s > 0 else None,
               # Wall time x workers: what the run occupied (higher than CPU time when the machine is shared).
               "trajectories_per_wall_core_hour": round(accepted / (wall * config.workers / 3600.0), 1)
               if wall > 0 else None}
        try:
            try:
                store.log_run(run)
            finally:
                store.close()  # pretrain.json; the folder goes back to other writers whatever happened
        except OSError:
            if not failed:  # else the error that stopped the run is the one to report
                raise
    summary = {
        "out": str(config.out),
        "num_trajectories": store.num_accepted,
        "attempted": store.num_attempts,
        "tried": store.num_tried,
        "acceptance_rate": store.num_accepted / max(store.num_tried, 1),
        "overall_acceptance_rate": store.num_accepted / max(store.num_attempts, 1),
        "this_run": run,
    }
    if store.num_accepted < config.num:
        summary["stopped"] = f"reached max_attempts={max_attempts} with {store.num_accepted} accepted"
    return summary
