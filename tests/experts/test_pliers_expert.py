"""Pliers expert: the pinch holds by contact alone, the jaws stay open until the goal, most seeds succeed."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from pybullet_utils.bullet_client import BulletClient

from dexcraft_pb.experts import expert_for
from dexcraft_pb.experts.pliers import PINCH_DEPTH, PINCH_Y, PRESHAPE, THUMB_PAD_FACE_X, PliersExpert
from dexcraft_pb.experts.runner import run_expert
from dexcraft_pb.robots.xarm6_leap import XArm6Leap

from .episode import run_checked_episode

# Pad capsules of the generated LEAP hand (robots/leap_model.py): link, centre in the link frame, radius; the pad
# faces the link's -x axis.
THUMB_PAD = ("thumb_fingertip", (-0.001, -0.045, -0.0145))
INDEX_PAD = ("fingertip", (-0.001, -0.033, 0.015))
PAD_RADIUS = 0.0095


@pytest.fixture(autouse=True)
def _private_urdf_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("DEXCRAFT_PB_CACHE", str(tmp_path_factory.getbasetemp() / "urdf"))
        yield


def test_expert_is_registered() -> None:
    assert expert_for("pliers") is PliersExpert


def test_one_episode_grasps_by_contact_only_and_closes_at_the_goal() -> None:
    result = run_checked_episode("pliers", seed=0)
    assert result["grasped"]
    assert result["max_fingers"] >= 2
    assert result["info"]["fail_reason"] == ""
    # The pinch must not close the jaws on the way: they are still open when the tool first reaches the goal.
    assert result["joint_at_first_align"] is not None
    assert result["joint_at_first_align"] > result["threshold"] + 0.05


def test_pinch_geometry_matches_the_hand(client: BulletClient) -> None:
    # The grasp pose is computed from constants measured on the pre-shaped hand; they must match the URDF.
    robot = XArm6Leap(client)
    q = robot.joint_positions()
    q[6:] = PRESHAPE
    robot.reset_joints(q)  # a kinematics check on a scratch scene, not an episode
    palm_inv = np.linalg.inv(robot.tcp_pose().matrix())
    pads = {}
    for name, (link, centre) in {"thumb": THUMB_PAD, "index": INDEX_PAD}.items():
        frame = palm_inv @ robot.link_pose(link).matrix()
        pads[name] = (frame[:3, :3] @ np.asarray(centre) + frame[:3, 3], frame[:3, :3] @ np.array([-1.0, 0, 0]))
    thumb_centre, thumb_normal = pads["thumb"]
    np.testing.assert_allclose(thumb_normal, [1.0, 0.0, 0.0], atol=0.02)  # thumb pad faces the index
    assert thumb_centre[0] + PAD_RADIUS == pytest.approx(THUMB_PAD_FACE_X, abs=1e-3)
    for centre, _ in pads.values():
        assert centre[1] == pytest.approx(PINCH_Y, abs=2e-3)
        assert -centre[2] == pytest.approx(PINCH_DEPTH, abs=3e-3)
    np.testing.assert_allclose(pads["index"][1], [-1.0, 0.0, 0.0], atol=0.1)


@pytest.mark.slow
def test_success_rate_over_20_seeds() -> None:
    result = run_expert("pliers", episodes=20, seed=0)
    assert result["success_rate"] >= 0.6, result["failure_reasons"]
