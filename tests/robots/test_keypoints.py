from __future__ import annotations

import numpy as np
import pytest
import torch

from dexcraft_pb import urdf_dir
from dexcraft_pb.robots.base import RobotBody
from dexcraft_pb.robots.joint_orders import ARM_HAND_JOINT_ORDER, LEAP_JOINT_ORDER, SHADOW_JOINT_ORDER
from dexcraft_pb.robots.keypoints import arm_hand_keypoints, leap_hand_keypoints, shadow_keypoints, to_world
from dexcraft_pb.sim.pose import Pose

CASES = {
    "leap": ("leap_hand.urdf", LEAP_JOINT_ORDER, leap_hand_keypoints),
    "arm_leap": ("xarm6_leap.urdf", ARM_HAND_JOINT_ORDER, arm_hand_keypoints),
    "shadow": ("shadow_hand.urdf", SHADOW_JOINT_ORDER, shadow_keypoints),
}


@pytest.mark.parametrize("n_keypoints", [16, 5])
@pytest.mark.parametrize("case", sorted(CASES))
def test_fk_keypoints_match_pybullet_link_frames(client, case, n_keypoints):
    urdf, order, factory = CASES[case]
    base = Pose((0.1, -0.2, 0.3), (0.0, 0.0, float(np.sin(0.35)), float(np.cos(0.35))))
    robot = RobotBody(client, urdf_dir() / urdf, base, True, order)
    fk = factory(n_keypoints, dtype=torch.float64)
    rng = np.random.default_rng(7)
    q = rng.uniform(robot.lower, robot.upper, size=(1000, len(order)))
    kp = to_world(fk(torch.as_tensor(q)), torch.tensor(base.p), torch.tensor(base.q_xyzw)).numpy()
    assert kp.shape == (1000, n_keypoints, 3)
    worst = 0.0
    for i in range(1000):
        robot.reset_joints(q[i])
        worst = max(worst, float(np.abs(robot.link_positions(fk.link_names) - kp[i]).max()))
    assert worst < 1e-5


def test_keypoints_move_with_fingers_and_reject_bad_shape():
    fk = leap_hand_keypoints()
    q = torch.zeros(2, 16)
    q[1, 0] = 1.0  # index MCP flexion
    kp = fk(q)
    moved = (kp[1] - kp[0]).norm(dim=-1)
    assert moved[0] == 0 and moved[1] == 0  # palm and the MCP frame itself stay
    assert moved[2:5].min() > 0.01 and moved[5:].max() == 0
    with pytest.raises(ValueError, match=r"\(B, 16\)"):
        fk(torch.zeros(3, 15))
