"""Lighter expert: the grasp holds by contact alone, its finger model matches the simulated hand, and (slow) its
success rate over seeded episodes."""

from __future__ import annotations

import numpy as np
import pytest

from dexcraft_pb.experts import expert_for
from dexcraft_pb.experts.lighter import CHAINS, LighterExpert, hand_targets, tip_frame
from dexcraft_pb.experts.runner import run_expert
from dexcraft_pb.robots.xarm6_leap import XArm6Leap

from .episode import run_checked_episode

TIP_LINKS = {"index": "fingertip", "middle": "fingertip_2", "ring": "fingertip_3", "thumb": "thumb_fingertip"}


def test_expert_is_registered() -> None:
    assert expert_for("lighter") is LighterExpert


def test_one_episode_grasps_by_contact_only() -> None:
    result = run_checked_episode("lighter", seed=0)
    assert result["grasped"]
    assert result["max_fingers"] >= 2
    assert result["info"]["fail_reason"] == ""


@pytest.mark.parametrize("finger", sorted(CHAINS))
def test_finger_model_matches_the_simulated_hand(client, finger: str) -> None:
    # The experts place fingertips with a numpy copy of the hand; it must agree with the loaded URDF.
    robot = XArm6Leap(client)
    rng = np.random.default_rng(3)
    lower, upper = robot.lower[6:], robot.upper[6:]
    for _ in range(3):
        q = robot.joint_positions()
        q[6:] = rng.uniform(lower, upper)
        robot.reset_joints(q)  # a kinematics check on a scratch scene, not an episode
        tip = np.linalg.inv(robot.tcp_pose().matrix()) @ robot.link_pose(TIP_LINKS[finger]).matrix()
        np.testing.assert_allclose(tip_frame(finger, q[6:]), tip, atol=1e-5)


def test_hand_targets_fill_each_finger_in_paper_order() -> None:
    q = hand_targets(thumb=(1, 2, 3, 4), index=(5, 6, 7, 8), middle=(9, 10, 11, 12), ring=(13, 14, 15, 16))
    # Paper order: MCP-flex index, middle, ring, thumb CMC | sides + thumb axial | PIPs + thumb MCP | DIPs + IP.
    np.testing.assert_array_equal(q, [5, 9, 13, 1, 6, 10, 14, 2, 7, 11, 15, 3, 8, 12, 16, 4])


@pytest.mark.slow
def test_success_rate_over_20_seeds() -> None:
    result = run_expert("lighter", episodes=20, seed=0)
    assert result["success_rate"] >= 0.6, result["failure_reasons"]
