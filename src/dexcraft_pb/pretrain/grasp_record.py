"""Static grasps in the project's conventions: :class:`HandQpos` (floating Shadow hand poses) and :class:`GraspRecord`.

A record is what every grasp source produces (Dexonomy files through :mod:`~dexcraft_pb.pretrain.dexonomy`, the
built-in synthesizer through :mod:`~dexcraft_pb.pretrain.synth`) and what a trajectory is made from: metres,
radians, quaternions xyzw (``dexcraft_pb.sim.pose``), plain read-only float64 arrays. The hand root is
Dexonomy's freejoint body, 0.034 m below ``rh_palm``; the pregrasp rows run from the farthest, most open pose
(row 0) toward the grasp (row K-1), and a trajectory visits pregrasp[0..K-1], then grasp, then squeeze.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from dexcraft_pb.pretrain.grasp_types import GraspType, grasp_type
from dexcraft_pb.robots.joint_orders import SHADOW_JOINT_ORDER
from dexcraft_pb.robots.shadow_model import shadow_joint_limits
from dexcraft_pb.sim.pose import quat_wxyz_to_xyzw, quat_xyzw_to_wxyz

# Joint order and ranges are the robot model's (defined once in dexcraft_pb.robots).
SHADOW_JOINT_NAMES: tuple[str, ...] = SHADOW_JOINT_ORDER
SHADOW_JOINT_LIMITS: tuple[tuple[float, float], ...] = tuple(shadow_joint_limits()[name] for name in SHADOW_JOINT_ORDER)
NUM_SHADOW_JOINTS = 22
DEFAULT_OBJECT_MASS = 0.1  # kg, Dexonomy's default when a scene cfg gives none


def _frozen(value: np.ndarray) -> np.ndarray:
    out = np.array(value, dtype=np.float64, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class HandQpos:
    """Floating Shadow hand configurations, one or a batch (leading axes ``...``).

    Attributes:
        root_pos: (..., 3) hand-root position in metres, world frame (Dexonomy's root, 0.034 m below the
            palm).
        root_quat_xyzw: (..., 4) unit quaternion of the hand root, xyzw.
        joints: (..., 22) joint angles in radians, :data:`SHADOW_JOINT_NAMES` order.
    """

    root_pos: np.ndarray
    root_quat_xyzw: np.ndarray
    joints: np.ndarray

    def __post_init__(self) -> None:
        pos = _frozen(self.root_pos)
        quat = _frozen(self.root_quat_xyzw)
        joints = _frozen(self.joints)
        lead = pos.shape[:-1]
        if pos.shape[-1:] != (3,) or quat.shape != (*lead, 4) or joints.shape != (*lead, NUM_SHADOW_JOINTS):
            raise ValueError(
                f"HandQpos shapes must be (...,3), (...,4), (...,22); got {pos.shape}, {quat.shape}, "
                f"{joints.shape}"
            )
        object.__setattr__(self, "root_pos", pos)
        object.__setattr__(self, "root_quat_xyzw", quat)
        object.__setattr__(self, "joints", joints)

    @classmethod
    def from_dexonomy_qpos(cls, qpos: np.ndarray) -> HandQpos:
        """From (..., 29) Dexonomy qpos (xyz, quaternion wxyz, 22 joints); the quaternion is normalised."""
        qpos = np.asarray(qpos, dtype=np.float64)
        quat = quat_wxyz_to_xyzw(qpos[..., 3:7])
        quat = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
        return cls(qpos[..., :3], quat, qpos[..., 7:])

    def to_dexonomy_qpos(self) -> np.ndarray:
        """(..., 29) in Dexonomy's layout (quaternion wxyz)."""
        return np.concatenate([self.root_pos, quat_xyzw_to_wxyz(self.root_quat_xyzw), self.joints], axis=-1)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.root_pos.shape[:-1]

    def __len__(self) -> int:
        if not self.batch_shape:
            raise TypeError("an unbatched HandQpos has no length")
        return self.batch_shape[0]

    def __getitem__(self, index: int | slice | None) -> HandQpos:
        return HandQpos(self.root_pos[index], self.root_quat_xyzw[index], self.joints[index])

    def root_matrix(self) -> np.ndarray:
        """(..., 4, 4) homogeneous hand-root transforms."""
        out = np.zeros((*self.batch_shape, 4, 4))
        out[..., :3, :3] = (
            Rotation.from_quat(self.root_quat_xyzw.reshape(-1, 4))
            .as_matrix()
            .reshape(*self.batch_shape, 3, 3)
        )
        out[..., :3, 3] = self.root_pos
        out[..., 3, 3] = 1.0
        return out


@dataclass(frozen=True, eq=False)
class GraspRecord:
    """One Dexonomy grasp in the project's conventions (metres, radians, quaternions xyzw).

    Attributes:
        source_path: the grasp file.
        format_version: 2 (current API) or 1 (legacy dataset layout).
        hand_name: the file's hand name (``"shadow"``), or None when the file gives none.
        grasp_type_id: GRASP-taxonomy number, 1..33.
        grasp_type_name: Dexonomy template name, e.g. ``"1_Large_Diameter"``.
        pregrasp: (K,) batch, ordered from the farthest/most open pose toward the grasp.
        grasp: the grasp pose (unbatched).
        squeeze: the grasp with joints pushed further into the object (unbatched).
        object_pos: (3,) object position, world frame.
        object_quat_xyzw: (4,) object orientation.
        object_scale: (3,) scale applied to the object mesh.
        object_mass: kg (the scene cfg's, else Dexonomy's default 0.1).
        object_name: the scene cfg's name for the object, when known.
        scene_path: the scene-cfg file, when it was found (v2 only).
        object_mesh_path: the object's mesh file, when the scene cfg names one that exists.
    """

    source_path: Path
    format_version: int
    hand_name: str | None
    grasp_type_id: int
    grasp_type_name: str
    pregrasp: HandQpos
    grasp: HandQpos
    squeeze: HandQpos
    object_pos: np.ndarray
    object_quat_xyzw: np.ndarray
    object_scale: np.ndarray
    object_mass: float = DEFAULT_OBJECT_MASS
    object_name: str | None = None
    scene_path: Path | None = None
    object_mesh_path: Path | None = None

    def __post_init__(self) -> None:
        for name in ("object_pos", "object_quat_xyzw", "object_scale"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    def __repr__(self) -> str:  # the arrays would drown a log line
        return (
            f"GraspRecord({self.grasp_type_name}, K={self.num_pregrasp}, v{self.format_version}, "
            f"object={self.object_name}, file={str(self.source_path)!r})"
        )

    @property
    def grasp_type(self) -> GraspType:
        return grasp_type(self.grasp_type_id)

    @property
    def num_pregrasp(self) -> int:
        return len(self.pregrasp)

    def keyframes(self) -> HandQpos:
        """(K + 2,) batch: the pregrasp rows, then grasp, then squeeze."""
        parts = (self.pregrasp, self.grasp[None], self.squeeze[None])
        return HandQpos(
            np.concatenate([p.root_pos for p in parts]),
            np.concatenate([p.root_quat_xyzw for p in parts]),
            np.concatenate([p.joints for p in parts]),
        )
