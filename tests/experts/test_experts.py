"""Every task's scripted expert: registered under its task, one episode held by contact alone, and its success
rate over 20 seeded episodes (slow, except the spray bottle's)."""

from __future__ import annotations

import pytest

from dexcraft_pb.experts import expert_for
from dexcraft_pb.experts.dispenser import DispenserExpert
from dexcraft_pb.experts.lighter import LighterExpert
from dexcraft_pb.experts.pen import PenExpert
from dexcraft_pb.experts.pliers import PliersExpert
from dexcraft_pb.experts.runner import run_expert
from dexcraft_pb.experts.spray_bottle import SprayBottleExpert
from dexcraft_pb.experts.stapler import StaplerExpert

from .episode import run_checked_episode

EXPERTS = {
    "spray_bottle": SprayBottleExpert,
    "lighter": LighterExpert,
    "dispenser": DispenserExpert,
    "pliers": PliersExpert,
    "stapler": StaplerExpert,
    "pen": PenExpert,
}
# Tasks whose pinch pushes on the tool's sprung joint (experts.sprung_pinch): the tool must still be open when it
# first reaches the goal.
SPRUNG_PINCH = ("pliers", "stapler")
# The 20-seed sweep that runs by default; the others are marked slow.
DEFAULT_SWEEPS = ("spray_bottle",)


@pytest.mark.parametrize("task", list(EXPERTS))
def test_expert_is_registered(task: str) -> None:
    assert expert_for(task) is EXPERTS[task]


@pytest.mark.parametrize("task", list(EXPERTS))
def test_one_episode_grasps_by_contact_only(task: str) -> None:
    result = run_checked_episode(task, seed=0)
    assert result["grasped"]
    assert result["max_fingers"] >= 2
    assert result["info"]["fail_reason"] == ""
    if task in SPRUNG_PINCH:
        # The pinch must not work the tool on the way: it is still open when the tool first reaches the goal.
        assert result["joint_at_first_align"] is not None
        assert result["joint_at_first_align"] > result["threshold"] + 0.05


@pytest.mark.parametrize("task", [task if task in DEFAULT_SWEEPS else pytest.param(task, marks=pytest.mark.slow)
                                  for task in EXPERTS])
def test_success_rate_over_20_seeds(task: str) -> None:
    result = run_expert(task, episodes=20, seed=0)
    assert result["success_rate"] >= 0.6, result["failure_reasons"]
