"""G2D-Pretrain at scale: grasp sources, sharded resumable storage, local or Ray workers.

Dataset folder::

    DIR/pretrain.json        format, version, the generation settings (source, seed, configs), counts, key docs
    DIR/attempts.jsonl       one line per attempt, in attempt order: accepted or the rejection reason
    DIR/runs.jsonl           one line per run: wall time, workers, CPU seconds, trajectories per core-hour
    DIR/objects/             mesh objects, re-centred and named by content (clouds are re-rendered from them)
    DIR/shard_00000/         a demo-dataset folder (``dexcraft_pb.demos.dataset``): meta.json + traj_000000/...
    DIR/shard_00001/ ...

Every shard is an ordinary demo dataset (``DemoDataset(shard)`` reads it; ``hand`` is ``"shadow"``); accepted
trajectory k lives in shard ``k // shard_size``. :class:`PretrainDataset` reads the whole folder and adds the
point clouds.

Work: attempt ``i`` is fully determined by the settings and ``i``: its grasp (Dexonomy file ``i mod n``; for
the synthesizer, object kind and grasp type cycle and a group of attempts shares one synthesis), its random
scene and its simulation (fresh PyBullet clients, OMPL re-seeded). Workers compute attempts in any order; the
parent writes their outcomes strictly in attempt order and stops at exactly ``num`` accepted trajectories.
So the same settings give bitwise-identical shards whatever the worker count, and a rerun after ``kill -9``
continues at the first attempt not yet written: a trajectory is renamed into place whole (``DemoWriter``) and
logged after; a trajectory whose log line was lost is recognised by the attempt index in its
``traj_info.json``.

Point clouds, by measurement (scripted power grasps, 94-step mean; ``dexcraft pretrain-data stats`` reports
the figures of any folder):

- every key but the clouds: 987 B per step, 92.7 kB per trajectory (file lengths; the measure ``demos
  inspect`` uses). On a 4 KiB-block file system the ~22 small files of a trajectory folder allocate 153 kB;
  packed (``tar`` of a shard) it is 113 kB, gzipped 42 kB.
- 1024-point clouds as float16 + uint8 labels (``store_pointcloud=True``): 9.2 kB per step, 863 kB per
  trajectory. Keeping every k-th frame would need k ~ 90 (one frame per trajectory) to stay under 100 kB.

So clouds are regenerated at load time: :class:`PretrainDataset` re-renders the recorded state (hand root and
joints from ``qpos``, object from ``tool_pose``, its mesh from ``objects/``) with the same cameras, masks and
sampling as the simulation (:class:`~dexcraft_pb.pretrain.trajectories.SceneRenderer`): about 3 ms of CPU per frame on
one core, the same surfaces as the clouds seen while recording (tested to 4 mm at the 95th percentile; the
farthest-point sample may pick other points).
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import platform
import queue
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dexcraft_pb.demos.dataset import DemoDataset, DemoWriter, Trajectory, read_meta
from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.io import write_atomic
from dexcraft_pb.pretrain.dexonomy import GraspFileError, GraspRecord, iter_dexonomy_grasps, load_dexonomy_grasp
from dexcraft_pb.pretrain.grasp_types import g2d_pretrain_types, grasp_type
from dexcraft_pb.pretrain.objects import DEFAULT_SCALES, KINDS, ProceduralObject, default_cache_dir, sample_params
from dexcraft_pb.pretrain.trajectories import (
    AttemptContext,
    AttemptOutcome,
    GraspObject,
    PlacementProbe,
    SceneRenderer,
    TrajectoryConfig,
    object_for_record,
    run_attempt,
)

FORMAT = "dexcraft-g2d-pretrain"
VERSION = 1
META_FILE = "pretrain.json"
ATTEMPTS_FILE = "attempts.jsonl"
RUNS_FILE = "runs.jsonl"
OBJECTS_DIR = "objects"
SHARD_PREFIX = "shard_"
SOURCES = ("synth", "dexonomy")
# Rejections that mean no grasp reached the physics pipeline (not counted in the acceptance rate).
NO_GRASP_REASONS = frozenset({"synthesis_failed", "unplaceable", "no_object"})
TASK_NAME = "g2d_pretrain"
DEFAULT_SHARD_SIZE = 256
# Attempts per synthesized object: one 48-candidate batch often yields 30+ accepted grasps, so 32 wastes few;
# ~20 accepted trajectories per object is near Dexonomy's grasps-per-object ratio. Measured over a full type
# cycle: 2,450 valid trajectories per CPU core-hour with 32, 1,852 with 16 (the latter on a busier machine).
DEFAULT_SYNTH_GROUP = 32
SYNTH_OBJECT_TRIES = 3  # objects a synthesizer task tries before its attempts count as synthesis failures
SYNTH_SCALES = DEFAULT_SCALES[1:-1]  # 4-10 cm

# Documentation written into pretrain.json, so a folder explains itself.
KEY_DOCS: dict[str, str] = {
    "action": "(28) palm delta xyz m + roll/pitch/yaw rad (world axes), then 22 Shadow joint-target deltas",
    "qpos": "(28) palm xyz m + palm rotation vector rad (world), then 22 measured Shadow joints rad",
    "qvel": "(28) palm linear m/s + angular rad/s (world), then 22 joint velocities rad/s",
    "prev_target": "(28) commanded palm target xyz + rotation vector, then 22 joint targets, before the action",
    "eef_pose": "(7) palm xyz + quaternion xyzw (w >= 0)",
    "tool_pose": "(7) object centre-of-mass frame xyz + quaternion xyzw (w >= 0)",
    "goal_pose": "(7) where the object ends if it stays in the hand (approach-only: its start pose)",
    "hand_kp": "(16, 3) Shadow keypoints (link origins), world m",
    "goal_hand_kp": "(16, 3) hand_kp at the end frame of the step's stage",
    "stage": "0 approach (to the open pre-grasp), 1 grasp (to the end of the squeeze), 2 lift and carry",
    "grasp": ">= 2 fingers touch the object",
    "align/trigger": "always False (no tool operation in pretraining)",
    "success": "True on the last frame (only accepted trajectories are stored)",
    "joint_position": "0 (rigid objects)",
    "grasp_type": "GRASP-taxonomy id of the grasp",
    "pointcloud/point_labels": "not stored unless store_pointcloud; PretrainDataset re-renders them",
}


class GenerationError(DexcraftError):
    """Bad generation input (unknown source, missing path, a folder made with other settings)."""


# --------------------------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class GenerateConfig:
    """A generation job.

    Attributes:
        source: ``"synth"`` (the built-in synthesizer on procedural objects) or ``"dexonomy"``.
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

    def effective_trajectory(self) -> TrajectoryConfig:
        t = self.trajectory
        return TrajectoryConfig(t.motion, t.scene, t.filter, t.planner, self.approach_only, self.store_pointcloud)

    @property
    def group_size(self) -> int:
        return self.synth_group if self.source == "synth" else 1


@dataclass(frozen=True)
class JobSpec:
    """What a worker needs (picklable): the source, the seed and the trajectory settings."""

    source: str
    source_root: str | None
    files: tuple[str, ...]
    seed: int
    group_size: int
    trajectory: TrajectoryConfig
    cache_dir: str  # where workers write re-centred meshes (the parent copies used ones into the dataset)


def attempt_seed(seed: int, attempt: int) -> int:
    """The seed of attempt ``attempt`` (independent streams per attempt, 63-bit)."""
    return int(np.random.SeedSequence([seed, 0, attempt]).generate_state(1, np.uint64)[0] >> 1)


def _group_seed(seed: int, group: int) -> int:
    return int(np.random.SeedSequence([seed, 1, group]).generate_state(1, np.uint64)[0] >> 1)


def _validate(config: GenerateConfig) -> tuple[str | None, tuple[str, ...]]:
    """Check the job before anything is written; returns (resolved source root, grasp files)."""
    if config.source not in SOURCES:
        raise GenerationError(f"unknown grasp source {config.source!r}; sources: {', '.join(SOURCES)}")
    if config.num < 1:
        raise GenerationError(f"--num must be at least 1, got {config.num}")
    if config.workers < 1:
        raise GenerationError(f"--workers must be at least 1, got {config.workers}")
    if config.shard_size < 1 or config.synth_group < 1:
        raise GenerationError("shard size and synthesizer group must be at least 1")
    if config.source == "synth":
        if config.source_path is not None:
            raise GenerationError("--source synth takes no path (it synthesizes grasps of procedural objects)")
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
    return json.loads(json.dumps({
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


# --------------------------------------------------------------------------------------------- workers


@dataclass
class AttemptResult:
    """An attempt's outcome as the parent writes it.

    Attributes:
        object_file: the worker's copy of a mesh object, for the parent to store with an accepted trajectory.
        cpu_s: CPU seconds of the attempt, with its share of the task's grasp synthesis.
    """

    attempt: int
    seed: int
    source: str
    outcome: AttemptOutcome
    object_file: str | None = None
    cpu_s: float = 0.0


def _paper_types() -> tuple[str, ...]:
    return tuple(gt.name for gt in g2d_pretrain_types())


def _synth_task(job: JobSpec, context: AttemptContext, task: int, first: int) -> list[AttemptResult]:
    from dexcraft_pb.pretrain.synth import SynthConfig, synthesize_grasps

    types = _paper_types()
    # Both cycle with the task: 8 kinds and 31 types are coprime, so every pairing comes up once in 248 tasks
    # and every type once in 31.
    type_name = types[task % len(types)]
    rng = np.random.default_rng(_group_seed(job.seed, task))
    attempts = range(max(first, task * job.group_size), (task + 1) * job.group_size)
    source = f"synth:{task}"
    # One batch of candidates per object, all its accepted grasps kept, and of those only the ones that can rest
    # on a pedestal (PlacementProbe): synthesis is most of a trajectory's cost, and a grasp that wraps the
    # underside of its object would end as a support collision after it. A type that does not fit an object
    # (a tip pinch of a 10 cm box) gives no grasp: the next kinds are tried. The extreme scales rarely fit a
    # hand and are left out.
    synth_config = SynthConfig(max_rounds=1)
    pool: list[tuple[GraspRecord, GraspObject, str]] = []
    synthesized = 0
    probe = PlacementProbe(job.trajectory, context)
    try:
        for k in range(SYNTH_OBJECT_TRIES):
            kind = KINDS[(task + k) % len(KINDS)]
            scale = float(SYNTH_SCALES[int(rng.integers(len(SYNTH_SCALES)))])
            obj = ProceduralObject(kind, sample_params(kind, rng), scale)
            try:
                records = synthesize_grasps(obj, type_name, synth_config.batch_size, rng, synth_config)
            except Exception as err:  # a synthesizer bug must not end a long run; it is logged as an error
                info = {"grasp_type": type_name, "error": f"{type(err).__name__}: {err}",
                        "traceback": traceback.format_exc()}
                return [AttemptResult(a, attempt_seed(job.seed, a), source,
                                      AttemptOutcome(False, "error", None, dict(info))) for a in attempts]
            synthesized += len(records)
            grasp_object = GraspObject.from_procedural(obj)
            for i, record in enumerate(records):
                # Probed with the seed of the attempt it would go to, so the attempt finds the same placement.
                if probe(record, grasp_object, attempt_seed(job.seed, task * job.group_size + len(pool))):
                    pool.append((record, grasp_object, f"{source}:{k}:{i}"))
                if len(pool) >= job.group_size:
                    break
            if len(pool) >= job.group_size:
                break
    finally:
        probe.close()
    out = []
    for a in attempts:
        j = a - task * job.group_size
        if j >= len(pool):
            info = {"grasp_type": type_name, "grasp_type_id": grasp_type(type_name).id,
                    "object": dict(GraspObject.from_procedural(obj).spec)}
            reason = "unplaceable" if j < synthesized else "synthesis_failed"
            out.append(AttemptResult(a, attempt_seed(job.seed, a), f"{source}:-",
                                     AttemptOutcome(False, reason, None, info)))
            continue
        record, grasp_object, name = pool[j]
        out.append(_attempt(job, context, a, record, grasp_object, name))
    return out


def _dexonomy_task(job: JobSpec, context: AttemptContext, task: int) -> list[AttemptResult]:
    assert job.source_root is not None
    rel = job.files[task % len(job.files)]
    try:
        record = load_dexonomy_grasp(Path(job.source_root) / rel)
    except GraspFileError as err:
        info = {"grasp_type": "unknown", "error": str(err)}
        return [AttemptResult(task, attempt_seed(job.seed, task), rel, AttemptOutcome(False, "error", None, info))]
    obj = object_for_record(record, job.cache_dir)
    if obj is None:
        info = {"grasp_type": record.grasp_type_name, "grasp_type_id": record.grasp_type_id}
        return [AttemptResult(task, attempt_seed(job.seed, task), rel, AttemptOutcome(False, "no_object", None, info))]
    return [_attempt(job, context, task, record, obj, rel)]


def _attempt(job: JobSpec, context: AttemptContext, attempt: int, record: GraspRecord, obj: GraspObject,
             source: str) -> AttemptResult:
    seed = attempt_seed(job.seed, attempt)
    try:
        outcome = run_attempt(record, obj, seed, job.trajectory, context)
    except Exception as err:  # a bug in one attempt is logged and counted; the run goes on
        info = {"grasp_type": record.grasp_type_name, "grasp_type_id": record.grasp_type_id,
                "error": f"{type(err).__name__}: {err}", "traceback": traceback.format_exc()}
        outcome = AttemptOutcome(False, "error", None, info)
    return AttemptResult(attempt, seed, source, outcome, str(obj.mesh_file) if obj.mesh_file else None)


def run_task(job: JobSpec, context: AttemptContext, task: int, first: int) -> list[AttemptResult]:
    """Attempts of work unit ``task`` from attempt ``first`` on (earlier ones of the unit are already written)."""
    started = time.process_time()
    results = _synth_task(job, context, task, first) if job.source == "synth" else _dexonomy_task(job, context, task)
    share = (time.process_time() - started) / max(len(results), 1)
    for result in results:
        result.cpu_s = share  # synthesis included: the cost of a trajectory is all the work behind it
    return results


def _worker_main(job: JobSpec, tasks: Any, results: Any) -> None:
    """A local worker process: one context, tasks in, results out; ends on None or when its parent is gone."""
    import torch

    torch.set_num_threads(1)
    results.cancel_join_thread()  # never block exit on unread results (the parent may be gone)
    parent = multiprocessing.parent_process()
    context = AttemptContext()
    while True:
        try:
            item = tasks.get(timeout=1.0)
        except queue.Empty:
            if parent is not None and not parent.is_alive():
                return
            continue
        if item is None:
            return
        task, first = item
        results.put((task, run_task(job, context, task, first)))


TaskIter = Iterator[tuple[int, int]]


def _local_results(job: JobSpec, tasks: TaskIter, workers: int) -> Iterator[list[AttemptResult]]:
    """Results of ``tasks`` in task order, computed by ``workers`` processes (or here, for 1)."""
    if workers == 1:
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # the same arithmetic as in a worker process: bitwise-equal results
        try:
            context = AttemptContext()
            for task, first in tasks:
                yield run_task(job, context, task, first)
        finally:
            torch.set_num_threads(threads)
        return
    ctx = multiprocessing.get_context("spawn")
    task_queue, result_queue = ctx.Queue(), ctx.Queue()
    procs = [ctx.Process(target=_worker_main, args=(job, task_queue, result_queue), daemon=True)
             for _ in range(workers)]
    for proc in procs:
        proc.start()
    try:
        yield from _ordered(tasks, 2 * workers, task_queue.put, lambda: _get_result(result_queue, procs))
    finally:
        # Whatever is still queued or running would be discarded (its outcomes come after the last one
        # written), so the workers are stopped rather than drained; they write nothing but cache files.
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.join(timeout=10.0)


def _get_result(results: Any, procs: list[Any]) -> tuple[int, list[AttemptResult]]:
    while True:
        try:
            return results.get(timeout=1.0)
        except queue.Empty:
            dead = [p for p in procs if not p.is_alive()]
            if dead:
                raise DexcraftError(f"a worker process died (exit code {dead[0].exitcode})") from None


def _ordered(tasks: TaskIter, window: int, submit: Callable[[tuple[int, int]], None],
             receive: Callable[[], tuple[int, list[AttemptResult]]]) -> Iterator[list[AttemptResult]]:
    """Keep ``window`` tasks in flight; yield their results in submission order."""
    pending: deque[int] = deque()
    done: dict[int, list[AttemptResult]] = {}
    exhausted = False
    while True:
        while not exhausted and len(pending) < window:
            try:
                item = next(tasks)
            except StopIteration:
                exhausted = True
                break
            submit(item)
            pending.append(item[0])
        if not pending:
            return
        while pending[0] not in done:
            task, result = receive()
            done[task] = result
        yield done.pop(pending.popleft())


def _ray_results(job: JobSpec, tasks: TaskIter, workers: int, address: str) -> Iterator[list[AttemptResult]]:
    """The same ordered stream from Ray actors (one context per actor)."""
    try:
        import ray
    except ImportError:
        raise GenerationError("--ray needs the optional 'cluster' extra (ray is not installed here); "
                              "run without --ray for local worker processes") from None
    if not ray.is_initialized():
        ray.init(address=address)

    @ray.remote(num_cpus=1)
    class _Worker:
        def __init__(self, spec: JobSpec) -> None:
            import torch

            torch.set_num_threads(1)
            self.job, self.context = spec, AttemptContext()

        def run(self, task: int, first: int) -> tuple[int, list[AttemptResult]]:
            return task, run_task(self.job, self.context, task, first)

    actors = [_Worker.remote(job) for _ in range(workers)]
    futures: dict[Any, int] = {}
    turn = {"next": 0}

    def submit(item: tuple[int, int]) -> None:
        actor = actors[turn["next"] % len(actors)]
        turn["next"] += 1
        futures[actor.run.remote(*item)] = item[0]

    def receive() -> tuple[int, list[AttemptResult]]:
        ready, _ = ray.wait(list(futures), num_returns=1)
        futures.pop(ready[0])
        return ray.get(ready[0])

    yield from _ordered(tasks, 2 * workers, submit, receive)


# --------------------------------------------------------------------------------------------- storage


class _PretrainTrajectory(Trajectory):
    """A finished trajectory in the demo writer's format, numbered by its index in the whole dataset."""

    def __init__(self, seed: int, steps: dict[str, np.ndarray], episode: int) -> None:
        length = len(next(iter(steps.values())))
        super().__init__(seed=seed, steps=[{k: v[t] for k, v in steps.items()} for t in range(length)])
        self.episode = episode

    def to_tensordict(self, episode: int) -> Any:  # the shard-local index is ignored: ids are global
        return super().to_tensordict(self.episode)


def _shard_name(index: int) -> str:
    return f"{SHARD_PREFIX}{index:05d}"


def _read_attempts(path: Path) -> list[dict[str, Any]]:
    """The attempts log; a line cut off by a kill is dropped (and the file trimmed back to whole lines)."""
    if not path.exists():
        return []
    data = path.read_bytes()
    keep = data.rfind(b"\n") + 1
    if keep != len(data):
        with path.open("r+b") as handle:
            handle.truncate(keep)
    rows = []
    for number, line in enumerate(data[:keep].splitlines(), start=1):
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            raise DexcraftError(f"{path}: line {number} is not JSON (the log is corrupt)") from None
    for i, row in enumerate(rows):
        if row.get("attempt") != i:
            raise DexcraftError(f"{path}: line {i + 1} records attempt {row.get('attempt')}, expected {i}")
    return rows


class PretrainStore:
    """The dataset folder as the parent process writes it: shards, attempts log, metadata.

    Args:
        root: the folder.
        identity: the generation settings; an existing folder must hold the same.
        num_requested: the target count (recorded; a later run may raise it).
    """

    def __init__(self, root: str | Path, identity: dict[str, Any], num_requested: int) -> None:
        self.root = Path(root)
        meta_path = self.root / META_FILE
        if meta_path.exists():
            meta = read_pretrain_meta(self.root)
            if meta["generation"] != identity:
                diff = sorted(k for k in identity if meta["generation"].get(k) != identity[k])
                raise GenerationError(f"{self.root}: holds a generation with other settings ({', '.join(diff)}); "
                                      "rerun with the same settings to resume, or use a new --out")
        elif self.root.exists() and any(self.root.iterdir()):
            raise GenerationError(f"{self.root}: exists and is not a G2D-Pretrain folder (no {META_FILE})")
        self.identity = identity
        self.shard_size = int(identity["shard_size"])
        self.num_requested = num_requested
        (self.root / OBJECTS_DIR).mkdir(parents=True, exist_ok=True)
        self.attempts = _read_attempts(self.root / ATTEMPTS_FILE)
        self._writer: DemoWriter | None = None
        self._writer_shard = -1
        self._reconcile()
        shards = sorted(p for p in self.root.glob(f"{SHARD_PREFIX}*") if p.is_dir())
        if shards:
            # Reopening the last shard drops a half-written trajectory and recounts its meta.json, which a
            # kill between a trajectory's rename and the meta update leaves one behind.
            self._shard_writer((len(shards) - 1) * self.shard_size)
        self._write_meta()

    # ---- counts

    @property
    def num_attempts(self) -> int:
        return len(self.attempts)

    @property
    def num_accepted(self) -> int:
        return sum(1 for row in self.attempts if row["accepted"])

    @property
    def num_tried(self) -> int:
        """Attempts whose grasp reached the physics pipeline."""
        return sum(1 for row in self.attempts if row["reason"] not in NO_GRASP_REASONS)

    # ---- crash recovery

    def _trajectory_infos(self) -> list[dict[str, Any]]:
        infos = []
        for shard in sorted(self.root.glob(f"{SHARD_PREFIX}*")):
            for traj in sorted(shard.glob("traj_*")):
                info_path = traj / "traj_info.json"
                if info_path.is_file():
                    infos.append(json.loads(info_path.read_text()))
        return infos

    def _reconcile(self) -> None:
        """Bring the log and the shards into agreement after a kill (each writes whole items only)."""
        logged = {row["trajectory"] for row in self.attempts if row["accepted"]}
        for info in self._trajectory_infos():
            if info["trajectory"] in logged:
                continue
            # Written, then killed before its log line: that can only be the next attempt.
            if info["attempt"] != self.num_attempts or info["trajectory"] != self.num_accepted:
                raise DexcraftError(f"{self.root}: trajectory {info['trajectory']} (attempt {info['attempt']}) "
                                    f"is not in {ATTEMPTS_FILE}, which ends at attempt {self.num_attempts - 1}")
            self._append_log(_log_row(info["attempt"], True, "", info["grasp_type"], info["source"],
                                      info["trajectory"], info["length"]))

    # ---- writing

    def _append_log(self, row: dict[str, Any]) -> None:
        with (self.root / ATTEMPTS_FILE).open("a") as handle:
            handle.write(json.dumps(row, sort_keys=True) + "\n")
        self.attempts.append(row)

    def _shard_writer(self, index: int) -> DemoWriter:
        shard = index // self.shard_size
        if self._writer is None or self._writer_shard != shard:
            meta = {"task": TASK_NAME, "hand": "shadow", "source": f"g2d-pretrain/{self.identity['source']}",
                    "obs_mode": "pointcloud" if self.identity["store_pointcloud"] else "state",
                    "pointcloud": "stored float16" if self.identity["store_pointcloud"] else "regenerate",
                    "shard": shard}
            self._writer = DemoWriter(self.root / _shard_name(shard), meta)
            self._writer_shard = shard
        return self._writer

    def add(self, result: AttemptResult) -> bool:
        """Write one attempt's outcome (the next in order); returns whether it was accepted."""
        if result.attempt != self.num_attempts:
            raise DexcraftError(f"attempt {result.attempt} written out of order (next is {self.num_attempts})")
        outcome = result.outcome
        gtype = str(outcome.info.get("grasp_type", "unknown"))
        if not outcome.accepted or outcome.steps is None:
            self._append_log(_log_row(result.attempt, False, outcome.reason, gtype, result.source, None, None))
            self._write_meta()
            return False
        index = self.num_accepted
        spec = outcome.info.get("object", {})
        if spec.get("type") == "mesh" and result.object_file is not None:
            target = self.root / spec["file"]
            if not target.exists():  # before the trajectory: a stored trajectory always finds its mesh
                write_atomic(target, Path(result.object_file).read_text())
        writer = self._shard_writer(index)
        length = len(outcome.steps["action"])
        info = {k: v for k, v in outcome.info.items() if k != "traceback"}
        extra = {**info, "attempt": result.attempt, "trajectory": index, "source": result.source, "length": length}
        writer.add(_PretrainTrajectory(result.seed, outcome.steps, index), extra=extra)
        self._append_log(_log_row(result.attempt, True, "", gtype, result.source, index, length))
        self._write_meta()
        return True

    def _write_meta(self) -> None:
        shards = sorted(p.name for p in self.root.glob(f"{SHARD_PREFIX}*") if p.is_dir())
        meta = {
            "format": FORMAT,
            "version": VERSION,
            "task": TASK_NAME,
            "hand": "shadow",
            "generation": self.identity,
            "num_requested": self.num_requested,
            "num_trajectories": self.num_accepted,
            "num_attempts": self.num_attempts,
            "shards": shards,
            "pointcloud": "stored float16" if self.identity["store_pointcloud"] else "regenerate",
            "keys": KEY_DOCS,
        }
        write_atomic(self.root / META_FILE, json.dumps(meta, indent=2, sort_keys=True) + "\n")

    def close(self) -> None:
        self._write_meta()

    def log_run(self, run: dict[str, Any]) -> None:
        with (self.root / RUNS_FILE).open("a") as handle:
            handle.write(json.dumps(run, sort_keys=True) + "\n")


def _log_row(attempt: int, accepted: bool, reason: str, gtype: str, source: str, trajectory: int | None,
             length: int | None) -> dict[str, Any]:
    return {"attempt": attempt, "accepted": accepted, "reason": reason, "grasp_type": gtype, "source": source,
            "trajectory": trajectory, "length": length}


def read_pretrain_meta(root: str | Path) -> dict[str, Any]:
    root = Path(root)
    path = root / META_FILE
    if not root.is_dir():
        raise DexcraftError(f"{root}: no such dataset folder")
    if not path.is_file():
        raise DexcraftError(f"{root}: not a G2D-Pretrain folder (no {META_FILE})")
    try:
        meta = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise DexcraftError(f"{path}: unreadable metadata") from None
    if meta.get("format") != FORMAT:
        raise DexcraftError(f"{root}: not a G2D-Pretrain folder (format {meta.get('format')!r})")
    if meta.get("version") != VERSION:
        raise DexcraftError(f"{root}: G2D-Pretrain version {meta.get('version')!r}, this reader knows {VERSION}")
    return meta


# --------------------------------------------------------------------------------------------- the job


def _tasks(first_attempt: int, group: int, max_attempts: int) -> TaskIter:
    """(task, first attempt to run) from the first attempt not yet written."""
    task = first_attempt // group
    first = first_attempt
    while task * group < max_attempts:
        yield task, first
        task += 1
        first = task * group


def generate(config: GenerateConfig, progress: bool = True) -> dict[str, Any]:
    """Fill ``config.out`` with ``config.num`` accepted trajectories (resuming what is there); a summary."""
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
                  config.effective_trajectory(), str(default_cache_dir() / "meshes"))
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
    try:
        if not done:
            tasks = _tasks(store.num_attempts, config.group_size, max_attempts)
            if config.ray_address is not None:
                stream = _ray_results(job, tasks, config.workers, config.ray_address)
            else:
                stream = _local_results(job, tasks, config.workers)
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
    finally:
        if stream is not None:
            with contextlib.suppress(Exception):
                stream.close()  # type: ignore[attr-defined]
        if bar is not None:
            bar.close()
        store.close()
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
        store.log_run(run)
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


# --------------------------------------------------------------------------------------------- reading


class PretrainDataset:
    """A G2D-Pretrain folder: every shard's trajectories in order, with point clouds added on request.

    Args:
        root: the folder.
        pointcloud: add ``pointcloud`` (N, 3) and ``point_labels`` (N, 2), float32, to every trajectory
            (re-rendered unless the folder stores them).
    """

    def __init__(self, root: str | Path, pointcloud: bool = True) -> None:
        self.root = Path(root)
        self.meta = read_pretrain_meta(self.root)
        self.shards = [DemoDataset(self.root / name) for name in self.meta["shards"]]
        self.pointcloud = pointcloud
        self._renderer: SceneRenderer | None = None
        self._index = [(s, i) for s, shard in enumerate(self.shards) for i in range(len(shard))]
        if len(self._index) != self.meta["num_trajectories"]:
            raise DexcraftError(f"{self.root}: {META_FILE} lists {self.meta['num_trajectories']} trajectories, the "
                                f"shards hold {len(self._index)} (an interrupted run: rerun generate to finish it)")

    def __len__(self) -> int:
        return len(self._index)

    def info(self, index: int) -> dict[str, Any]:
        shard, i = self._index[index]
        return json.loads((self.shards[shard].root / self.shards[shard].names[i] / "traj_info.json").read_text())

    def stored(self, index: int) -> Any:
        """Trajectory ``index`` as stored (float32 TensorDict [T], no clouds added)."""
        shard, i = self._index[index]
        return self.shards[shard].trajectory(i)

    def trajectory(self, index: int, frames: slice | None = None) -> Any:
        """Trajectory ``index`` as a float32 TensorDict [T] (or the ``frames`` slice of it)."""
        import torch

        td = self.stored(index)
        if frames is not None:
            td = td[frames]
        present = set(td.keys())
        if self.pointcloud and "pointcloud" not in present:
            points, labels = self.render(index, td["qpos"].numpy(), td["tool_pose"].numpy())
            td["pointcloud"] = torch.as_tensor(points)
            td["point_labels"] = torch.as_tensor(labels)
        return td

    def render(self, index: int, qpos: np.ndarray, tool_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Re-rendered clouds of trajectory ``index`` at the given states."""
        info = self.info(index)
        if self._renderer is None:
            self._renderer = SceneRenderer(self.root)
        return self._renderer.render(qpos, tool_pose, info["object"], info.get("support"))

    def __iter__(self) -> Iterator[Any]:
        for i in range(len(self)):
            yield self.trajectory(i)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def dataset_shards(root: str | Path) -> list[Path]:
    """The shard folders of a G2D-Pretrain folder (each readable by ``DemoDataset``)."""
    meta = read_pretrain_meta(root)
    for name in meta["shards"]:
        read_meta(Path(root) / name)
    return [Path(root) / name for name in meta["shards"]]

