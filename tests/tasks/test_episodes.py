"""The shared episode loop: recorder hooks, reached stages and failure reasons, and the expert runner on it."""

from __future__ import annotations

import numpy as np

from dexcraft_pb.episodes import (
    SHORTFALL,
    ClosestApproach,
    Episode,
    FrameRecorder,
    FunctionAgent,
    Recorder,
    furthest_stage,
    reached_now,
    run_episode,
)
from dexcraft_pb.keys import STAGE_NAMES, STAGE_RATE_NAMES
from dexcraft_pb.registration import make


class HookLog(Recorder):
    def __init__(self) -> None:
        self.calls: list[tuple[str, int]] = []

    def on_reset(self, env, obs, info):
        self.calls.append(("reset", env.elapsed_steps))

    def before_step(self, env, obs, action):
        self.calls.append(("before", env.elapsed_steps))

    def on_step(self, env, step):
        assert step.info["elapsed_steps"] == env.elapsed_steps
        self.calls.append(("step", env.elapsed_steps))

    def on_end(self, env, outcome):
        self.calls.append(("end", outcome.length))


def test_an_idle_episode_runs_its_recorders_in_order_and_fails_for_want_of_a_grasp():
    log, frames, closest = HookLog(), FrameRecorder(every=2, first=True, last=True), ClosestApproach()
    with make("pen", max_episode_steps=5) as env:
        outcome = run_episode(env, FunctionAgent(lambda obs, info: np.zeros(22)), 3, [log, frames, closest])
    steps = [call for t in range(5) for call in (("before", t), ("step", t + 1))]
    assert log.calls == [("reset", 0), *steps, ("end", 5)]
    assert outcome.seed == 3 and outcome.length == len(outcome.rewards) == 5 and not outcome.success
    assert outcome.stages == dict.fromkeys(STAGE_RATE_NAMES, False) and outcome.furthest_stage == "none"
    assert outcome.fail_reason == "no_grasp" and outcome.info["elapsed_steps"] == 5
    assert len(frames.frames) == 1 + 2 + 1 and frames.frames[0].shape == (240, 320, 3)
    assert closest.errors() == (None, None)


def test_a_stopped_episode_keeps_what_it_reached():
    with make("lighter") as env:
        episode = Episode(env, 0)
        assert episode.length == 0 and not episode.done
        assert not episode.step(np.zeros(22))
        outcome = episode.finish()
    assert outcome.length == 1 and outcome.fail_reason == "no_grasp" and outcome.info is episode.info


def test_reached_stages_and_shortfalls():
    info = {"grasp": True, "held": False, "align": True, "success": False}
    assert reached_now(info) == {"grasp": True, "held": False, "align": True, "trigger": False}
    assert reached_now({**info, "grasp": False}) == dict.fromkeys(STAGE_RATE_NAMES, False)  # aligned, not grasped
    assert furthest_stage({"grasp": True, "align": True, "trigger": False}) == "align"
    assert furthest_stage(dict.fromkeys(STAGE_NAMES, False)) == "none"
    assert [SHORTFALL[s] for s in ("none", "grasp", "align")] == ["no_grasp", "not_aligned", "not_triggered"]


def _reference_expert_episode(env, expert, seed):
    """The expert loop as it was written out before the shared runner, to check the runner against."""
    obs, info = env.reset(seed=seed)
    expert.reset()
    reached = {"grasp": False, "held": False, "align": False, "trigger": False}
    steps, closest = 0, np.inf
    while True:
        obs, _, terminated, truncated, info = env.step(expert.act(obs, info))
        steps += 1
        reached["grasp"] |= info["grasp"]
        reached["held"] |= info["held"]
        reached["align"] |= info["grasp"] and info["align"]
        reached["trigger"] |= info["success"]
        if info["grasp"]:
            closest = min(closest, info["position_error"])
        if terminated or truncated:
            return {"success": info["success"], "length": steps, "stages": reached, "closest": closest}


def test_the_expert_runner_matches_the_written_out_loop():
    from dexcraft_pb.experts import expert_for
    from dexcraft_pb.experts.runner import run_expert_episode

    with make("pliers") as env:
        expert = expert_for("pliers")(env)
        reference = _reference_expert_episode(env, expert, 1)
        closest = ClosestApproach()
        result = run_expert_episode(env, expert, 1, [closest])
    assert result["success"] and result["fail_reason"] == ""
    assert {k: result[k] for k in ("success", "length", "stages")} == {k: reference[k] for k in
                                                                      ("success", "length", "stages")}
    assert closest.errors()[0] == reference["closest"]
