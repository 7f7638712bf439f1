"""Pen expert: the grasp holds by contact alone, the planned grasp angle is one of the allowed ones, and (slow)
its success rate over seeded episodes."""

from __future__ import annotations

import numpy as np
import pytest

from dexcraft_pb.experts import expert_for
from dexcraft_pb.experts.pen import GRASP_ANGLES_DEG, PenExpert, grasp_in_tool
from dexcraft_pb.experts.runner import run_expert
from dexcraft_pb.registration import make

from .episode import run_checked_episode


def test_expert_is_registered() -> None:
    assert expert_for("pen") is PenExpert


def test_one_episode_grasps_by_contact_only() -> None:
    result = run_checked_episode("pen", seed=0)
    assert result["grasped"]
    assert result["max_fingers"] >= 2
    assert result["info"]["fail_reason"] == ""


def test_plan_picks_an_allowed_grasp_angle_and_leaves_the_scene_untouched() -> None:
    with make("pen") as env:
        env.reset(seed=3)
        before = (env.tool.pose(), env.robot.joint_positions())
        expert = PenExpert(env)
        expert.reset()  # plans: arm IK and disc checks only, no simulation
        assert round(np.degrees(expert.grasp_angle)) in {round(a) for a in GRASP_ANGLES_DEG}
        assert env.tool.pose() == before[0]
        np.testing.assert_array_equal(env.robot.joint_positions(), before[1])


def test_grasp_keeps_the_pen_axis_along_palm_y() -> None:
    for angle in np.radians(GRASP_ANGLES_DEG):
        palm_in_tool = grasp_in_tool(angle)
        # The palm's y axis (index on top) runs along the pen axis, so the index adduction clicks along it.
        np.testing.assert_allclose(palm_in_tool[:3, 1], [0.0, 0.0, 1.0], atol=1e-12)


@pytest.mark.slow
def test_success_rate_over_20_seeds() -> None:
    result = run_expert("pen", episodes=20, seed=0)
    assert result["success_rate"] >= 0.6, result["failure_reasons"]
