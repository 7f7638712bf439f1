"""Hand keypoints by batched forward kinematics in torch (pytorch-kinematics).

A keypoint is the origin of a link frame; ``joint_orders.KEYPOINT_LINKS`` lists the 16 (or 5) links per hand.
Positions come out in the URDF root frame; ``to_world`` applies a base pose (xyz + quaternion xyzw).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import pytorch_kinematics as pk
import torch

from dexcraft_pb import urdf_dir
from dexcraft_pb.robots.joint_orders import (
    ARM_HAND_JOINT_ORDER,
    KEYPOINT_LINKS,
    LEAP_JOINT_ORDER,
    SHADOW_JOINT_ORDER,
)

# pytorch-kinematics' URDF parser does not know PyBullet's <contact> block and warns for every link.
_CONTACT_BLOCK = re.compile(r"\s*<contact>.*?</contact>", re.DOTALL)


def kinematic_urdf_text(path: str | Path) -> str:
    """URDF text with simulator-only tags removed, for pytorch-kinematics."""
    return _CONTACT_BLOCK.sub("", Path(path).read_text())


class KeypointFK:
    """Batched link-origin positions of a kinematic tree.

    Args:
        urdf_path: the robot's URDF.
        joint_order: URDF joint names in the order of the input columns.
        link_names: the links whose frame origins are returned.
        dtype: torch dtype of the chain and the outputs.
    """

    def __init__(self, urdf_path: str | Path, joint_order: Sequence[str], link_names: Sequence[str],
                 dtype: torch.dtype = torch.float32) -> None:
        self.chain = pk.build_chain_from_urdf(kinematic_urdf_text(urdf_path)).to(dtype=dtype)
        chain_joints = self.chain.get_joint_parameter_names()
        missing = sorted(set(chain_joints) - set(joint_order))
        if missing or len(joint_order) != len(chain_joints):
            raise ValueError(f"joint_order must name exactly the chain's joints; missing {missing}")
        # Column permutation: input order -> the chain's own joint order.
        self._perm = torch.tensor([list(joint_order).index(name) for name in chain_joints])
        self.link_names = tuple(link_names)
        self._frames = self.chain.get_frame_indices(*self.link_names)
        self.dtype = dtype

    @property
    def n_joints(self) -> int:
        return int(self._perm.numel())

    def transforms(self, q: torch.Tensor) -> torch.Tensor:
        """(B, L, 4, 4) link frames in the root frame for joint angles q (B, n_joints)."""
        q = torch.as_tensor(q, dtype=self.dtype)
        if q.ndim != 2 or q.shape[1] != self.n_joints:
            raise ValueError(f"q must have shape (B, {self.n_joints}), got {tuple(q.shape)}")
        fk = self.chain.forward_kinematics(q[:, self._perm], frame_indices=self._frames)
        return torch.stack([fk[name].get_matrix() for name in self.link_names], dim=1)

    def __call__(self, q: torch.Tensor) -> torch.Tensor:
        """(B, L, 3) link-origin positions in the root frame."""
        return self.transforms(q)[..., :3, 3]


def quat_xyzw_to_matrix(q_xyzw: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternions, xyzw, -> (..., 3, 3) rotation matrices."""
    x, y, z, w = q_xyzw.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ], dim=-1).reshape(*q_xyzw.shape[:-1], 3, 3)


def to_world(points: torch.Tensor, base_pos: torch.Tensor, base_quat_xyzw: torch.Tensor) -> torch.Tensor:
    """Points (B, L, 3) in a base frame -> world, for base poses (B, 3) + (B, 4) or unbatched (3,) + (4,)."""
    rot = quat_xyzw_to_matrix(torch.as_tensor(base_quat_xyzw, dtype=points.dtype))
    pos = torch.as_tensor(base_pos, dtype=points.dtype)
    if rot.ndim == 2:
        return points @ rot.T + pos
    return torch.einsum("bij,blj->bli", rot, points) + pos[:, None, :]


def leap_hand_keypoints(n: int = 16, dtype: torch.dtype = torch.float32) -> KeypointFK:
    """Keypoints of the standalone LEAP hand (root ``palm_lower``); input: 16 joints in paper order."""
    return KeypointFK(urdf_dir() / "leap_hand.urdf", LEAP_JOINT_ORDER, KEYPOINT_LINKS["leap"][n], dtype)


def arm_hand_keypoints(n: int = 16, dtype: torch.dtype = torch.float32) -> KeypointFK:
    """Keypoints of xArm6 + LEAP (root ``link_base``); input: the 22-D qpos (arm, then LEAP paper order)."""
    return KeypointFK(urdf_dir() / "xarm6_leap.urdf", ARM_HAND_JOINT_ORDER, KEYPOINT_LINKS["leap"][n], dtype)


def shadow_keypoints(n: int = 16, dtype: torch.dtype = torch.float32) -> KeypointFK:
    """Keypoints of the Shadow hand (root = Dexonomy's hand root); input: 22 joints in Dexonomy order."""
    return KeypointFK(urdf_dir() / "shadow_hand.urdf", SHADOW_JOINT_ORDER, KEYPOINT_LINKS["shadow"][n], dtype)
