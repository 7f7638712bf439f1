"""Stapler expert: the pinch holds by contact alone, the arm stays open until the goal, most seeds succeed."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from pybullet_utils.bullet_client import BulletClient

from dexcraft_pb.experts import expert_for
from dexcraft_pb.experts.runner import run_expert
from dexcraft_pb.experts.stapler import OPEN, StaplerExpert, grasp_in_tool
from dexcraft_pb.robots.xarm6_leap import XArm6Leap
from dexcraft_pb.tools.registry import resolve_spec

from .episode import run_checked_episode
from .test_pliers_expert import INDEX_PAD, PAD_RADIUS, THUMB_PAD


@pytest.fixture(autouse=True)
def _private_urdf_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("DEXCRAFT_PB_CACHE", str(tmp_path_factory.getbasetemp() / "urdf"))
        yield


def test_expert_is_registered() -> None:
    assert expert_for("stapler") is StaplerExpert


def test_one_episode_grasps_by_contact_only_and_presses_at_the_goal() -> None:
    result = run_checked_episode("stapler", seed=0)
    assert result["grasped"]
    assert result["max_fingers"] >= 2
    assert result["info"]["fail_reason"] == ""
    # The pinch must not press the arm on the way: it is still open when the stapler first reaches the goal.
    assert result["joint_at_first_align"] is not None
    assert result["joint_at_first_align"] > result["threshold"] + 0.05


def test_open_hand_straddles_the_stapler(client: BulletClient) -> None:
    # Pre-shaped at the grasp pose, the thumb pad must sit just outside the arm's top face and the index pad just
    # outside the base's bottom face (tool z), with nothing inside the stapler.
    params = resolve_spec("stapler").params
    half_height = params.height / 2
    robot = XArm6Leap(client)
    q = robot.joint_positions()
    q[6:] = OPEN
    robot.reset_joints(q)  # a kinematics check on a scratch scene, not an episode
    tool_from_palm = grasp_in_tool() @ np.linalg.inv(robot.tcp_pose().matrix())
    centres = {}
    for name, (link, centre) in {"thumb": THUMB_PAD, "index": INDEX_PAD}.items():
        frame = tool_from_palm @ robot.link_pose(link).matrix()
        centres[name] = frame[:3, :3] @ np.asarray(centre) + frame[:3, 3]
    thumb, index = centres["thumb"], centres["index"]
    # Arm top above the thumb, with the arm open: the hinge axis, then along the arm tilted by the rest angle.
    hinge_x = -params.length / 2 + params.hinge_x
    hinge_z = params.hinge_height - half_height
    along = (thumb[0] - hinge_x) / np.cos(params.open_angle)
    arm_top = hinge_z + along * np.sin(params.open_angle) + params.arm_above * np.cos(params.open_angle)
    assert 0.002 < thumb[2] - PAD_RADIUS - arm_top < 0.015  # just above the arm top
    assert 0.002 < -half_height - (index[2] + PAD_RADIUS) < 0.015  # just below the base bottom
    assert abs(thumb[0] - index[0]) < 0.005  # the pinch is straight across the stapler's height
    assert abs(thumb[1]) < 0.01 and abs(index[1]) < 0.01  # about mid-width


@pytest.mark.slow
def test_success_rate_over_20_seeds() -> None:
    result = run_expert("stapler", episodes=20, seed=0)
    assert result["success_rate"] >= 0.6, result["failure_reasons"]
