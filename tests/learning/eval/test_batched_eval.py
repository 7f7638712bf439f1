"""Batched evaluation: several environments per worker planned in one policy call, and per-episode resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from learning.eval.rollout import JOURNAL_NAME, evaluate, run_policy_episode
from learning.policies.hp_scratch.model import HierarchicalFactory
from learning.train.run import train_level
from tests.learning.random_demos import record_random_demos

TIMING = {"eval_s", "eval_ep_s", "resumed_episodes"}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("batched")
    demos = record_random_demos(root / "demos", "lighter", episodes=2, steps=20)
    for level in ("high", "low"):
        train_level("lighter", demos, root / "run" / level, level, steps=2, batch_size=4, progress=False)
    return root / "run"


def _episodes(info):
    return [{k: v for k, v in r.items() if k != "episode_ix"} for r in info["per_episode"]]


def test_a_batch_of_episodes_equals_each_episode_alone_at_the_same_batch_shape(run):
    factory = HierarchicalFactory(str(run), "lighter")
    kwargs = {"obs_mode": "pointcloud", "max_episode_steps": 14, "batch_envs": 3}
    together = evaluate("lighter", factory, 4, seed=500, **kwargs)  # 3 slots: the 4th starts as one frees up
    alone = [evaluate("lighter", factory, 1, seed=500 + i, **kwargs)["per_episode"][0] for i in range(4)]
    assert _episodes(together) == [{k: v for k, v in r.items() if k != "episode_ix"} for r in alone]
    two_workers = evaluate("lighter", factory, 4, seed=500, workers=2, **kwargs)
    assert _episodes(two_workers) == _episodes(together)
    assert len({r["sum_reward"] for r in _episodes(together)}) == 4  # four different episodes, not one copied


def test_one_environment_per_worker_is_the_one_by_one_episode_loop(run):
    from dexcraft_pb.registration import make

    factory = HierarchicalFactory(str(run), "lighter")
    info = evaluate("lighter", factory, 2, seed=700, obs_mode="pointcloud", max_episode_steps=10, batch_envs=1)
    with make("lighter", obs_mode="pointcloud", max_episode_steps=10) as env:
        policy = factory(env)
        looped = [run_policy_episode(env, policy, seed) for seed in (700, 701)]
    assert _episodes(info) == looped


def test_batched_actions_equal_each_episodes_own_actions_step_by_step(run):
    """Per-step actions of three episodes planned together equal those of each planned on its own."""
    from dexcraft_pb.registration import make

    policy = HierarchicalFactory(str(run), "lighter")(None)
    with make("lighter", obs_mode="pointcloud", max_episode_steps=12) as env:
        observations = []
        obs, _ = env.reset(seed=3)
        for _ in range(12):  # one recorded observation stream, replayed to every episode
            observations.append(obs)
            obs, *_ = env.step(np.zeros(22))
    seeds = (10, 11, 12)
    states = [policy.new_episode(s) for s in seeds]
    batched = [policy.act_batch(states, [o] * 3, [None] * 3, rows=3) for o in observations]
    for column, seed in enumerate(seeds):
        state = policy.new_episode(seed)
        own = [policy.act_batch([state], [o], [None], rows=3)[0] for o in observations]
        assert all(np.array_equal(a, b[column]) for a, b in zip(own, batched, strict=True))
    assert not np.array_equal(batched[0][0], batched[0][1])  # each episode draws its own noise


def test_the_journal_resumes_drops_a_torn_line_and_restarts_for_another_evaluation(run, tmp_path):
    factory = HierarchicalFactory(str(run), "lighter")
    kwargs = {"obs_mode": "pointcloud", "max_episode_steps": 8, "batch_envs": 2, "n_videos": 0}
    full = evaluate("lighter", factory, 3, seed=900, out_dir=tmp_path / "full", **kwargs)
    journal = (tmp_path / "full" / JOURNAL_NAME).read_text().splitlines()
    assert len(journal) == 4 and "identity" in json.loads(journal[0])
    # a kill after two episodes, the third one's line half written
    part = tmp_path / "part"
    part.mkdir()
    (part / JOURNAL_NAME).write_text("\n".join(journal[:3]) + "\n" + journal[3][: len(journal[3]) // 2])
    resumed = evaluate("lighter", factory, 3, seed=900, out_dir=part, **kwargs)
    assert resumed["aggregated"]["resumed_episodes"] == 2
    assert _episodes(resumed) == _episodes(full)
    strip = lambda agg: {k: v for k, v in agg.items() if k not in TIMING}  # noqa: E731
    assert strip(resumed["aggregated"]) == strip(full["aggregated"])
    # another evaluation in the same folder (other episode length) starts over rather than mixing results
    other = evaluate("lighter", factory, 3, seed=900, out_dir=part, **{**kwargs, "max_episode_steps": 6})
    assert other["aggregated"]["resumed_episodes"] == 0 and all(r["length"] <= 6 for r in other["per_episode"])


def _journal_lines(path: Path) -> int:
    return len(path.read_text().splitlines()) if path.is_file() else 0


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs kill -9")
def test_eval_killed_and_rerun_gives_the_uninterrupted_eval_info(run, tmp_path):
    cli = [sys.executable, "-m", "learning.cli.main", "eval", "--run", str(run), "--task", "lighter",
           "--episodes", "4", "--seed", "1000", "--max-steps", "30", "--batch-envs", "1", "--videos", "0", "--json"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    subprocess.run([*cli, "--out", str(tmp_path / "whole")], check=True, capture_output=True, env=env)
    killed = tmp_path / "killed"
    process = subprocess.Popen([*cli, "--out", str(killed)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               env=env)
    deadline = time.monotonic() + 300
    while _journal_lines(killed / JOURNAL_NAME) < 3 and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.05)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    assert not (killed / "eval_info.json").exists()  # killed after two episodes: no eval_info yet
    subprocess.run([*cli, "--out", str(killed)], check=True, capture_output=True, env=env)
    whole = json.loads((tmp_path / "whole" / "eval_info.json").read_text())
    again = json.loads((killed / "eval_info.json").read_text())
    assert again["aggregated"]["resumed_episodes"] >= 2
    assert _episodes(again) == _episodes(whole)
    assert {k: v for k, v in again["aggregated"].items() if k not in TIMING} == \
        {k: v for k, v in whole["aggregated"].items() if k not in TIMING}
