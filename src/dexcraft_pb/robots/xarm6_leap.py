"""The xArm6 + LEAP hand robot: 22-D state and action, delta end-effector arm control, delta finger control.

State/action layout (22): 6 arm joints ``joint1..joint6``, then the 16 LEAP joints in the paper's order
(``joint_orders.LEAP_JOINT_ORDER``). Action = 6-D TCP delta (see ``controllers``) + 16 finger-target deltas.

Control per 20 Hz step: the TCP target pose (kept as state, so small commands never drift) moves by the
clipped delta, IK from the previous arm target gives the new arm joint target, finger targets move by their
clipped deltas inside the joint limits; then, over the physics substeps, every joint target is interpolated
linearly from the previous to the new target. Stepped 20 Hz arm targets cause acceleration spikes that drop
pinch grasps (reference/pybullet_grasping.md pitfall 4); per-substep interpolation removes them.
"""

from __future__ import annotations

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

from dexcraft_pb import urdf_dir
from dexcraft_pb.robots.arm_ik import SerialArmKinematics, origin_matrix
from dexcraft_pb.robots.base import RobotBody
from dexcraft_pb.robots.controllers import (
    EEFDeltaConfig,
    HandMotorConfig,
    JointDeltaConfig,
    action_bounds,
    apply_eef_delta,
    check_action,
)
from dexcraft_pb.robots.joint_orders import (
    ARM_HAND_JOINT_ORDER,
    LEAP_ACTION_DIM,
    LEAP_TCP_LINK,
    XARM6_JOINT_ORDER,
)
from dexcraft_pb.robots.xarm6_model import XARM6_JOINTS, XArm6LeapParams
from dexcraft_pb.sim.pose import Pose

DEFAULT_BASE_POSE = Pose((-0.615, 0.0, 0.0))
# Arm rest configuration (the paper's benchmark): palm ~0.2 m above the table, facing down, fingers along +x.
REST_ARM_QPOS = (-0.014, -0.673, -0.038, -0.079, 0.623, -0.018)
ACTION_LAYOUT = "6 TCP delta (m, rad) + 16 LEAP joint-target deltas (rad, paper order)"


class XArm6Leap(RobotBody):
    """xArm6 with the LEAP hand on its flange, driven through the 22-D delta action."""

    def __init__(self, client: BulletClient, base_pose: Pose = DEFAULT_BASE_POSE,
                 eef: EEFDeltaConfig | None = None, hand_delta: JointDeltaConfig | None = None,
                 hand_motor: HandMotorConfig | None = None, self_collision: bool = False,
                 params: XArm6LeapParams | None = None) -> None:
        super().__init__(client, urdf_dir() / "xarm6_leap.urdf", base_pose, True, ARM_HAND_JOINT_ORDER,
                         self_collision=self_collision)
        self.eef_config = eef or EEFDeltaConfig()
        self.hand_delta = hand_delta or JointDeltaConfig()
        self.hand_motor = hand_motor or HandMotorConfig()
        self.bounds = action_bounds(16, self.eef_config, self.hand_delta)
        params = params or XArm6LeapParams()
        palm_xyz, palm_rpy = params.palm_mount()
        origins = [(XARM6_JOINTS[n][2], XARM6_JOINTS[n][3]) for n in XARM6_JOINT_ORDER]
        self.ik = SerialArmKinematics(origins, self.lower[:6], self.upper[:6],
                                      tcp_offset=origin_matrix(palm_xyz, palm_rpy), base=base_pose.matrix())
        self.tcp_link = LEAP_TCP_LINK
        efforts = [XARM6_JOINTS[n][6] for n in XARM6_JOINT_ORDER]
        self._forces = np.array(efforts + [self.hand_motor.force] * 16)
        self._position_gains = np.array([0.3] * 6 + [self.hand_motor.position_gain] * 16)
        self._velocity_gains = np.array([1.0] * 6 + [self.hand_motor.velocity_gain] * 16)
        self.prev_target = np.zeros(LEAP_ACTION_DIM)
        self._from_target = self.prev_target.copy()
        self.tcp_target = np.eye(4)
        self.ik_failures = 0
        self.reset()

    def reset(self, qpos: np.ndarray | None = None) -> None:
        """Put the robot at ``qpos`` (22; default: arm rest, hand open) at rest, targets equal to it."""
        if qpos is None:
            qpos = np.concatenate([REST_ARM_QPOS, np.zeros(16)])
        qpos = np.clip(np.asarray(qpos, dtype=np.float64), self.lower, self.upper)
        self.reset_joints(qpos)
        self.prev_target = qpos.copy()
        self._from_target = qpos.copy()
        self.tcp_target = self.ik.fk(qpos[:6])
        self.ik_failures = 0
        self._send(qpos)

    def set_action(self, action: np.ndarray) -> np.ndarray:
        """Compute the new 22 joint targets from a 22-D action; returns them. Substeps then move towards them."""
        action = check_action(action, LEAP_ACTION_DIM, ACTION_LAYOUT)
        action = np.clip(action, -self.bounds, self.bounds)
        target = self.prev_target.copy()
        tcp_target = apply_eef_delta(self.tcp_target, action[:6])
        arm_q, ok = self.ik.solve(tcp_target, self.prev_target[:6])
        if ok:
            self.tcp_target = tcp_target
        else:
            # Unreachable: go as far as IK got, and re-anchor the target there so it cannot run away.
            self.ik_failures += 1
            self.tcp_target = self.ik.fk(arm_q)
        target[:6] = arm_q
        target[6:] = np.clip(self.prev_target[6:] + action[6:], self.lower[6:], self.upper[6:])
        self._from_target = self.prev_target
        self.prev_target = target
        return target

    def apply_substep(self, k: int, n_substeps: int) -> None:
        """Send the targets interpolated to substep ``k`` of ``n_substeps`` (k = 0 .. n-1)."""
        alpha = (k + 1) / n_substeps
        self._send(self._from_target + alpha * (self.prev_target - self._from_target))

    def step(self, action: np.ndarray, n_substeps: int = 12) -> None:
        """Apply one control step and advance the simulation by ``n_substeps`` physics steps."""
        self.set_action(action)
        for k in range(n_substeps):
            self.apply_substep(k, n_substeps)
            self.client.stepSimulation()

    def _send(self, targets: np.ndarray) -> None:
        self.client.setJointMotorControlArray(
            self.body, self.joint_ids, pybullet.POSITION_CONTROL, targetPositions=targets.tolist(),
            targetVelocities=[0.0] * self.n_joints, forces=self._forces.tolist(),
            positionGains=self._position_gains.tolist(), velocityGains=self._velocity_gains.tolist(),
        )

    def tcp_pose(self) -> Pose:
        """Measured world pose of the TCP (``palm_lower``)."""
        return self.link_pose(self.tcp_link)

    def proprioception(self) -> dict[str, np.ndarray]:
        """``qpos`` (22), ``qvel`` (22), ``prev_target`` (22), ``eef_pose`` (7: xyz + quaternion xyzw)."""
        return {
            "qpos": self.joint_positions(),
            "qvel": self.joint_velocities(),
            "prev_target": self.prev_target.copy(),
            "eef_pose": self.tcp_pose().as_array(),
        }
