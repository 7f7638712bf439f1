"""The robot base class: a PyBullet body whose joints and links are addressed by URDF name."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

from dexcraft_pb.errors import UnknownNameError
from dexcraft_pb.sim.pose import Pose


class RobotBody:
    """A loaded URDF with name maps, joint state access and link poses.

    Args:
        client: the PyBullet client that owns the body.
        urdf_path: URDF file.
        base_pose: world pose of the URDF root link frame.
        fixed_base: weld the root to the world.
        joint_order: URDF joint names in this robot's state/action order.
        self_collision: enable collisions between the robot's own links.
    """

    def __init__(self, client: BulletClient, urdf_path: str | Path, base_pose: Pose, fixed_base: bool,
                 joint_order: Sequence[str], self_collision: bool = False) -> None:
        self.client = client
        # Implicit cylinders are exact; the default tessellated hull grows every cylinder by a 1 mm margin.
        flags = pybullet.URDF_USE_INERTIA_FROM_FILE | pybullet.URDF_USE_IMPLICIT_CYLINDER
        if self_collision:
            flags |= pybullet.URDF_USE_SELF_COLLISION | pybullet.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT
        self.body = client.loadURDF(str(urdf_path), base_pose.p, base_pose.q_xyzw, useFixedBase=fixed_base,
                                    flags=flags)
        self.joint_index: dict[str, int] = {}
        self.link_index: dict[str, int] = {client.getBodyInfo(self.body)[0].decode(): -1}
        for i in range(client.getNumJoints(self.body)):
            info = client.getJointInfo(self.body, i)
            self.joint_index[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
        self.joint_order = tuple(joint_order)
        self.joint_ids = [self.joint_id(name) for name in self.joint_order]
        infos = [client.getJointInfo(self.body, j) for j in self.joint_ids]
        self.lower = np.array([info[8] for info in infos])
        self.upper = np.array([info[9] for info in infos])
        # PyBullet reports the base's centre-of-mass frame; keep the offset to recover the URDF root frame.
        inertial = client.getDynamicsInfo(self.body, -1)
        self._base_inertial = Pose(tuple(inertial[3]), tuple(inertial[4]))

    def joint_id(self, name: str) -> int:
        try:
            return self.joint_index[name]
        except KeyError:
            raise UnknownNameError(f"unknown joint {name!r}; known: {sorted(self.joint_index)}") from None

    def link_id(self, name: str) -> int:
        try:
            return self.link_index[name]
        except KeyError:
            raise UnknownNameError(f"unknown link {name!r}; known: {sorted(self.link_index)}") from None

    @property
    def n_joints(self) -> int:
        return len(self.joint_ids)

    def joint_positions(self) -> np.ndarray:
        return np.array([s[0] for s in self.client.getJointStates(self.body, self.joint_ids)])

    def joint_velocities(self) -> np.ndarray:
        return np.array([s[1] for s in self.client.getJointStates(self.body, self.joint_ids)])

    def reset_joints(self, q: np.ndarray) -> None:
        """Teleport the joints (episode initialisation only, never mid-episode)."""
        for joint, value in zip(self.joint_ids, q, strict=True):
            self.client.resetJointState(self.body, joint, float(value), 0.0)

    def base_link_pose(self) -> Pose:
        """World pose of the URDF root link frame."""
        pos, orn = self.client.getBasePositionAndOrientation(self.body)
        return Pose(tuple(pos), tuple(orn)) * self._base_inertial.inverse()

    def link_pose(self, name: str) -> Pose:
        """World pose of a link's URDF frame (not its centre of mass)."""
        link = self.link_id(name)
        if link == -1:
            return self.base_link_pose()
        state = self.client.getLinkState(self.body, link, computeForwardKinematics=True)
        return Pose(tuple(state[4]), tuple(state[5]))

    def link_positions(self, names: Sequence[str]) -> np.ndarray:
        """(len(names), 3) world positions of link frames."""
        return np.array([self.link_pose(name).p for name in names])

    def contact_links(self, other_body: int) -> set[str]:
        """Names of this robot's links touching ``other_body``."""
        by_index = {index: name for name, index in self.link_index.items()}
        points = self.client.getContactPoints(bodyA=self.body, bodyB=other_body)
        return {by_index[pt[3]] for pt in points}
