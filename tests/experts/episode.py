"""One checked expert episode, shared by the expert tests."""

from __future__ import annotations

import numpy as np

from dexcraft_pb.episodes import Recorder, run_episode
from dexcraft_pb.experts import expert_for
from dexcraft_pb.experts.runner import ExpertAgent
from dexcraft_pb.keys import Stage
from dexcraft_pb.registration import make


class _Checks(Recorder):
    """Asserts at every step that actions stay in bounds and nothing is constrained; keeps what the tests read."""

    def __init__(self) -> None:
        self.max_fingers, self.grasped, self.joint_at_first_align = 0, False, None

    def before_step(self, env, obs, action) -> None:
        assert np.all(np.abs(action) <= env.robot.bounds + 1e-9)

    def on_step(self, env, step) -> None:
        assert env.client.getNumConstraints() == 0  # the tool is held by contact and friction only
        info = step.info
        self.max_fingers = max(self.max_fingers, info["n_fingers_in_contact"])
        self.grasped |= info["stage"] >= Stage.ALIGN
        if info["align"] and self.joint_at_first_align is None:
            self.joint_at_first_align = info["joint_position"]


def run_checked_episode(task: str, seed: int) -> dict[str, object]:
    """One expert episode; asserts at every step that nothing is constrained and actions stay in bounds.

    Returns whether the grasp stage was reached, the most fingers in contact, the last ``info``, the tool's
    joint position when it first reached the goal (None if never) and the task's joint threshold.
    """
    with make(task) as env:
        checks = _Checks()
        outcome = run_episode(env, ExpertAgent(expert_for(task)(env)), seed, [checks])
        return {"grasped": checks.grasped, "max_fingers": checks.max_fingers, "info": outcome.info,
                "joint_at_first_align": checks.joint_at_first_align, "threshold": env.spec.threshold}
