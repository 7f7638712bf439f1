"""Object-centric re-targeting for MimicGen: source demos cut into subtask segments, moved with their frames.

A segment's commanded end-effector poses move rigidly with their reference frame (the tool for the grasp, the
goal for align and trigger), ``T_new(t) = T_ref_new · T_ref_src⁻¹ · T_eef_src(t)``; the helpers here cut,
move and correct them, and pick the source segments an attempt follows (:mod:`~dexcraft_pb.demos.mimicgen`
runs the attempts).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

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
                          merge_same_frame: bool) -> SourceSegment:
    """Among the sources' segments starting at ``stage``, the one whose in-hand tool pose (at its last frame,
    the pose the in-hand correction uses) is nearest the tool's pose in the hand now."""
    candidates = [seg for td in sources if stage in (seg := split_source(td, offset, fk, merge_same_frame))]
    segments = [c[stage] for c in candidates]
    held = np.stack([np.linalg.inv(seg.eef[-1]) @ seg.tool[-1] for seg in segments])
    now = np.linalg.inv(env.robot.tcp_target) @ env.tool.pose().matrix()
    return segments[int(np.argmin(_pose_distance(now, held)))]


def interpolate_pose(a: np.ndarray, b: np.ndarray, alpha: float) -> np.ndarray:
    """The pose ``alpha`` of the way from ``a`` to ``b`` (linear in position, along the geodesic in rotation)."""
    out = np.eye(4)
    out[:3, 3] = (1 - alpha) * a[:3, 3] + alpha * b[:3, 3]
    rel = Rotation.from_matrix(b[:3, :3] @ a[:3, :3].T).as_rotvec()
    out[:3, :3] = Rotation.from_rotvec(alpha * rel).as_matrix() @ a[:3, :3]
    return out
