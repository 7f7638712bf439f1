"""Work units of a generation job: a task turns grasps (a Dexonomy file, or one synthesis call) into attempts.

Attempt ``i`` is fully determined by the settings and ``i``: its grasp (Dexonomy file ``i mod n``; for the
synthesizer, object kind and grasp type cycle and a group of attempts shares one synthesis), its random scene
and its simulation (fresh PyBullet clients, OMPL re-seeded), all from :func:`attempt_seed`. So workers may run
tasks in any order and the parent, writing outcomes in attempt order, gets bitwise-identical shards whatever
the worker count.

Each synthesizer task synthesizes grasps for one object kind and grasp type and shares them among a group of
attempts; a Dexonomy task is one file and one attempt.
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexcraft_pb.pretrain.attempt import AttemptContext, AttemptOutcome, PlacementProbe, run_attempt
from dexcraft_pb.pretrain.dexonomy import GraspFileError, load_dexonomy_grasp
from dexcraft_pb.pretrain.grasp_object import GraspObject, object_for_record
from dexcraft_pb.pretrain.grasp_record import GraspRecord
from dexcraft_pb.pretrain.grasp_types import g2d_pretrain_types, grasp_type
from dexcraft_pb.pretrain.objects import DEFAULT_SCALES, KINDS, ProceduralObject, sample_params
from dexcraft_pb.pretrain.trajectory_config import TrajectoryConfig

SYNTH_OBJECT_TRIES = 3  # objects a synthesizer task tries before its attempts count as synthesis failures
SYNTH_SCALES = DEFAULT_SCALES[1:-1]  # 4-10 cm
SYNTH_SOURCES = ("synth", "graspxl-style")  # the sources whose grasps the built-in synthesizer makes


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
    type_weights: str = "uniform"  # grasp_types.TYPE_WEIGHTS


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


def attempt_seed(seed: int, attempt: int) -> int:
    """The seed of attempt ``attempt`` (independent streams per attempt, 63-bit)."""
    return int(np.random.SeedSequence([seed, 0, attempt]).generate_state(1, np.uint64)[0] >> 1)


def _group_seed(seed: int, group: int) -> int:
    return int(np.random.SeedSequence([seed, 1, group]).generate_state(1, np.uint64)[0] >> 1)


def _paper_types() -> tuple[str, ...]:
    return tuple(gt.name for gt in g2d_pretrain_types())


def task_type(seed: int, task: int, weights: str) -> str:
    """The grasp type of synthesizer task ``task``: cycled (``uniform``), or drawn from its own stream with the
    paper's Table 10 counts as weights (``paper``)."""
    types = _paper_types()
    if weights == "uniform":
        return types[task % len(types)]
    counts = np.array([gt.g2d_pretrain_trajectories for gt in g2d_pretrain_types()], dtype=np.float64)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 2, task]))
    return types[int(rng.choice(len(types), p=counts / counts.sum()))]


def _synth_task(job: JobSpec, context: AttemptContext, task: int, first: int) -> list[AttemptResult]:
    from dexcraft_pb.pretrain import graspxl_style
    from dexcraft_pb.pretrain.synth import SynthConfig, synthesize_grasps

    # Both cycle with the task: 8 kinds and 31 types are coprime, so every pairing comes up once in 248 tasks
    # and every type once in 31 (with paper weights the type is drawn instead). The graspxl-style source cycles
    # its power types and widens the approach directions instead (dexcraft_pb.pretrain.graspxl_style).
    if job.source == graspxl_style.SOURCE:
        type_name, synth_config = graspxl_style.task_type(task), graspxl_style.synth_config()
    else:
        type_name, synth_config = task_type(job.seed, task, job.type_weights), SynthConfig(max_rounds=1)
    rng = np.random.default_rng(_group_seed(job.seed, task))
    attempts = range(max(first, task * job.group_size), (task + 1) * job.group_size)
    source = f"{job.source}:{task}"
    # One batch of candidates per object, all its accepted grasps kept, and of those only the ones that can rest
    # on a pedestal (PlacementProbe): synthesis is most of a trajectory's cost, and a grasp that wraps the
    # underside of its object would end as a support collision after it. A type that does not fit an object
    # (a tip pinch of a 10 cm box) gives no grasp: the next kinds are tried. The extreme scales rarely fit a
    # hand and are left out.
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
    synthesized = job.source in SYNTH_SOURCES
    results = _synth_task(job, context, task, first) if synthesized else _dexonomy_task(job, context, task)
    share = (time.process_time() - started) / max(len(results), 1)
    for result in results:
        result.cpu_s = share  # synthesis included: the cost of a trajectory is all the work behind it
    return results
