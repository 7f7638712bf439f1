"""The ``held`` signal: grasped with the tool off its support — false for a pinch of a tool that still rests on
the table, true once the expert has lifted it. One test per task, on recorded expert episodes."""

from __future__ import annotations

import numpy as np
import pytest

from dexcraft_pb.episodes import Recorder, run_episode
from dexcraft_pb.experts import expert_for
from dexcraft_pb.experts.runner import ExpertAgent
from dexcraft_pb.registration import TASK_NAMES, make
from dexcraft_pb.tasks.base import DexToolTask


class Signals(Recorder):
    """Each step's (grasp, held, tool touching something other than the hand, tool height)."""

    def __init__(self) -> None:
        self.rows: list[tuple[bool, bool, bool, float]] = []

    def add(self, env: DexToolTask, info: dict) -> None:
        self.rows.append((info["grasp"], info["held"], env.tool_supported(), float(env.tool.pose().p[2])))

    def on_reset(self, env: DexToolTask, obs, info) -> None:
        self.add(env, info)

    def on_step(self, env: DexToolTask, step) -> None:
        self.add(env, step.info)


def _pinch_pressed_onto_the_table(task: str) -> list[tuple[bool, bool, bool, float]]:
    """The expert up to its first grasp, then 8 steps of its finger targets with the arm pressing down 1 cm a
    step: the fingers keep closing on a tool pushed against the table."""
    signals = Signals()
    with make(task) as env:
        expert = expert_for(task)(env)
        obs, info = env.reset(seed=0)
        expert.reset()
        while not info["grasp"]:
            obs, _, _, _, info = env.step(expert.act(obs, info))
        for _ in range(8):
            action = np.array(expert.act(obs, info))
            action[:6] = (0.0, 0.0, -0.01, 0.0, 0.0, 0.0)
            obs, _, _, _, info = env.step(action)
            signals.add(env, info)
    return signals.rows


@pytest.mark.parametrize("task", TASK_NAMES)
def test_held_is_false_for_a_pinch_on_the_table_and_true_in_the_lift(task):
    signals = Signals()
    with make(task) as env:
        outcome = run_episode(env, ExpertAgent(expert_for(task)(env)), 0, [signals])
    rows = signals.rows
    assert outcome.success and outcome.stages["held"], f"the {task} expert's seed-0 episode is the recorded lift"
    assert not rows[0][1]  # at rest, untouched
    for grasp, held, supported, _ in rows:
        assert held == (grasp and not supported)  # the paper's grasp, with nothing but the hand touching the tool
    rest_height = rows[0][3]
    assert max(z for _, held, _, z in rows if held) > rest_height + 0.01, f"{task}: never lifted while held"
    # a pinch of a tool on the table is a grasp but not held: in the episode itself, or pressed down after the
    # expert's first grasp
    pinched = [r for r in rows if r[0] and r[2]] or [r for r in _pinch_pressed_onto_the_table(task) if r[0] and r[2]]
    assert pinched, f"{task}: no grasp of the tool on the table to check"
    assert not any(held for _, held, _, _ in pinched)
