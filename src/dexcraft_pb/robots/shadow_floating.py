"""The floating right Shadow hand used to generate pretraining trajectories.

State/action layout: the canonical 28-D action = 6-D palm (TCP) delta, as for the LEAP robot, + 22 joint-target
deltas in Dexonomy's order (``joint_orders.SHADOW_JOINT_ORDER``).

The floating base is the hand's actuator: a fixed constraint between the world and the root link is moved to
the commanded root pose every physics substep (mocap-style, interpolated like the arm targets of the LEAP
robot), with a force cap so that contacts can still resist it. Objects are never constrained to the hand.

Tendon coupling: as on the real hand, the distal (J1) and middle (J2) joints of FF, MF, RF and LF share one
actuator, J0 = J1 + J2. The controller forms J0 from the two commanded targets and sends J0 / 2 to both
joints — the equal split the tendon produces when the finger moves freely.
"""

from __future__ import annotations

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient
from scipy.spatial.transform import Rotation

from dexcraft_pb import urdf_dir
from dexcraft_pb.robots.base import RobotBody
from dexcraft_pb.robots.controllers import (
    EEFDeltaConfig,
    JointDeltaConfig,
    action_bounds,
    apply_eef_delta,
    check_action,
)
from dexcraft_pb.robots.joint_orders import (
    SHADOW_ACTION_DIM,
    SHADOW_COUPLED_FINGERS,
    SHADOW_JOINT_ORDER,
    SHADOW_TCP_LINK,
)
from dexcraft_pb.robots.shadow_model import ROOT_TO_PALM_Z
from dexcraft_pb.sim.pose import Pose

ACTION_LAYOUT = "6 palm delta (m, rad) + 22 Shadow joint-target deltas (rad, Dexonomy order)"
ROOT_TO_PALM = Pose((0.0, 0.0, ROOT_TO_PALM_Z))
DEFAULT_ROOT_POSE = Pose((0.0, 0.0, 0.3))
COUPLED_PAIRS = tuple(
    (SHADOW_JOINT_ORDER.index(f"{finger}J1"), SHADOW_JOINT_ORDER.index(f"{finger}J2"))
    for finger in SHADOW_COUPLED_FINGERS
)


def couple_targets(targets: np.ndarray) -> np.ndarray:
    """Apply the J0 = J1 + J2 tendon coupling to 22 joint targets: both joints get J0 / 2."""
    out = np.array(targets, dtype=np.float64, copy=True)
    for j1, j2 in COUPLED_PAIRS:
        half = 0.5 * (out[..., j1] + out[..., j2])
        out[..., j1] = half
        out[..., j2] = half
    return out


class ShadowFloating(RobotBody):
    """The floating Shadow hand driven through the 28-D canonical action.

    Args:
        client: PyBullet client.
        root_pose: initial world pose of the hand root (Dexonomy's root frame, 0.034 m below the palm).
        base_force: force cap of the mocap constraint, N.
        finger_force, finger_gain: finger position motors (torque cap N·m, positionGain).
    """

    def __init__(self, client: BulletClient, root_pose: Pose = DEFAULT_ROOT_POSE,
                 eef: EEFDeltaConfig | None = None, hand_delta: JointDeltaConfig | None = None,
                 base_force: float = 200.0, finger_force: float = 0.95, finger_gain: float = 0.3) -> None:
        super().__init__(client, urdf_dir() / "shadow_hand.urdf", root_pose, False, SHADOW_JOINT_ORDER)
        self.eef_config = eef or EEFDeltaConfig()
        self.hand_delta = hand_delta or JointDeltaConfig()
        self.bounds = action_bounds(len(SHADOW_JOINT_ORDER), self.eef_config, self.hand_delta)
        self.base_force = base_force
        self.finger_force = finger_force
        self.finger_gain = finger_gain
        self._finger_forces = [finger_force] * len(SHADOW_JOINT_ORDER)
        self._finger_gains = [finger_gain] * len(SHADOW_JOINT_ORDER)
        self._substeps: tuple[np.ndarray, np.ndarray] | None = None
        self.tcp_link = SHADOW_TCP_LINK
        self.constraint = client.createConstraint(self.body, -1, -1, -1, pybullet.JOINT_FIXED, [0, 0, 0],
                                                  [0, 0, 0], root_pose.p, childFrameOrientation=root_pose.q_xyzw)
        self.root_target = root_pose.matrix()
        self._root_from = self.root_target.copy()
        self.prev_target = np.zeros(len(SHADOW_JOINT_ORDER))
        self._from_target = self.prev_target.copy()
        self.reset(root_pose)

    def reset(self, root_pose: Pose, qpos: np.ndarray | None = None) -> None:
        """Place the hand (episode initialisation) with joints ``qpos`` (22, default open) and hold it there."""
        qpos = np.zeros(len(SHADOW_JOINT_ORDER)) if qpos is None else np.asarray(qpos, dtype=np.float64)
        qpos = np.clip(couple_targets(qpos), self.lower, self.upper)
        self.client.resetBasePositionAndOrientation(self.body, root_pose.p, root_pose.q_xyzw)
        self.client.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0])
        self.reset_joints(qpos)
        self.root_target = root_pose.matrix()
        self._root_from = self.root_target.copy()
        self._substeps = None
        self.prev_target = qpos.copy()
        self._from_target = qpos.copy()
        self._send(np.asarray(root_pose.p, dtype=np.float64), np.asarray(root_pose.q_xyzw, dtype=np.float64), qpos)

    def set_action(self, action: np.ndarray) -> np.ndarray:
        """New root target and 22 coupled joint targets from a 28-D action; returns the joint targets."""
        action = check_action(action, SHADOW_ACTION_DIM, ACTION_LAYOUT)
        action = np.clip(action, -self.bounds, self.bounds)
        palm_target = Pose.from_matrix(self.root_target) * ROOT_TO_PALM
        palm_target = apply_eef_delta(palm_target.matrix(), action[:6])
        self._root_from = self.root_target
        self.root_target = palm_target @ ROOT_TO_PALM.inverse().matrix()
        self._substeps = None
        target = np.clip(couple_targets(self.prev_target + action[6:]), self.lower, self.upper)
        self._from_target = self.prev_target
        self.prev_target = target
        return target

    def _substep_roots(self, n_substeps: int) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) positions and (n, 4) xyzw quaternions of the root along this control step's motion.

        Linear in position; spherical in orientation (the relative rotation vector scaled by the substep's
        share). All substeps at once: one vectorised scipy call per control step instead of three scalar ones
        per substep, which were a third of a pretraining trajectory's CPU time (measured with cProfile).
        """
        if self._substeps is None or len(self._substeps[0]) != n_substeps:
            alpha = np.arange(1, n_substeps + 1, dtype=np.float64)[:, None] / n_substeps
            start = Rotation.from_matrix(self._root_from[:3, :3])
            rel = (Rotation.from_matrix(self.root_target[:3, :3]) * start.inv()).as_rotvec()
            quats = (Rotation.from_rotvec(alpha * rel) * start).as_quat()
            pos = self._root_from[:3, 3] + alpha * (self.root_target[:3, 3] - self._root_from[:3, 3])
            self._substeps = (pos, quats)
        return self._substeps

    def apply_substep(self, k: int, n_substeps: int) -> None:
        alpha = (k + 1) / n_substeps
        pos, quats = self._substep_roots(n_substeps)
        self._send(pos[k], quats[k], self._from_target + alpha * (self.prev_target - self._from_target))

    def step(self, action: np.ndarray, n_substeps: int = 12) -> None:
        self.set_action(action)
        for k in range(n_substeps):
            self.apply_substep(k, n_substeps)
            self.client.stepSimulation()

    def _send(self, pos: np.ndarray, quat_xyzw: np.ndarray, joints: np.ndarray) -> None:
        self.client.changeConstraint(self.constraint, pos.tolist(), quat_xyzw.tolist(), maxForce=self.base_force)
        self.client.setJointMotorControlArray(
            self.body, self.joint_ids, pybullet.POSITION_CONTROL, targetPositions=joints.tolist(),
            forces=self._finger_forces, positionGains=self._finger_gains,
        )

    def tcp_pose(self) -> Pose:
        return self.link_pose(self.tcp_link)

    def root_pose(self) -> Pose:
        return self.base_link_pose()
