"""Pose arithmetic and time profiles of the floating hand's motions (every motion of a trajectory uses them).

Every interpolated motion, the planned approach included, follows one time profile (:func:`profile`): cosine
ramps at both ends (zero velocity there) and a cruise between; positions move linearly and orientations by
slerp (:func:`interp_pose`). A motion's step count comes from its largest ratio of distance to cruise speed
(:class:`~dexcraft_pb.pretrain.trajectory_config.MotionConfig`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from dexcraft_pb.pretrain.trajectory_config import MotionConfig
from dexcraft_pb.sim.pose import Pose


def canonical_quat(quat: Sequence[float]) -> np.ndarray:
    """Quaternion xyzw with w >= 0 (q and -q are the same rotation; one sign keeps stored data continuous)."""
    q = np.asarray(quat, dtype=np.float64)
    return -q if q[3] < 0 else q


def profile(n: int, ramp: float) -> np.ndarray:
    """(n,) progress after each of n steps, ending at 1: cosine ramps of ``ramp`` x n steps, cruise between."""
    u = (np.arange(n, dtype=np.float64) + 0.5) / n
    speed = np.ones(n)
    if ramp > 0:
        rising, falling = u < ramp, u > 1.0 - ramp
        speed[rising] = 0.5 - 0.5 * np.cos(np.pi * u[rising] / ramp)
        speed[falling] = 0.5 - 0.5 * np.cos(np.pi * (1.0 - u[falling]) / ramp)
    progress = np.cumsum(speed)
    return progress / progress[-1]


def _steps_for(effort: float, motion: MotionConfig) -> int:
    """Steps for a motion whose largest ratio of distance to cruise speed is ``effort``; 0 if it is still."""
    if effort <= 1e-9:
        return 0
    # A profile of n steps covers at most (1 - ramp) x n cruise steps of distance.
    return max(motion.min_segment_steps, math.ceil(effort / (1.0 - motion.ramp)))


def distance(a: Pose, b: Pose) -> float:
    """Distance between two positions, m."""
    return float(np.linalg.norm(np.subtract(a.p, b.p)))


def rotation_angle(a: Pose, b: Pose) -> float:
    """Angle of the rotation from ``a`` to ``b``, rad."""
    return float(np.linalg.norm((Rotation.from_quat(b.q_xyzw) * Rotation.from_quat(a.q_xyzw).inv()).as_rotvec()))


def interp_pose(a: Pose, b: Pose, s: float) -> Pose:
    """The pose a fraction ``s`` of the way from ``a`` to ``b``: position linear, orientation by slerp."""
    pos = (1.0 - s) * np.asarray(a.p) + s * np.asarray(b.p)
    quat = Slerp([0.0, 1.0], Rotation.from_quat([a.q_xyzw, b.q_xyzw]))([s]).as_quat()[0]
    return Pose(tuple(float(v) for v in pos), tuple(float(v) for v in quat))


def segment_steps(a: tuple[Pose, np.ndarray], b: tuple[Pose, np.ndarray], speed: float,
                  motion: MotionConfig) -> int:
    """Steps of the motion from (root, joint targets) ``a`` to ``b``, the palm cruising at ``speed`` m/step."""
    effort = max(distance(a[0], b[0]) / speed, rotation_angle(a[0], b[0]) / motion.turn_speed,
                 float(np.max(np.abs(b[1] - a[1]))) / motion.finger_speed)
    return _steps_for(effort, motion)


def path_waypoints(path: Sequence[Pose], motion: MotionConfig) -> list[Pose]:
    """Root targets along a planned path, one per control step, one speed profile over the whole path."""
    costs = [max(distance(a, b) / motion.approach_speed, rotation_angle(a, b) / motion.turn_speed)
             for a, b in itertools.pairwise(path)]
    total = float(sum(costs))
    n = _steps_for(total, motion)
    bounds = np.concatenate([[0.0], np.cumsum(costs)])
    out = []
    for s in profile(n, motion.ramp) if n else []:
        u = s * total
        k = int(min(np.searchsorted(bounds, u, side="right") - 1, len(costs) - 1))
        local = 0.0 if costs[k] <= 0 else (u - bounds[k]) / costs[k]
        out.append(interp_pose(path[k], path[k + 1], float(np.clip(local, 0.0, 1.0))))
    return out
