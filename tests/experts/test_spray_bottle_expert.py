"""Spray-bottle expert: the grasp holds by contact alone, the finger model matches the simulated hand, and the
expert succeeds on most seeds."""

from __future__ import annotations

import numpy as np
import pytest

from dexcraft_pb.experts import expert_for
from dexcraft_pb.experts.runner import run_expert
from dexcraft_pb.experts.spray_bottle import TIP_LINKS, SprayBottleExpert, finger_model, hand_targets
from dexcraft_pb.robots.xarm6_leap import XArm6Leap

from .episode import run_checked_episode


def test_expert_is_registered():
    assert expert_for("spray_bottle") is SprayBottleExpert


def test_one_episode_grasps_by_contact_only():
    result = run_checked_episode("spray_bottle", seed=0)
    assert result["grasped"]
    assert result["max_fingers"] >= 2
    assert result["info"]["fail_reason"] == ""


@pytest.mark.parametrize("finger", ["index", "middle", "ring", "thumb"])
def test_finger_model_matches_the_simulated_hand(client, finger):
    # The expert plans finger targets with a numpy copy of the hand; it must agree with the loaded URDF.
    robot = XArm6Leap(client)
    rng = np.random.default_rng(1)
    model = finger_model(finger)
    for _ in range(3):
        q4 = rng.uniform(model.lower, model.upper)
        q = robot.joint_positions()
        q[6:] = hand_targets(**{finger: q4})
        robot.reset_joints(q)  # a kinematics check on a scratch scene, not an episode
        palm = robot.tcp_pose().matrix()
        tip = np.linalg.inv(palm) @ robot.link_pose(TIP_LINKS[finger]).matrix()
        np.testing.assert_allclose(model.tip_frame(q4), tip, atol=1e-5)


def test_success_rate_over_20_seeds():
    result = run_expert("spray_bottle", episodes=20, seed=0)
    assert result["success_rate"] >= 0.6, result["failure_reasons"]
