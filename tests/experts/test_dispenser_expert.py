"""Dispenser expert: the grasp holds by contact alone and the expert succeeds on most seeds."""

from __future__ import annotations

import pytest

from dexcraft_pb.experts import expert_for
from dexcraft_pb.experts.dispenser import DispenserExpert
from dexcraft_pb.experts.runner import run_expert

from .episode import run_checked_episode


def test_expert_is_registered():
    assert expert_for("dispenser") is DispenserExpert


def test_one_episode_grasps_by_contact_only():
    result = run_checked_episode("dispenser", seed=0)
    assert result["grasped"]
    assert result["max_fingers"] >= 2
    assert result["info"]["fail_reason"] == ""


@pytest.mark.slow
def test_success_rate_over_20_seeds():
    result = run_expert("dispenser", episodes=20, seed=0)
    assert result["success_rate"] >= 0.6, result["failure_reasons"]
