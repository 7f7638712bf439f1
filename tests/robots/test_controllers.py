from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dexcraft_pb.errors import ActionError
from dexcraft_pb.robots.controllers import (
    EEFDeltaConfig,
    JointDeltaConfig,
    action_bounds,
    denormalize_action,
    normalize_action,
)
from dexcraft_pb.robots.grasp_check import (
    POWER_GRASP_TARGETS,
    add_fixed_cylinder,
    close_hand_action,
    max_penetration,
    total_normal_force,
)
from dexcraft_pb.robots.joint_orders import SHADOW_JOINT_ORDER
from dexcraft_pb.robots.shadow_floating import ShadowFloating, couple_targets
from dexcraft_pb.robots.xarm6_leap import XArm6Leap
from dexcraft_pb.sim.pose import Pose


def settle(robot, steps: int = 20) -> None:
    for _ in range(steps):
        robot.step(np.zeros(robot.bounds.shape[0]))


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_one_centimetre_command_moves_the_palm_one_centimetre(client, axis):
    robot = XArm6Leap(client)
    settle(robot)
    before = np.array(robot.tcp_pose().p)
    action = np.zeros(22)
    action[axis] = 0.01
    robot.step(action)
    settle(robot)
    moved = np.array(robot.tcp_pose().p) - before
    expected = np.zeros(3)
    expected[axis] = 0.01
    assert np.abs(moved - expected).max() < 0.002


@pytest.mark.parametrize("axis", [3, 4, 5])
def test_rotation_command_rotates_the_palm_in_place(client, axis):
    robot = XArm6Leap(client)
    settle(robot)
    before = robot.tcp_pose()
    action = np.zeros(22)
    action[axis] = 0.1
    robot.step(action)
    settle(robot)
    after = robot.tcp_pose()
    rotvec = Rotation.from_matrix(after.matrix()[:3, :3] @ before.matrix()[:3, :3].T).as_rotvec()
    expected = np.zeros(3)
    expected[axis - 3] = 0.1
    assert np.abs(rotvec - expected).max() < 0.01
    assert np.linalg.norm(np.array(after.p) - np.array(before.p)) < 0.002


def test_large_commands_are_clipped_and_hand_targets_stay_in_limits(client):
    robot = XArm6Leap(client)
    rng = np.random.default_rng(3)
    for _ in range(30):
        robot.step(rng.uniform(-5, 5, size=22))
        assert np.all(robot.prev_target[6:] >= robot.lower[6:] - 1e-12)
        assert np.all(robot.prev_target[6:] <= robot.upper[6:] + 1e-12)
    assert np.all(np.isfinite(robot.joint_positions()))
    start = robot.prev_target.copy()
    big = np.zeros(22)
    big[6:] = 10.0
    robot.set_action(big)
    assert np.all(robot.prev_target[6:] - start[6:] <= 0.1 + 1e-12)


def test_hand_closes_on_fixed_cylinder_and_stops_at_contact(client):
    robot = XArm6Leap(client)
    cylinder = add_fixed_cylinder(client)
    for _ in range(40):
        robot.step(close_hand_action(robot))
    q = robot.joint_positions()
    touching = robot.contact_links(cylinder)
    assert {"fingertip", "fingertip_2", "fingertip_3", "thumb_fingertip"} <= touching
    # Stopped by contact: the flexion joints rest well short of their (beyond-contact) targets ...
    assert np.all(q[6:9] < POWER_GRASP_TARGETS[:3] - 0.2)
    # ... with a real grip and no blow-up.
    assert total_normal_force(client, robot.body, cylinder) > 5.0
    assert max_penetration(client, robot.body, cylinder) < 0.003
    assert np.abs(robot.joint_velocities()).max() < 0.5


def test_same_actions_give_identical_states(client):
    from dexcraft_pb.sim.client import make_client

    runs = []
    for _ in range(2):
        c = make_client()
        robot = XArm6Leap(c)
        rng = np.random.default_rng(11)
        for _ in range(15):
            robot.step(rng.uniform(-0.05, 0.05, size=22))
        runs.append(np.concatenate([robot.joint_positions(), robot.joint_velocities()]))
        c.disconnect()
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("bad", [np.zeros(21), np.zeros((2, 22)), np.full(22, np.nan)])
def test_bad_actions_raise_one_clear_error(client, bad):
    robot = XArm6Leap(client)
    with pytest.raises(ActionError, match=r"shape \(22,\)"):
        robot.step(bad)


def test_normalized_action_round_trip():
    bounds = action_bounds(16, EEFDeltaConfig(), JointDeltaConfig())
    action = np.random.default_rng(0).uniform(-0.1, 0.1, size=22)
    np.testing.assert_allclose(denormalize_action(normalize_action(action, bounds), bounds), action)
    assert np.all(np.abs(normalize_action(action * 50, bounds)) <= 1.0)


def test_shadow_floating_follows_commands_and_couples_j1_j2(client):
    hand = ShadowFloating(client, Pose((0.0, 0.0, 0.4)))
    for _ in range(10):
        hand.step(np.zeros(28))
    before = np.array(hand.tcp_pose().p)
    action = np.zeros(28)
    action[0] = 0.01
    ff_j2 = SHADOW_JOINT_ORDER.index("FFJ2")
    ff_j1 = SHADOW_JOINT_ORDER.index("FFJ1")
    action[6 + ff_j2] = 0.1  # only J2 commanded: the tendon shares it with J1
    hand.step(action)
    for _ in range(20):
        hand.step(np.zeros(28))
    moved = np.array(hand.tcp_pose().p) - before
    assert abs(moved[0] - 0.01) < 0.002 and np.abs(moved[1:]).max() < 0.002
    q = hand.joint_positions()
    assert q[ff_j1] == pytest.approx(0.05, abs=0.01) and q[ff_j2] == pytest.approx(0.05, abs=0.01)
    with pytest.raises(ActionError, match=r"shape \(28,\)"):
        hand.step(np.zeros(22))


def test_couple_targets_keeps_the_tendon_sum():
    targets = np.zeros(22)
    targets[SHADOW_JOINT_ORDER.index("MFJ2")] = 1.2
    targets[SHADOW_JOINT_ORDER.index("MFJ1")] = 0.2
    coupled = couple_targets(targets)
    assert coupled[SHADOW_JOINT_ORDER.index("MFJ2")] == coupled[SHADOW_JOINT_ORDER.index("MFJ1")] == 0.7
