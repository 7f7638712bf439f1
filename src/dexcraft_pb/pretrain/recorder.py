"""The recorder of a G2D-Pretrain trajectory: one 20 Hz control step at a time, the observation and the action.

Every control step sends one 28-D delta action to :class:`~dexcraft_pb.robots.shadow_floating.ShadowFloating`;
the recorded action is exactly what was sent. Stored per step (canonical Shadow space, float32 unless noted;
DESIGN §6):

- ``action`` (28): palm (TCP) delta — translation, m, and roll/pitch/yaw, rad, about world axes — then 22
  joint-target deltas, Dexonomy order.
- ``qpos`` (28): palm position (3, m) + palm rotation vector (3, rad), world frame, then the 22 measured
  joint angles. The first six play the role of the LEAP robot's six arm joints: a LEAP state embedded with
  ``robots.adapter.leap_to_shadow`` puts its arm joints there and zeros in the unused Shadow slots, which is
  the paper's zero padding.
- ``qvel`` (28): palm linear (m/s) and angular (rad/s) velocity, world frame, then the 22 joint velocities.
- ``prev_target`` (28): the commanded palm target (position + rotation vector) and the 22 joint targets in
  force when the observation was taken.
- ``eef_pose`` (7): palm position + quaternion xyzw (w >= 0). ``tool_pose`` (7): the object's centre-of-mass
  frame, same layout. ``goal_pose`` (7): where the object would end if it stayed in the hand.
- ``hand_kp`` (16, 3): the 16 Shadow keypoints (link origins, world), by batched FK of the measured state.
- ``goal_hand_kp`` (16, 3): ``hand_kp`` at the end frame of the step's stage (added by the demo writer).
- ``stage`` (int64, :class:`dexcraft_pb.keys.PretrainStage`): APPROACH = 0 (ends when the open hand is at the
  pre-grasp), CLOSE = 1 (ends after the squeeze), LIFT = 2 (lift and carry, ends at the last frame). The
  sub-goal frames are therefore the pre-grasp, squeeze and end frames.
- ``grasp`` (bool, >= 2 fingers touching the object), ``align``/``trigger`` (always False: no tool to
  operate), ``success`` (True on the last frame), ``joint_position`` (0: a rigid object), ``grasp_type``
  (int64, taxonomy id).

Point clouds are not stored by default: they are regenerated at load time by re-rendering the recorded
scene (:class:`~dexcraft_pb.pretrain.renderer.SceneRenderer`, which undoes the palm offset with
:func:`palm_to_root`); :mod:`dexcraft_pb.pretrain.reader` has the measurement behind that.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from pybullet_utils.bullet_client import BulletClient
from scipy.spatial.transform import Rotation

from dexcraft_pb.keys import PretrainStage
from dexcraft_pb.pretrain.grasp_record import NUM_SHADOW_JOINTS
from dexcraft_pb.pretrain.motion import canonical_quat, interp_pose, profile
from dexcraft_pb.pretrain.trajectory_config import FilterConfig
from dexcraft_pb.robots.joint_orders import SHADOW_KEYPOINT_LINKS
from dexcraft_pb.robots.keypoints import KeypointFK, to_world
from dexcraft_pb.robots.shadow_floating import ROOT_TO_PALM, ShadowFloating
from dexcraft_pb.sim.cameras import DEFAULT_CAMERAS, PointCloudConfig, capture_pointcloud
from dexcraft_pb.sim.pose import Pose

# Links that count as a finger touching the object (the little finger's metacarpal belongs to the palm).
FINGER_LINKS: Mapping[str, tuple[str, ...]] = {
    "ff": ("ffknuckle", "ffproximal", "ffmiddle", "ffdistal", "fftip"),
    "mf": ("mfknuckle", "mfproximal", "mfmiddle", "mfdistal", "mftip"),
    "rf": ("rfknuckle", "rfproximal", "rfmiddle", "rfdistal", "rftip"),
    "lf": ("lfknuckle", "lfproximal", "lfmiddle", "lfdistal", "lftip"),
    "th": ("thbase", "thproximal", "thhub", "thmiddle", "thdistal", "thtip"),
}


class Recorder:
    """Runs the hand toward targets one control step at a time and records (observation, action) pairs."""

    def __init__(self, client: BulletClient, hand: ShadowFloating, body: int, supports: Sequence[int],
                 filters: FilterConfig, grasp_type_id: int, store_pointcloud: bool) -> None:
        self.client, self.hand, self.body, self.supports = client, hand, body, tuple(supports)
        self.filters = filters
        self.grasp_type_id = grasp_type_id
        self.store_pointcloud = store_pointcloud
        self.rows: list[dict[str, np.ndarray]] = []
        self.blowup = False
        self._by_index = {index: name for name, index in hand.link_index.items()}
        self._hand_links = list(range(client.getNumJoints(hand.body)))

    # ---- signals

    def fingers_touching(self) -> set[str]:
        names = {self._by_index[pt[3]] for pt in self.client.getContactPoints(bodyA=self.hand.body, bodyB=self.body)
                 if pt[8] <= self.filters.contact_distance}
        return {finger for finger, links in FINGER_LINKS.items() if names & set(links)}

    def on_support(self) -> bool:
        return any(self.client.getContactPoints(bodyA=self.body, bodyB=s) for s in self.supports)

    def object_pose(self) -> Pose:
        pos, quat = self.client.getBasePositionAndOrientation(self.body)
        return Pose(tuple(pos), tuple(quat))

    # ---- stepping

    def observe(self, stage: PretrainStage) -> dict[str, np.ndarray]:
        """The current step's stored keys (all but ``action``; root pose and joints ride along for the FK)."""
        hand, client = self.hand, self.client
        palm_id = hand.link_id(hand.tcp_link)
        state = client.getLinkState(hand.body, palm_id, computeLinkVelocity=1, computeForwardKinematics=1)
        palm_pos, palm_quat = np.asarray(state[4]), canonical_quat(state[5])
        joints, velocities = hand.joint_positions(), hand.joint_velocities()
        target = Pose.from_matrix(hand.root_target) * ROOT_TO_PALM
        root = hand.root_pose()
        obj = self.object_pose()
        row = {
            "qpos": np.concatenate([palm_pos, Rotation.from_quat(palm_quat).as_rotvec(), joints]),
            "qvel": np.concatenate([state[6], state[7], velocities]),
            "prev_target": np.concatenate([target.p, Rotation.from_quat(target.q_xyzw).as_rotvec(),
                                           hand.prev_target]),
            "eef_pose": np.concatenate([palm_pos, palm_quat]),
            "tool_pose": np.concatenate([obj.p, canonical_quat(obj.q_xyzw)]),
            "root_pose": np.concatenate([root.p, root.q_xyzw]),
            "joints": joints,
        }
        row = {key: value.astype(np.float32) for key, value in row.items()}
        row["stage"] = np.asarray(stage, dtype=np.int64)
        row["grasp"] = np.asarray(len(self.fingers_touching()) >= self.filters.min_fingers)
        if self.store_pointcloud:
            points, labels = capture_pointcloud(client, DEFAULT_CAMERAS, [self.body], hand.body,
                                                [*self._hand_links, -1], PointCloudConfig())
            row["pointcloud"], row["point_labels"] = points, labels
        return row

    def step_to(self, root: Pose, joints: np.ndarray, stage: PretrainStage) -> None:
        """One control step whose targets are ``root`` and ``joints``; records what was observed and sent."""
        hand = self.hand
        row = self.observe(stage)
        palm_now = Pose.from_matrix(hand.root_target) * ROOT_TO_PALM
        palm_goal = root * ROOT_TO_PALM
        action = np.zeros(6 + NUM_SHADOW_JOINTS)
        action[:3] = np.subtract(palm_goal.p, palm_now.p)
        action[3:6] = Rotation.from_matrix(palm_goal.matrix()[:3, :3] @ palm_now.matrix()[:3, :3].T).as_euler("xyz")
        action[6:] = joints - hand.prev_target
        # What the robot executes: float32 values inside its per-step bounds.
        action = np.clip(action.astype(np.float32), -hand.bounds, hand.bounds).astype(np.float32)
        row["action"] = action
        self.rows.append(row)
        hand.step(action.astype(np.float64))
        lin, ang = self.client.getBaseVelocity(self.body)
        if not (np.all(np.isfinite(lin)) and np.linalg.norm(lin) < 5.0 and np.linalg.norm(ang) < 100.0):
            self.blowup = True

    def segment(self, a: tuple[Pose, np.ndarray], b: tuple[Pose, np.ndarray], n: int, stage: PretrainStage,
                ramp: float) -> None:
        """``n`` control steps on the time profile from (root, joint targets) ``a`` to ``b``."""
        if n == 0:
            return
        for s in profile(n, ramp):
            self.step_to(interp_pose(a[0], b[0], float(s)), a[1] + s * (b[1] - a[1]), stage)
            if self.blowup:
                return


def hand_keypoints(fk: KeypointFK, root_pose: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """(T, 16, 3) float32 world keypoints from (T, 7) root poses (xyz + quat xyzw) and (T, 22) joints."""
    import torch

    with torch.no_grad():
        local = fk(torch.as_tensor(joints, dtype=fk.dtype))
        world = to_world(local, torch.as_tensor(root_pose[:, :3], dtype=fk.dtype),
                         torch.as_tensor(root_pose[:, 3:], dtype=fk.dtype))
    return world.numpy().astype(np.float32)


def palm_to_root(qpos: np.ndarray) -> np.ndarray:
    """(T, 28) stored qpos -> (T, 7) hand-root poses (xyz + quat xyzw), undoing the palm offset."""
    palm = np.asarray(qpos, dtype=np.float64)
    rot = Rotation.from_rotvec(palm[:, 3:6])
    offset = -np.asarray(ROOT_TO_PALM.p)
    pos = palm[:, :3] + rot.apply(offset)
    return np.concatenate([pos, rot.as_quat()], axis=1)


def keypoint_link_names() -> tuple[str, ...]:
    """The 16 links whose origins are ``hand_kp`` (for documentation and inspection)."""
    return SHADOW_KEYPOINT_LINKS
