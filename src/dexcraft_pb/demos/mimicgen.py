"""MimicGen-style augmentation: new demonstrations from a few source demos, by object-centric re-targeting.

Each source demo is split by its stage signals into three subtasks: grasp (stage 0, relative to the tool's
frame), align and trigger (stages 1 and 2, relative to the goal frame). For a new episode, each subtask's
end-effector poses are moved rigidly with their reference frame,

    T_new(t) = T_ref_new · T_ref_src⁻¹ · T_eef_src(t),

the finger targets are carried over unchanged, and the robot is first interpolated (50 steps, appendix A.3)
from where it is to the start of the transformed segment. Every action goes through ``env.step`` — the
simulator decides whether the new demo works, and only successful ones are kept, with failures counted.

A subtask ends a random 5–10 steps after its source stage ends (MimicGen's subtask end offsets), and a small
Gaussian noise is added to the arm actions.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from dexcraft_pb.demos.dataset import DemoDataset, DemoWriter, Trajectory
from dexcraft_pb.experts.base import tcp_delta
from dexcraft_pb.registration import make
from dexcraft_pb.tasks.base import DexToolTask

SUBTASK_FRAMES = ("tool", "goal", "goal")  # reference frame of grasp, align, trigger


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
    """

    interpolation_steps: int = 50
    end_offset: tuple[int, int] = (5, 10)
    action_noise: float = 0.0005
    speed: float = 0.02
    rot_speed: float = 0.1


@dataclass
class SourceSegment:
    eef: np.ndarray  # (T, 4, 4) measured TCP poses
    fingers: np.ndarray  # (T, 16) finger targets after each step's action
    ref: np.ndarray  # (4, 4) reference frame pose at the segment's start (tool) or the goal


def split_source(td: Any, end_offset: int = 0) -> list[SourceSegment]:
    """Cut one stored source trajectory into its three subtask segments (missing stages are skipped)."""
    stage = td["stage"].numpy()
    eef = pose7_to_matrix(td["eef_pose"].numpy())
    fingers = np.clip(td["prev_target"].numpy()[:, 6:] + td["action"].numpy()[:, 6:], -np.inf, np.inf)
    tool = pose7_to_matrix(td["tool_pose"].numpy())
    goal = pose7_to_matrix(td["goal_pose"].numpy())
    segments = []
    length = len(stage)
    for s, frame in enumerate(SUBTASK_FRAMES):
        idx = np.nonzero(stage == s)[0]
        if len(idx) == 0:
            continue
        start, end = int(idx[0]), min(int(idx[-1]) + 1 + end_offset, length)
        ref = tool[start] if frame == "tool" else goal[start]
        segments.append(SourceSegment(eef[start:end], fingers[start:end], ref))
    return segments


def generate_episode(env: DexToolTask, sources: list[Any], seed: int, rng: np.random.Generator,
                     config: MimicGenConfig) -> tuple[Trajectory, dict[str, Any]]:
    """One MimicGen attempt on a fresh episode from ``seed``; returns the recorded trajectory and last info."""
    obs, info = env.reset(seed=seed)
    trajectory = Trajectory(seed=seed)
    robot = env.robot
    done = False
    for s, frame in enumerate(SUBTASK_FRAMES):
        source = sources[int(rng.integers(len(sources)))]  # a source per subtask
        offset = int(rng.integers(config.end_offset[0], config.end_offset[1] + 1))
        segments = {i: seg for i, seg in enumerate(split_source(source, offset))}
        if s not in segments or done:
            continue
        segment = segments[s]
        ref_new = env.tool.pose().matrix() if frame == "tool" else env.goal.matrix()
        targets = transform_segment(segment.eef, segment.ref, ref_new)
        # Interpolate from the current target to the segment's first pose, fingers held, then track the segment.
        start_pose = robot.tcp_target.copy()
        plan = [_interpolate(start_pose, targets[0], (k + 1) / config.interpolation_steps)
                for k in range(config.interpolation_steps)]
        plan_fingers = [robot.prev_target[6:].copy()] * config.interpolation_steps
        plan += list(targets)
        plan_fingers += list(segment.fingers)
        for target, fingers in zip(plan, plan_fingers, strict=True):
            action = np.zeros(22)
            action[:6] = tcp_delta(robot.tcp_target, target, config.speed, config.rot_speed)
            action[:6] += rng.normal(0.0, config.action_noise, size=6)
            action[6:] = np.clip(fingers - robot.prev_target[6:], -0.1, 0.1)
            tool, goal = env.tool.pose().as_array(), env.goal.as_array()
            next_obs, _, terminated, truncated, info = env.step(action)
            trajectory.add(obs, action, info, tool, goal)
            obs = next_obs
            if terminated or truncated:
                done = True
                break
    return trajectory, info


def _interpolate(a: np.ndarray, b: np.ndarray, alpha: float) -> np.ndarray:
    out = np.eye(4)
    out[:3, 3] = (1 - alpha) * a[:3, 3] + alpha * b[:3, 3]
    rel = Rotation.from_matrix(b[:3, :3] @ a[:3, :3].T).as_rotvec()
    out[:3, :3] = Rotation.from_rotvec(alpha * rel).as_matrix() @ a[:3, :3]
    return out


def _failure_reason(info: dict[str, Any], reached: dict[str, bool]) -> str:
    if info.get("fail_reason"):
        return str(info["fail_reason"])
    if not reached["grasp"]:
        return "no_grasp"
    if not reached["align"]:
        return "not_aligned"
    return "not_triggered"


def augment(task: str, sources_dir: str | Path, num: int, out: str | Path, seed: int = 10_000,
            config: MimicGenConfig | None = None, max_attempts: int | None = None,
            progress: bool = True, keep_failures: bool = False) -> dict[str, Any]:
    """Generate ``num`` successful demos into ``out`` from the source dataset (resumes a partial folder).

    ``keep_failures`` stores failed generations too (to study them); by default only successes are kept.
    """
    config = config or MimicGenConfig()
    source_ds = DemoDataset(sources_dir)
    if source_ds.meta.get("task") != task:
        raise ValueError(f"{sources_dir} holds {source_ds.meta.get('task')!r} demos, not {task!r}")
    sources = list(source_ds)
    obs_mode = source_ds.meta.get("obs_mode", "pointcloud")
    writer = DemoWriter(out, {"task": task, "hand": "leap", "source": "mimicgen", "obs_mode": obs_mode,
                              "source_dataset": str(sources_dir), "source_seeds": source_ds.meta.get("seeds")})
    attempted = list(writer.meta.get("attempted_seeds", []))
    failures: dict[str, int] = dict(writer.meta.get("failure_reasons", {}))
    # Stored trajectories count as attempted even if the run died before recording the attempt.
    tried = set(attempted) | set(writer.seeds())
    next_seed = max(tried) + 1 if tried else seed
    max_attempts = max_attempts or 20 * num
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=num, initial=len(writer), desc=f"mimicgen {task}", unit="demo")
    with make(task, obs_mode=obs_mode) as env:
        while len(writer) < num and len(attempted) < max_attempts:
            s = next_seed
            next_seed += 1
            rng = np.random.default_rng(s)  # per-attempt generator: a resumed run makes the same attempts
            trajectory, info = generate_episode(env, sources, s, rng, config)
            attempted.append(s)
            if info["success"] or keep_failures:
                writer.add(trajectory)
                if bar is not None:
                    bar.update(1)
            if not info["success"]:
                stages = trajectory.steps
                reached = {"grasp": any(bool(r["grasp"]) for r in stages),
                           "align": any(bool(r["align"]) and bool(r["grasp"]) for r in stages)}
                reason = _failure_reason(info, reached)
                failures[reason] = failures.get(reason, 0) + 1
            writer.update_meta(attempted_seeds=attempted, failure_reasons=failures)
    if bar is not None:
        bar.close()
    return {"task": task, "num_trajectories": len(writer), "attempted": len(attempted),
            "generation_success_rate": len(writer) / max(len(attempted), 1), "failure_reasons": failures,
            "out": str(out)}
