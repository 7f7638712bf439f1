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

What the plain scheme (``PAPER_CONFIG``) got wrong here, and the defaults change (generation success from 5
expert sources, plain on 30 attempts -> defaults on the attempts for 100 demos: spray bottle 30 -> 99%,
dispenser 27 -> 99%, pliers 37 -> 100%, stapler 0 -> 90%, pen 0 -> 54%):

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
in an env of the dataset's obs mode (``augment``).
"""

from __future__ import annotations

import time
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from dexcraft_pb.demos.collect import TrajectoryRecorder, progress_bar, refuse_another_seed, replay_actions
from dexcraft_pb.demos.dataset import DemoDataset, DemoWriter, Trajectory
from dexcraft_pb.episodes import Episode, EpisodeOutcome
from dexcraft_pb.experts.base import tcp_delta
from dexcraft_pb.keys import N_STAGES, STATE_KEYS, Stage, stage_name
from dexcraft_pb.registration import make
from dexcraft_pb.tasks.base import DexToolTask

# Reference frame of each stage's subtask, indexed by ``Stage``: the grasp moves with the tool, align and trigger
# with the goal.
SUBTASK_FRAMES = ("tool", "goal", "goal")


def pose7_to_matrix(pose: np.ndarray) -> np.ndarray:
    """(..., 7) xyz + quaternion xyzw -> (..., 4, 4)."""
    pose = np.asarray(pose, dtype=np.float64)
    out = np.zeros((*pose.shape[:-1], 4, 4))
    out[..., :3, :3] = Rotation.from_quat(pose[..., 3:7].reshape(-1, 4)).as_matrix().reshape(*pose.shape[:-1], 3, 3)
    out[..., :3, 3] = pose[..., :3]
    out[..., 3, 3] = 1.0
    return out


def transform_segment(eef_src: np.ndarray, ref_src: np.ndarray, ref_new: np.ndarray) -> np.ndarray:
    """(T, 4, 4) source end-effector poses moved rigidly with their reference frame: ref_new · ref_src⁻¹ · eef."""
    return ref_new @ np.linalg.inv(ref_src) @ eef_src


@dataclass(frozen=True)
class MimicGenConfig:
    """Attributes:
    interpolation_steps: steps to move from the current pose to the start of a transformed segment.
    end_offset: range of extra steps appended after each source subtask end.
    action_noise: std of Gaussian noise added to the arm part of every action (physical units).
    speed: TCP translation bound per step while tracking (m); rotation bound is ``rot_speed`` (rad).
    targets: "commanded" replays the source's commanded TCP targets (FK of its arm joint targets, as MimicGen
        replays controller targets); "measured" replays its measured TCP poses.
    source_per: "episode" draws one source demo for all subtasks, "subtask" one per subtask.
    goal_source: "episode" continues the goal-relative subtasks with the episode's source; "nearest_grasp"
        switches, after the lift, to the source whose tool sat in its hand most like the tool sits now (the
        trigger's finger motion then meets the tool where it met it in that source).
    nearest_sources: draw the episode's source among the k sources whose goal, seen from the tool's start pose,
        is nearest the new episode's (MimicGen's nearest-neighbour source selection); 0 draws among all.
    merge_same_frame: consecutive subtasks with the same reference frame and source run as one segment
        (no interpolation between them: the source motion continues as it was).
    in_hand: for goal-relative subtasks, correct the path for the tool's measured pose in the hand, so the tool
        (not the hand) follows the source's tool path relative to the goal.
    lift: split the first goal-relative segment where the source tool leaves its lift: the frames before (the
        hand closing and lifting, within ``lift_tolerance`` m horizontally and 10° of its grasp pose) repeat the
        source's hand motion from where the hand is, and the interpolation then joins the goal-relative path at
        its first frame that is no lower than the tool is (frames below it would drag the tool through the table
        to a goal-relative start next to the goal).
    trigger_extension: steps the final subtask goes on after its source ran out (the source ends the moment its
        trigger fired): the arm holds its last target and the fingers keep the source's last finger velocity,
        so a press that starts a little further from the trigger still gets there — the final subtask's end
        offset.
    abort_without_grasp: end an attempt early (as ``no_grasp``) when the grasp subtask ends without a grasp.
    """

    interpolation_steps: int = 50
    end_offset: tuple[int, int] = (5, 10)
    action_noise: float = 0.0005
    speed: float = 0.02
    rot_speed: float = 0.1
    targets: str = "commanded"
    source_per: str = "episode"
    nearest_sources: int = 2
    goal_source: str = "nearest_grasp"
    merge_same_frame: bool = True
    in_hand: bool = True
    lift: bool = True
    lift_tolerance: float = 0.01
    trigger_extension: int = 20
    abort_without_grasp: bool = True


PAPER_CONFIG = MimicGenConfig(targets="measured", source_per="subtask", merge_same_frame=False, in_hand=False,
                              lift=False, trigger_extension=0, abort_without_grasp=False, nearest_sources=0,
                              goal_source="episode")


@dataclass
class SourceSegment:
    """One subtask (or a merged run of subtasks) of a source demo.

    ``eef`` holds the TCP poses to track, ``fingers`` the finger targets after each step's action, ``ref`` the
    reference frame's pose at the segment's start (tool) or the goal, and ``tool`` the tool poses.
    """

    eef: np.ndarray  # (T, 4, 4)
    fingers: np.ndarray  # (T, 16)
    ref: np.ndarray  # (4, 4)
    tool: np.ndarray  # (T, 4, 4)
    frame: str = "tool"
    stages: tuple[int, ...] = ()


def source_targets(td: Any, fk: Any | None = None) -> np.ndarray:
    """(T, 4, 4) TCP poses a source demo commanded after each step: FK of the next step's arm joint targets
    (the last step's are not stored; it holds the one before). Without ``fk``, the measured TCP poses."""
    if fk is None:
        return pose7_to_matrix(td["eef_pose"].numpy())
    prev = td["prev_target"].numpy().astype(np.float64)
    arm = np.concatenate([prev[1:, :6], prev[-1:, :6]])  # after step t the arm targets are prev_target[t + 1]
    return np.stack([fk(q) for q in arm])


def split_source(td: Any, end_offset: int = 0, fk: Any | None = None,
                 merge_same_frame: bool = False) -> dict[int, SourceSegment]:
    """Cut one stored source trajectory into subtask segments, keyed by the first stage they cover.

    A segment ends ``end_offset`` steps after its stage ends (clipped to the trajectory). With
    ``merge_same_frame`` consecutive stages with the same reference frame form one segment. ``fk`` (arm joint
    targets -> TCP pose) selects the commanded TCP targets; without it the measured TCP poses are used.
    """
    stage = td["stage"].numpy()
    eef = source_targets(td, fk)
    fingers = td["prev_target"].numpy()[:, 6:].astype(np.float64) + td["action"].numpy()[:, 6:]
    tool = pose7_to_matrix(td["tool_pose"].numpy())
    goal = pose7_to_matrix(td["goal_pose"].numpy())
    length = len(stage)
    groups: list[list[int]] = []
    for s, frame in enumerate(SUBTASK_FRAMES):
        if not np.any(stage == s):
            continue
        if merge_same_frame and groups and SUBTASK_FRAMES[groups[-1][-1]] == frame:
            groups[-1].append(s)
        else:
            groups.append([s])
    segments = {}
    for group in groups:
        frame = SUBTASK_FRAMES[group[0]]
        first = np.nonzero(stage == group[0])[0]
        last = np.nonzero(stage == group[-1])[0]
        start, end = int(first[0]), min(int(last[-1]) + 1 + end_offset, length)
        ref = tool[start] if frame == "tool" else goal[start]
        segments[group[0]] = SourceSegment(eef[start:end], fingers[start:end], ref, tool[start:end], frame,
                                           tuple(group))
    return segments


def in_hand_correction(segment: SourceSegment, tcp_now: np.ndarray, tool_now: np.ndarray) -> np.ndarray:
    """Right factor that maps the source's hand path onto one carrying the tool as it sits in the hand now.

    With G = TCP⁻¹ · tool (the tool in the hand frame), the source carries its tool along eef_src · G_src; the
    new hand holds it as G_new, so eef_src · G_src · G_new⁻¹ moves the new tool along the source tool's path.
    Both use commanded TCP poses. G_src is taken at the segment's last frame: the grasp that delivered the source
    tool to its goal.
    """
    g_src = np.linalg.inv(segment.eef[-1]) @ segment.tool[-1]
    g_new = np.linalg.inv(tcp_now) @ tool_now
    return g_src @ np.linalg.inv(g_new)


def lift_frames(segment: SourceSegment, tolerance: float, rotation_deg: float = 10.0) -> int:
    """Frames at the start of ``segment`` before the source hand leaves the vertical line it grasped on.

    The hand, not the tool, is measured: the closing grasp may turn or shift the tool (the spray bottle spins
    by about 12°, the pen tilts in its stand) while the hand stands still, then the hand lifts straight up.
    """
    eef = segment.eef
    shift = np.linalg.norm(eef[:, :2, 3] - eef[0, :2, 3], axis=1)
    rel = np.einsum("ij,tkj->tik", eef[0, :3, :3], eef[:, :3, :3])
    angle = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)))
    away = np.nonzero((shift > tolerance) | (angle > rotation_deg))[0]
    return int(away[0]) if len(away) else len(eef)


def relative_motion(eef: np.ndarray, anchor: int, here: np.ndarray) -> np.ndarray:
    """(T, 4, 4) the source hand's motion since frame ``anchor`` (world-frame translation and rotation) from
    ``here``."""
    out = np.tile(np.eye(4), (len(eef), 1, 1))
    out[:, :3, 3] = here[:3, 3] + (eef[:, :3, 3] - eef[anchor, :3, 3])
    out[:, :3, :3] = eef[:, :3, :3] @ eef[anchor, :3, :3].T @ here[:3, :3]
    return out


def _pose_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Position distance (m) plus 0.1 m per radian of rotation, between one pose ``a`` and poses ``b``."""
    pos = np.linalg.norm(b[:, :3, 3] - a[:3, 3], axis=1)
    rel = np.einsum("ij,tkj->tik", a[:3, :3], b[:, :3, :3])
    angle = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0))
    return pos + 0.1 * angle


def segment_targets(env: DexToolTask, segment: SourceSegment, ref_new: np.ndarray, in_hand: bool) -> np.ndarray:
    """The segment's TCP path moved with its reference frame (and, goal-relative, corrected for the grasp)."""
    targets = transform_segment(segment.eef, segment.ref, ref_new)
    if segment.frame == "goal" and in_hand:
        targets = targets @ in_hand_correction(segment, env.robot.tcp_target, env.tool.pose().matrix())
    return targets


def nearest_sources(sources: list[Any], env: DexToolTask, k: int) -> list[Any]:
    """The ``k`` sources whose goal pose in their tool's start frame is nearest the episode's (0.1 m per rad)."""
    here = np.linalg.inv(env.tool.pose().matrix()) @ env.goal.matrix()
    tools = pose7_to_matrix(np.stack([td["tool_pose"][0].numpy() for td in sources]))
    goals = pose7_to_matrix(np.stack([td["goal_pose"][0].numpy() for td in sources]))
    rel = np.linalg.inv(tools) @ goals
    order = np.argsort(_pose_distance(here, rel), kind="stable")
    return [sources[int(i)] for i in order[:k]]


def nearest_grasp_segment(env: DexToolTask, sources: list[Any], stage: int, offset: int, fk: Any,
                          config: MimicGenConfig) -> SourceSegment:
    """Among the sources' segments starting at ``stage``, the one whose in-hand tool pose (at its last frame,
    the pose the in-hand correction uses) is nearest the tool's pose in the hand now."""
    candidates = [seg for td in sources if stage in (seg := split_source(td, offset, fk, config.merge_same_frame))]
    segments = [c[stage] for c in candidates]
    held = np.stack([np.linalg.inv(seg.eef[-1]) @ seg.tool[-1] for seg in segments])
    now = np.linalg.inv(env.robot.tcp_target) @ env.tool.pose().matrix()
    return segments[int(np.argmin(_pose_distance(now, held)))]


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
                segment = nearest_grasp_segment(env, sources, s, offset, fk, config)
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
        execute([_interpolate(here, targets[start], (k + 1) / n) for k in range(n)],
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


def _interpolate(a: np.ndarray, b: np.ndarray, alpha: float) -> np.ndarray:
    out = np.eye(4)
    out[:3, 3] = (1 - alpha) * a[:3, 3] + alpha * b[:3, 3]
    rel = Rotation.from_matrix(b[:3, :3] @ a[:3, :3].T).as_rotvec()
    out[:3, :3] = Rotation.from_rotvec(alpha * rel).as_matrix() @ a[:3, :3]
    return out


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


def augment(task: str, sources_dir: str | Path, num: int, out: str | Path, seed: int = 10_000,
            config: MimicGenConfig | None = None, max_attempts: int | None = None,
            progress: bool = True, keep_failures: bool = False, attempt_mode: str = "auto") -> dict[str, Any]:
    """Generate ``num`` successful demos into ``out`` from the source dataset (resumes a partial folder).

    ``attempt_mode`` "state": attempts run with state observations only (the simulator at full speed), and the
    dataset's observations (point clouds etc., the source dataset's obs mode) are made for the kept episodes
    alone, by replaying the attempt's actions from its seed in an env of that obs mode
    (``collect.replay_actions``, the mechanism whose bitwise reproduction the replay test checks). A replayed
    episode is stored only if it is again a success and its states match the attempt's bitwise; otherwise it
    counts as ``replay_mismatch``. "record": attempts run in the dataset's obs mode and are stored as they ran.
    "auto" (default) picks per attempt whichever is cheaper at this run's success rate (``AttemptPlanner``);
    the stored demos are the same bits either way.

    ``keep_failures`` stores failed generations too (to study them); by default only successes are kept.
    ``meta.json`` accumulates the CPU seconds spent (``generation_cpu_s``) across resumed runs. A folder resumes
    from its own first seed (another ``seed`` is refused), and its writer lock makes a second augmentation into
    the same folder wait for the first (``dataset.DemoWriter``).
    """
    config = config or MimicGenConfig()
    source_ds = DemoDataset(sources_dir)
    if source_ds.meta.get("task") != task:
        raise ValueError(f"{sources_dir} holds {source_ds.meta.get('task')!r} demos, not {task!r}")
    if len(source_ds) == 0:  # refused before `out` exists
        raise ValueError(f"{sources_dir}: holds no source demos to generate from")
    sources = list(source_ds)
    obs_mode = source_ds.meta.get("obs_mode", "pointcloud")
    meta = {"task": task, "hand": "leap", "source": "mimicgen", "obs_mode": obs_mode,
            "source_dataset": str(sources_dir), "source_seeds": source_ds.meta.get("seeds"),
            "mimicgen_config": asdict(config)}
    with DemoWriter(out, meta) as writer:
        refuse_another_seed(writer, seed)
        attempted = list(writer.meta.get("attempted_seeds", []))
        failures: dict[str, int] = dict(writer.meta.get("failure_reasons", {}))
        cpu_total = float(writer.meta.get("generation_cpu_s", 0.0))
        modes: dict[str, int] = dict(writer.meta.get("attempt_modes", {}))
        # Stored trajectories count as attempted even if the run died before recording the attempt.
        tried = set(attempted) | set(writer.seeds())
        next_seed = max(tried) + 1 if tried else seed
        max_attempts = max_attempts or 20 * num
        planner = AttemptPlanner(attempt_mode if obs_mode != "state" else "record", len(writer), len(attempted))
        with ExitStack() as stack:
            bar = stack.enter_context(progress_bar(progress, total=num, initial=len(writer), desc=f"mimicgen {task}",
                                                   unit="demo"))
            record_env = stack.enter_context(make(task, obs_mode=obs_mode))
            state_env = record_env if obs_mode == "state" else stack.enter_context(make(task, obs_mode="state"))
            while len(writer) < num and len(attempted) < max_attempts:
                cpu_start = time.process_time()
                s = next_seed
                next_seed += 1
                rng = np.random.default_rng(s)  # per-attempt generator: a resumed run makes the same attempts
                mode = planner.choose()
                modes[mode] = modes.get(mode, 0) + 1
                trajectory, outcome = generate_episode(state_env if mode == "state" else record_env, sources, s, rng,
                                                       config)
                planner.record(mode, time.process_time() - cpu_start, len(trajectory))
                success = outcome.success
                reason = "" if success else outcome.fail_reason
                if (success or keep_failures) and mode == "state" and record_env is not state_env:
                    replay_start = time.process_time()
                    actions = np.stack([row["action"] for row in trajectory.steps])
                    recorded, replay_info = replay_actions(record_env, s, actions)
                    planner.record("record", time.process_time() - replay_start, len(recorded))
                    if not states_match(trajectory, recorded) or bool(replay_info["success"]) != success:
                        reason = reason or "replay_mismatch"
                        success = False
                    trajectory = recorded
                attempted.append(s)
                planner.attempts += 1
                if success or keep_failures:
                    writer.add(trajectory)
                    planner.successes += int(success)
                    if bar is not None:
                        bar.update(1)
                if reason:
                    failures[reason] = failures.get(reason, 0) + 1
                cpu_total += time.process_time() - cpu_start
                writer.update_meta(attempted_seeds=attempted, failure_reasons=failures,
                                   generation_cpu_s=round(cpu_total, 3), attempt_modes=modes)
        return {"task": task, "num_trajectories": len(writer), "attempted": len(attempted),
                "generation_success_rate": len(writer) / max(len(attempted), 1), "failure_reasons": failures,
                "generation_cpu_s": round(cpu_total, 1),
                "demos_per_cpu_min": round(60 * len(writer) / cpu_total, 2) if cpu_total else 0.0,
                "attempt_modes": modes, "out": str(out)}

