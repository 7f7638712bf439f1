"""LEAP finger kinematics: chains and slots from the hand description, FK against the simulated hand, both IKs."""

from __future__ import annotations

import numpy as np
import pytest

from dexcraft_pb.robots.leap_fingers import (
    FINGER_JOINTS,
    FINGERS,
    TIP_LINKS,
    hand_targets,
    leap_finger,
    with_finger,
)
from dexcraft_pb.robots.xarm6_leap import XArm6Leap


def test_chains_follow_the_urdf_tree() -> None:
    # MCP flexion, MCP side, PIP, DIP per finger (thumb: CMC, axial, MCP, IP), as in the official LEAP URDF.
    assert FINGER_JOINTS == {"index": ("1", "0", "2", "3"), "middle": ("5", "4", "6", "7"),
                             "ring": ("9", "8", "10", "11"), "thumb": ("12", "13", "14", "15")}
    assert TIP_LINKS == {"index": "fingertip", "middle": "fingertip_2", "ring": "fingertip_3",
                         "thumb": "thumb_fingertip"}


def test_hand_targets_fill_each_finger_in_paper_order() -> None:
    q = hand_targets(thumb=(1, 2, 3, 4), index=(5, 6, 7, 8), middle=(9, 10, 11, 12), ring=(13, 14, 15, 16))
    # Paper order: MCP-flex index, middle, ring, thumb CMC | sides + thumb axial | PIPs + thumb MCP | DIPs + IP.
    np.testing.assert_array_equal(q, [5, 9, 13, 1, 6, 10, 14, 2, 7, 11, 15, 3, 8, 12, 16, 4])
    np.testing.assert_array_equal(hand_targets(), np.zeros(16))


def test_with_finger_replaces_one_finger_and_copies() -> None:
    q = hand_targets(thumb=(1, 2, 3, 4), index=(5, 6, 7, 8))
    out = with_finger(q, "thumb", (0.5, 0.5, 0.5, 0.5))
    np.testing.assert_array_equal(out, hand_targets(thumb=(0.5, 0.5, 0.5, 0.5), index=(5, 6, 7, 8)))
    np.testing.assert_array_equal(q, hand_targets(thumb=(1, 2, 3, 4), index=(5, 6, 7, 8)))  # input untouched


@pytest.mark.parametrize("finger", FINGERS)
def test_tip_frame_matches_the_simulated_hand(client, finger: str) -> None:
    # The experts plan finger targets with this numpy copy of the hand; it must agree with the loaded URDF.
    robot = XArm6Leap(client)
    rng = np.random.default_rng(1)
    model = leap_finger(finger)
    for _ in range(3):
        q4 = rng.uniform(model.lower, model.upper)
        q = robot.joint_positions()
        q[6:] = hand_targets(**{finger: q4})
        robot.reset_joints(q)  # a kinematics check on a scratch scene, not an episode
        tip = np.linalg.inv(robot.tcp_pose().matrix()) @ robot.link_pose(TIP_LINKS[finger]).matrix()
        np.testing.assert_allclose(model.tip_frame(q4), tip, atol=1e-5)


@pytest.mark.parametrize("finger", FINGERS)
def test_hand_tip_frame_matches_the_simulated_hand(client, finger: str) -> None:
    # The other evaluation order (from all 16 hand joints), used by the point IK.
    robot = XArm6Leap(client)
    rng = np.random.default_rng(3)
    lower, upper = robot.lower[6:], robot.upper[6:]
    for _ in range(3):
        q = robot.joint_positions()
        q[6:] = rng.uniform(lower, upper)
        robot.reset_joints(q)  # a kinematics check on a scratch scene, not an episode
        tip = np.linalg.inv(robot.tcp_pose().matrix()) @ robot.link_pose(TIP_LINKS[finger]).matrix()
        np.testing.assert_allclose(leap_finger(finger).hand_tip_frame(q[6:]), tip, atol=1e-5)


@pytest.mark.parametrize("finger", FINGERS)
def test_pad_ik_reaches_a_pad_pose_the_finger_can_take(finger: str) -> None:
    model = leap_finger(finger)
    q4 = model.lower + (model.upper - model.lower) * np.array([0.5, 0.5, 0.4, 0.4])
    centre, normal = model.pad(q4)
    solution = model.solve_pad(centre, normal, [np.zeros(4)])
    assert solution.position_error < 1e-4
    assert solution.normal_cos > 0.999
    assert np.all(solution.q >= model.lower) and np.all(solution.q <= model.upper)


@pytest.mark.parametrize("finger", FINGERS)
def test_point_ik_moves_only_its_finger_onto_a_reachable_point(finger: str) -> None:
    model = leap_finger(finger)
    goal_q = hand_targets(**{finger: (0.8, 0.1, 0.6, 0.5)})
    tip = model.hand_tip_frame(goal_q)
    target = tip[:3, :3] @ model.pad_tip_local + tip[:3, 3]
    start = np.full(16, 0.3)
    q = model.point_ik(target, start, model.pad_tip_local, rest=np.array([0.8, 0.1, 0.6, 0.5]))
    reached = model.hand_tip_frame(q)
    assert np.linalg.norm(reached[:3, :3] @ model.pad_tip_local + reached[:3, 3] - target) < 5e-4
    others = [i for i in range(16) if i not in model.slots]
    np.testing.assert_array_equal(q[others], start[others])
