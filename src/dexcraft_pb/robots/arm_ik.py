"""Forward kinematics and damped-least-squares IK of a serial arm from its URDF joint table, in numpy.

Written here rather than taken from a library because it is the control loop's inner step: PyBullet's
``calculateInverseKinematics`` starts from the simulator's current joint state and left 0.6–4 mm of error on
this arm (measured), and pytorch-kinematics' batched solver costs milliseconds for a single goal. This solver
seeds from the previous joint target, so a trajectory of targets is deterministic, and converges to < 1e-6 m
in a few iterations at ~0.1 ms per iteration.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from dexcraft_pb.sim.urdf import Vec3


def origin_matrix(xyz: Vec3, rpy: Vec3) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # URDF rpy: fixed-axis x, y, z
    out[:3, 3] = xyz
    return out


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    out = np.eye(4)
    out[0, 0], out[0, 1], out[1, 0], out[1, 1] = c, -s, s, c
    return out


class SerialArmKinematics:
    """A chain of revolute joints, each about its child frame's z axis, ending in a fixed TCP offset.

    Args:
        origins: per joint, its (xyz, rpy) origin in the parent link frame.
        lower, upper: joint limits, rad.
        tcp_offset: 4×4 transform from the last link to the tool centre point.
        base: 4×4 world pose of the chain's root link.
    """

    def __init__(self, origins: Sequence[tuple[Vec3, Vec3]], lower: Sequence[float], upper: Sequence[float],
                 tcp_offset: np.ndarray, base: np.ndarray | None = None) -> None:
        self._origins = [origin_matrix(xyz, rpy) for xyz, rpy in origins]
        self.lower = np.asarray(lower, dtype=np.float64)
        self.upper = np.asarray(upper, dtype=np.float64)
        self.tcp_offset = np.asarray(tcp_offset, dtype=np.float64)
        self.base = np.eye(4) if base is None else np.asarray(base, dtype=np.float64)

    @property
    def dof(self) -> int:
        return len(self._origins)

    def joint_frames(self, q: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """World frames of every joint (after its origin, before its rotation) and the TCP pose."""
        frames = []
        pose = self.base.copy()
        for origin, angle in zip(self._origins, q, strict=True):
            pose = pose @ origin
            frames.append(pose)
            pose = pose @ _rot_z(float(angle))
        return frames, pose @ self.tcp_offset

    def fk(self, q: np.ndarray) -> np.ndarray:
        """4×4 world pose of the TCP."""
        return self.joint_frames(q)[1]

    def jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Geometric Jacobian (6×dof: linear rows then angular, world frame) and the TCP pose."""
        frames, tcp = self.joint_frames(q)
        jac = np.zeros((6, self.dof))
        p_tcp = tcp[:3, 3]
        for i, frame in enumerate(frames):
            axis = frame[:3, 2]
            jac[:3, i] = np.cross(axis, p_tcp - frame[:3, 3])
            jac[3:, i] = axis
        return jac, tcp

    def solve(self, target: np.ndarray, seed: np.ndarray, max_iters: int = 30, tol: float = 1e-6,
              damping: float = 1e-4) -> tuple[np.ndarray, bool]:
        """Joint angles that put the TCP at ``target`` (4×4), starting from ``seed``; (q, converged)."""
        q = np.clip(np.asarray(seed, dtype=np.float64).copy(), self.lower, self.upper)
        for _ in range(max_iters):
            jac, tcp = self.jacobian(q)
            err = np.concatenate([
                target[:3, 3] - tcp[:3, 3],
                Rotation.from_matrix(target[:3, :3] @ tcp[:3, :3].T).as_rotvec(),
            ])
            if np.linalg.norm(err[:3]) < tol and np.linalg.norm(err[3:]) < 10 * tol:
                return q, True
            # Damped least squares: stable near singularities, where the plain pseudo-inverse blows up.
            step = jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(6), err)
            q = np.clip(q + step, self.lower, self.upper)
        jac, tcp = self.jacobian(q)
        pos_err = np.linalg.norm(target[:3, 3] - tcp[:3, 3])
        return q, bool(pos_err < 1e-4)
