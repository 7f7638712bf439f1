"""The project's single pose convention: position in metres + quaternion in **xyzw** order (PyBullet's).

Every quaternion in dexcraft_pb is xyzw unless its name says otherwise (``_wxyz`` for Dexonomy files).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class Pose:
    """A rigid transform: ``p`` (3,) metres and ``q_xyzw`` (4,) unit quaternion."""

    p: tuple[float, float, float]
    q_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    @classmethod
    def from_matrix(cls, matrix: np.ndarray) -> Pose:
        quat = Rotation.from_matrix(matrix[:3, :3]).as_quat()
        return cls(tuple(float(v) for v in matrix[:3, 3]), tuple(float(v) for v in quat))

    def matrix(self) -> np.ndarray:
        out = np.eye(4)
        out[:3, :3] = Rotation.from_quat(self.q_xyzw).as_matrix()
        out[:3, 3] = self.p
        return out

    def __mul__(self, other: Pose) -> Pose:
        return Pose.from_matrix(self.matrix() @ other.matrix())

    def inverse(self) -> Pose:
        return Pose.from_matrix(np.linalg.inv(self.matrix()))

    def as_array(self) -> np.ndarray:
        """(7,) = xyz + quaternion xyzw."""
        return np.array([*self.p, *self.q_xyzw], dtype=np.float64)


def pose_errors(pose: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 7) poses and targets (xyz + quaternion xyzw) -> (position error m, rotation error deg), each (...)."""
    pose, target = np.asarray(pose, np.float64), np.asarray(target, np.float64)
    position = np.linalg.norm(pose[..., :3] - target[..., :3], axis=-1)
    relative = (Rotation.from_quat(pose[..., 3:].reshape(-1, 4))
                * Rotation.from_quat(target[..., 3:].reshape(-1, 4)).inv())
    return position, np.degrees(relative.magnitude()).reshape(position.shape)


def quat_xyzw_to_wxyz(q_xyzw: np.ndarray) -> np.ndarray:
    q = np.asarray(q_xyzw)
    return np.concatenate([q[..., 3:4], q[..., :3]], axis=-1)


def quat_wxyz_to_xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    q = np.asarray(q_wxyz)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)
