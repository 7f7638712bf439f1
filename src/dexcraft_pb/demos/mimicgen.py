"""MimicGen-style augmentation: new demonstrations from a few source demos, by object-centric re-targeting.

Each source demo is split by its stage signals into subtasks: grasp (stage 0, relative to the tool's frame),
align and trigger (stages 1 and 2, relative to the goal frame). For a new episode, each subtask's commanded
end-effector poses are moved rigidly with their reference frame,

    T_new(t) = T_ref_new · T_ref_src⁻¹ · T_eef_src(t),

the finger targets are carried over unchanged, and the robot is first interpolated (50 steps, appendix A.3)
from where it is to the start of the transformed segment. Every action goes through ``env.step`` — the
simulator decides whether the new demo works, and only successful ones are kept, with failures counted.
A subtask ends a random 5–10 steps after its source stage ends (MimicGen's subtask end offsets), and a small
Gaussian noise is added to the arm actions.

Two schemes have names (:mod:`~dexcraft_pb.demos.mimicgen_config`, ``--scheme``): "paper" is the plain MimicGen
scheme (``PAPER_CONFIG``), "port" (the default) this port's fixes of it. What the plain scheme got wrong here,
and the port changes (generation success from 5 expert sources, plain on 30 attempts -> defaults on the
attempts for 100 demos: spray bottle 30 -> 99%, dispenser 27 -> 99%, pliers 37 -> 100%, stapler 0 -> 90%,
pen 0 -> 54%):

- The goal-relative segment starts with the tool on the table beside the *source's* goal; moved with the new
  goal, that start lies up to 0.2 m off (often under the table), and the 50-step interpolation dragged the
  grasped tool through the table there. Now the source's lift (the hand closing and rising on its grasp line)
  repeats from where the hand is, and the interpolation joins the goal-relative path at its first frame no
  lower than the tool (``lift``).
- The hand path relative to the goal only puts the tool on the goal if the tool sits in the hand as it sat in
  the source; it is corrected by the measured in-hand pose (``in_hand``), and the goal-relative subtasks come
  from the source whose tool sat in its hand most like this one (``goal_source``), so the trigger's finger
  motion meets the tool where it met it in that source.
- Align and trigger share the goal frame: they run as one segment from one source, with no interpolation
  between them (``merge_same_frame``); the trigger keeps pressing for up to 20 steps after the source ran out
  (``trigger_extension``), since the source stops the moment its own trigger fired.
- Commanded TCP targets are replayed, not measured poses (``targets``), as MimicGen replays controller targets.

Generation runs with state observations only; the point clouds of a kept demo are made by replaying its actions
in an env of the dataset's obs mode (``augment``). Attempts can run in worker processes: each is a function of
its seed alone, and their outcomes are written in attempt order, so the folder is the same for any worker count.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, closing, contextmanager
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from dexcraft_pb.demos.collect import TrajectoryRecorder, progress_bar, refuse_another_seed, replay_actions
from dexcraft_pb.demos.dataset import DatasetError, DemoDataset, DemoWriter, Trajectory
from dexcraft_pb.demos.mimicgen_config import SCHEME_NAMES, MimicGenConfig, scheme_of
from dexcraft_pb.demos.retarget import (
    interpolate_pose,
    lift_frames,
    nearest_grasp_segment,
    nearest_sources,
    relative_motion,
    segment_targets,
    split_source,
)
from dexcraft_pb.episodes import Episode, EpisodeOutcome
from dexcraft_pb.experts.base import tcp_delta
from dexcraft_pb.keys import N_STAGES, STATE_KEYS, Stage, stage_name
from dexcraft_pb.ordered_workers import ordered_local, ordered_ray
from dexcraft_pb.registration import make
from dexcraft_pb.tasks.base import DexToolTask


def _refuse_another_scheme(writer: DemoWriter, scheme: str) -> None:
    """A folder resumes with the scheme it was made with (folders from before the scheme was recorded: the
    scheme of their recorded config)."""
    meta = writer.meta
    made = meta.get("mimicgen_scheme") or (scheme_of(meta["mimicgen_config"]) if "mimicgen_config" in meta else None)
    if made is not None and made != scheme:
        def named(s: str) -> str:
            return f"--scheme {s}" if s in SCHEME_NAMES else "a custom MimicGen config"

        raise DatasetError(f"{writer.root}: was made with {named(made)}, not {named(scheme)}; resume it with "
                           f"{named(made)}, or use another --out")


def generate_episode(env: DexToolTask, sources: list[Any], seed: int, rng: np.random.Generator,
                     config: MimicGenConfig, trace: list[dict[str, Any]] | None = None,
                     ) -> tuple[Trajectory, EpisodeOutcome]:
    """One MimicGen attempt on a fresh episode from ``seed``; returns the recorded trajectory and the outcome.

    ``trace`` (a list) receives one entry per executed phase (interpolation or segment) with the signals at
    its end, for studying failures.
    """
    recorder = TrajectoryRecorder()
    episode = Episode(env, seed, [recorder])
    robot = env.robot
    fk = robot.ik.fk if config.targets == "commanded" else None

    def execute(targets: list[np.ndarray], fingers: list[np.ndarray], phase: str) -> None:
        for target, finger in zip(targets, fingers, strict=True):
            action = np.zeros(22)
            action[:6] = tcp_delta(robot.tcp_target, target, config.speed, config.rot_speed)
            action[:6] += rng.normal(0.0, config.action_noise, size=6)
            action[6:] = np.clip(finger - robot.prev_target[6:], -0.1, 0.1)
            if episode.step(action):
                break
        if trace is not None:
            i = episode.info
            trace.append({"phase": phase, "step": episode.length, "grasp": i["grasp"],
                          "fingers": i["n_fingers_in_contact"], "pos_err": round(i["position_error"], 4),
                          "rot_err": round(i["rotation_error_deg"], 1), "joint": round(float(i["joint_position"]), 3),
                          "tool_z": round(float(env.tool.pose().p[2]), 3), "done": episode.done})

    pool = nearest_sources(sources, env, config.nearest_sources) if config.nearest_sources else sources
    episode_source = pool[int(rng.integers(len(pool)))]
    covered: set[int] = set()
    for s in range(N_STAGES):
        if s in covered or episode.done:
            continue
        source = episode_source if config.source_per == "episode" else sources[int(rng.integers(len(sources)))]
        offset = int(rng.integers(config.end_offset[0], config.end_offset[1] + 1))
        segments = split_source(source, offset, fk, config.merge_same_frame)
        if s not in segments:
            continue
        segment = segments[s]
        covered.update(segment.stages)
        ref_new = env.tool.pose().matrix() if segment.frame == "tool" else env.goal.matrix()
        name = "+".join(stage_name(i) for i in segment.stages)
        start = 0
        if segment.frame == "goal" and config.lift and s > Stage.GRASP and episode.info["grasp"]:
            n_lift = lift_frames(segment, config.lift_tolerance)
            # With the grasp's own source, its first ``offset`` frames already ran at the end of the grasp.
            anchor = min(offset if config.source_per == "episode" else 0, max(n_lift - 1, 0))
            lift = relative_motion(segment.eef[:n_lift], anchor, robot.tcp_target.copy())
            execute(list(lift[anchor + 1:]), list(segment.fingers[anchor + 1:n_lift]), "lift")
            if episode.done:
                break
            start = n_lift
            if config.goal_source == "nearest_grasp":  # continue from the source that held its tool likewise
                segment = nearest_grasp_segment(env, sources, s, offset, fk, config.merge_same_frame)
                start = lift_frames(segment, config.lift_tolerance)
        targets = segment_targets(env, segment, ref_new, config.in_hand)
        if start > 0:  # join the path where it is no lower than the tool is now
            tool_now = env.tool.pose().matrix()
            predicted = targets @ (np.linalg.inv(robot.tcp_target) @ tool_now)
            z = predicted[start:, 2, 3]
            above = np.nonzero(z >= tool_now[2, 3] - 0.01)[0]
            start += int(above[0]) if len(above) else int(np.argmax(z))
            start = min(start, len(targets) - 1)
        # Interpolate from the current target to the segment's first pose, fingers held, then track the segment.
        here = robot.tcp_target.copy()
        n = config.interpolation_steps
        execute([interpolate_pose(here, targets[start], (k + 1) / n) for k in range(n)],
                [robot.prev_target[6:].copy()] * n, f"interpolate->{stage_name(s)}")
        if episode.done:
            break
        if segment.frame == "goal" and config.in_hand:  # the tool has settled in the hand: measure it again
            targets = segment_targets(env, segment, ref_new, config.in_hand)
        execute(list(targets[start:]), list(segment.fingers[start:]), name)
        last = max(segment.stages) == Stage.TRIGGER
        if last and config.trigger_extension and not episode.done and len(segment.fingers) > 1:
            k = min(3, len(segment.fingers) - 1)
            velocity = (segment.fingers[-1] - segment.fingers[-1 - k]) / k
            n = config.trigger_extension
            execute([targets[-1]] * n, [segment.fingers[-1] + (i + 1) * velocity for i in range(n)], "extend")
        if s == Stage.GRASP and config.abort_without_grasp and not episode.info["grasp"]:
            break
    return recorder.trajectory, episode.finish()


def states_match(attempt: Trajectory, replayed: Trajectory) -> bool:
    """True when two recordings of one episode agree bitwise on every state key and signal they share."""
    if len(attempt) != len(replayed):
        return False
    keys = [k for k in (*STATE_KEYS, "action", "stage", "success", "tool_pose", "goal_pose", "joint_position")
            if attempt.steps and k in attempt.steps[0] and k in replayed.steps[0]]
    return all(np.array_equal(a[k], b[k]) for a, b in zip(attempt.steps, replayed.steps, strict=True) for k in keys)


class AttemptPlanner:
    """Chooses how an attempt runs: state-only then replayed if kept ("state"), or in the dataset's obs mode
    directly ("record"). Both store the same bits; they differ only in cost.

    Per kept demo, "record" costs c_obs / p and "state" costs c_state / p + c_obs (p: generation success rate,
    c: CPU seconds per control step in that mode), so replaying pays off while p < 1 - c_state / c_obs — at
    low success rates, not at high ones. "auto" estimates p (a Beta(1, 1) prior on this run's attempts) and
    both costs (measured on this run's own steps; until then c_state = c_obs / 2) and picks the cheaper.
    """

    def __init__(self, mode: str, successes: int = 0, attempts: int = 0) -> None:
        if mode not in ("auto", "state", "record"):
            raise ValueError(f"attempt mode must be auto, state or record, not {mode!r}")
        self.mode = mode
        self.successes, self.attempts = successes, attempts
        self.cpu = {"state": [0.0, 0], "record": [0.0, 0]}  # CPU seconds, steps

    def cost(self, mode: str) -> float | None:
        seconds, steps = self.cpu[mode]
        return seconds / steps if steps else None

    def choose(self) -> str:
        if self.mode != "auto":
            return self.mode
        c_state, c_obs = self.cost("state"), self.cost("record")
        ratio = 0.5 if c_state is None or c_obs is None else min(c_state / c_obs, 1.0)
        p = (self.successes + 1) / (self.attempts + 2)
        return "state" if p < 1.0 - ratio else "record"

    def record(self, mode: str, seconds: float, steps: int) -> None:
        self.cpu[mode][0] += seconds
        self.cpu[mode][1] += steps


@dataclass(frozen=True)
class AttemptJob:
    """What every worker needs to run attempts (picklable: a worker process reads the sources again)."""

    task: str
    sources_dir: str
    obs_mode: str
    config: MimicGenConfig
    keep_failures: bool


@dataclass
class AttemptResult:
    """One attempt's outcome: the trajectory to store (None when it is not kept), the planner's costs (mode, CPU
    seconds, steps) and the attempt's CPU seconds."""

    seed: int
    mode: str
    trajectory: Trajectory | None
    success: bool
    reason: str
    costs: list[tuple[str, float, int]]
    cpu_s: float


def run_attempt(job: AttemptJob, sources: list[Any], record_env: DexToolTask, state_env: DexToolTask, seed: int,
                mode: str) -> AttemptResult:
    """Attempt ``seed`` in ``mode`` (``AttemptPlanner``): a function of the seed alone, wherever it runs (every
    episode is rebuilt from its seed, and the attempt draws from a generator of its own)."""
    cpu_start = time.process_time()
    rng = np.random.default_rng(seed)  # per-attempt generator: a resumed run makes the same attempts
    trajectory, outcome = generate_episode(state_env if mode == "state" else record_env, sources, seed, rng,
                                           job.config)
    costs = [(mode, time.process_time() - cpu_start, len(trajectory))]
    success = outcome.success
    reason = "" if success else outcome.fail_reason
    if (success or job.keep_failures) and mode == "state" and record_env is not state_env:
        replay_start = time.process_time()
        actions = np.stack([row["action"] for row in trajectory.steps])
        recorded, replay_info = replay_actions(record_env, seed, actions)
        costs.append(("record", time.process_time() - replay_start, len(recorded)))
        if not states_match(trajectory, recorded) or bool(replay_info["success"]) != success:
            reason = reason or "replay_mismatch"
            success = False
        trajectory = recorded
    kept = trajectory if success or job.keep_failures else None
    return AttemptResult(seed, mode, kept, success, reason, costs, time.process_time() - cpu_start)


@contextmanager
def attempt_runner(job: AttemptJob, sources: list[Any] | None = None) -> Iterator[Callable[[int, str], AttemptResult]]:
    """One worker's ``(seed, mode) -> AttemptResult``, with its own envs (closed at the end)."""
    if sources is None:
        sources = list(DemoDataset(job.sources_dir))
    with ExitStack() as stack:
        record_env = stack.enter_context(make(job.task, obs_mode=job.obs_mode))
        state_env = record_env if job.obs_mode == "state" else stack.enter_context(make(job.task, obs_mode="state"))
        yield partial(run_attempt, job, sources, record_env, state_env)


def augment(task: str, sources_dir: str | Path, num: int, out: str | Path, seed: int = 10_000,
            config: MimicGenConfig | None = None, max_attempts: int | None = None,
            progress: bool = True, keep_failures: bool = False, attempt_mode: str = "auto",
            workers: int = 1, ray_address: str | None = None) -> dict[str, Any]:
    """Generate ``num`` successful demos into ``out`` from the source dataset (resumes a partial folder).

    ``attempt_mode`` "state": attempts run with state observations only (the simulator at full speed), and the
    dataset's observations (point clouds etc., the source dataset's obs mode) are made for the kept episodes
    alone, by replaying the attempt's actions from its seed in an env of that obs mode
    (``collect.replay_actions``, the mechanism whose bitwise reproduction the replay test checks). A replayed
    episode is stored only if it is again a success and its states match the attempt's bitwise; otherwise it
    counts as ``replay_mismatch``. "record": attempts run in the dataset's obs mode and are stored as they ran.
    "auto" (default) picks per attempt whichever is cheaper at this run's success rate (``AttemptPlanner``);
    the stored demos are the same bits either way.

    ``workers`` > 1 runs the attempts in that many processes (:mod:`~dexcraft_pb.ordered_workers`): they finish
    in any order, but their outcomes are written strictly in attempt order and the run stops at exactly ``num``
    demos, so the folder holds the same trajectories and records the same attempts whatever the worker count.

    ``keep_failures`` stores failed generations too (to study them); by default only successes are kept.
    ``meta.json`` records the scheme (``scheme_of(config)``) and accumulates the CPU seconds spent
    (``generation_cpu_s``) across resumed runs. A folder resumes from its own first seed and with its own scheme
    (others are refused), and its writer lock makes a second augmentation into the same folder wait for the
    first (``dataset.DemoWriter``).
    """
    config = config or MimicGenConfig()
    if workers < 1:
        raise ValueError(f"--workers must be at least 1, got {workers}")
    source_ds = DemoDataset(sources_dir)
    if source_ds.meta.get("task") != task:
        raise ValueError(f"{sources_dir} holds {source_ds.meta.get('task')!r} demos, not {task!r}")
    if len(source_ds) == 0:  # refused before `out` exists
        raise ValueError(f"{sources_dir}: holds no source demos to generate from")
    sources = list(source_ds)  # reads (and checks) every source here, before a worker starts
    obs_mode = source_ds.meta.get("obs_mode", "pointcloud")
    scheme = scheme_of(config)
    meta = {"task": task, "hand": "leap", "source": "mimicgen", "obs_mode": obs_mode,
            "source_dataset": str(sources_dir), "source_seeds": source_ds.meta.get("seeds")}
    # The config and scheme are not in ``meta``: the writer would record them before the scheme check below,
    # which has to see a folder's own (under its lock).
    with DemoWriter(out, meta) as writer:
        refuse_another_seed(writer, seed)
        _refuse_another_scheme(writer, scheme)
        writer.update_meta(mimicgen_config=asdict(config), mimicgen_scheme=scheme)
        attempted = list(writer.meta.get("attempted_seeds", []))
        failures: dict[str, int] = dict(writer.meta.get("failure_reasons", {}))
        cpu_total = float(writer.meta.get("generation_cpu_s", 0.0))
        modes: dict[str, int] = dict(writer.meta.get("attempt_modes", {}))
        # Stored trajectories count as attempted even if the run died before recording the attempt.
        tried = set(attempted) | set(writer.seeds())
        next_seed = max(tried) + 1 if tried else seed
        max_attempts = max_attempts or 20 * num
        planner = AttemptPlanner(attempt_mode if obs_mode != "state" else "record", len(writer), len(attempted))

        def attempts() -> Iterator[tuple[int, str]]:
            # The mode is chosen as an attempt is handed out, from the outcomes written so far.
            for s in range(next_seed, next_seed + max(max_attempts - len(attempted), 0)):
                yield s, planner.choose()

        job = AttemptJob(task, str(sources_dir), obs_mode, config, keep_failures)
        if ray_address is not None:  # Ray workers may not see the sources folder: its demos travel as data
            setup = partial(attempt_runner, job, [td.to_tensordict() for td in sources])
        else:
            setup = partial(attempt_runner, job, sources) if workers == 1 else partial(attempt_runner, job)
        with ExitStack() as stack:
            bar = stack.enter_context(progress_bar(progress, total=num, initial=len(writer), desc=f"mimicgen {task}",
                                                   unit="demo"))
            if len(writer) < num:
                stream = stack.enter_context(closing(
                    ordered_ray(setup, attempts(), workers, ray_address) if ray_address is not None
                    else ordered_local(setup, attempts(), workers)))
                for result in stream:
                    write_start = time.process_time()
                    modes[result.mode] = modes.get(result.mode, 0) + 1
                    for mode, seconds, steps in result.costs:
                        planner.record(mode, seconds, steps)
                    attempted.append(result.seed)
                    planner.attempts += 1
                    if result.trajectory is not None:
                        writer.add(result.trajectory)
                        planner.successes += int(result.success)
                        if bar is not None:
                            bar.update(1)
                    if result.reason:
                        failures[result.reason] = failures.get(result.reason, 0) + 1
                    cpu_total += result.cpu_s + time.process_time() - write_start
                    writer.update_meta(attempted_seeds=attempted, failure_reasons=failures,
                                       generation_cpu_s=round(cpu_total, 3), attempt_modes=modes)
                    if len(writer) >= num:
                        break
        return {"task": task, "num_trajectories": len(writer), "attempted": len(attempted),
                "generation_success_rate": len(writer) / max(len(attempted), 1), "failure_reasons": failures,
                "generation_cpu_s": round(cpu_total, 1),
                "demos_per_cpu_min": round(60 * len(writer) / cpu_total, 2) if cpu_total else 0.0,
                "attempt_modes": modes, "scheme": scheme, "workers": workers, "out": str(out)}
