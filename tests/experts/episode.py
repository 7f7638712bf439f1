"""One checked expert episode, shared by the expert tests."""

from __future__ import annotations

import numpy as np

from dexcraft_pb.experts import expert_for
from dexcraft_pb.registration import make


def run_checked_episode(task: str, seed: int) -> dict[str, object]:
    """One expert episode; asserts at every step that nothing is constrained and actions stay in bounds.

    Returns whether the grasp stage was reached, the most fingers in contact, the last ``info``, the tool's
    joint position when it first reached the goal (None if never) and the task's joint threshold.
    """
    with make(task) as env:
        expert = expert_for(task)(env)
        obs, info = env.reset(seed=seed)
        expert.reset()
        max_fingers, grasped, joint_at_first_align = 0, False, None
        while True:
            action = expert.act(obs, info)
            assert np.all(np.abs(action) <= env.robot.bounds + 1e-9)
            obs, _, terminated, truncated, info = env.step(action)
            assert env.client.getNumConstraints() == 0  # the tool is held by contact and friction only
            max_fingers = max(max_fingers, info["n_fingers_in_contact"])
            grasped |= info["stage"] >= 1
            if info["align"] and joint_at_first_align is None:
                joint_at_first_align = info["joint_position"]
            if terminated or truncated:
                return {"grasped": grasped, "max_fingers": max_fingers, "info": info,
                        "joint_at_first_align": joint_at_first_align, "threshold": env.spec.threshold}
