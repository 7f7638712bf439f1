from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from learning.eval.rollout import ExpertPolicy, ZeroPolicy, evaluate, wilson_interval


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-3) and hi == pytest.approx(0.5962, abs=1e-3)
    lo, hi = wilson_interval(0, 20)
    assert lo == 0.0 and hi == pytest.approx(0.1611, abs=1e-3)
    assert wilson_interval(10, 10)[1] == pytest.approx(1.0)


def test_eval_info_layout_and_worker_independence(tmp_path):
    one = evaluate("pen", ZeroPolicy, episodes=3, seed=5, workers=1, out_dir=tmp_path / "a", n_videos=1,
                   meta={"policy": "zero"}, max_episode_steps=30)
    two = evaluate("pen", ZeroPolicy, episodes=3, seed=5, workers=2, out_dir=tmp_path / "b", n_videos=0,
                   max_episode_steps=30)
    saved = json.loads((tmp_path / "a" / "eval_info.json").read_text())
    assert saved["aggregated"]["pc_success"] == 0.0 and saved["policy"] == "zero"
    assert set(saved["aggregated"]["stage_rates"]) == {"grasp", "held", "align", "trigger"}
    assert len(saved["aggregated"]["ci95"]) == 2 and len(saved["per_episode"]) == 3
    assert saved["per_episode"][0]["seed"] == 5 and saved["per_episode"][0]["fail_reason"] == "no_grasp"
    assert saved["per_episode"][0]["closest_position_error"] is None  # never grasped: no miss distance
    assert saved["aggregated"]["median_closest_position_error"] is None
    assert len(saved["video_paths"]) == 1 and (tmp_path / "a" / "videos" / "eval_episode_5.gif").is_file()
    strip = lambda info: [{k: v for k, v in r.items() if k != "video"} for r in info["per_episode"]]  # noqa: E731
    assert strip(one) == strip(two)  # the number of workers does not change the result


def test_closest_approach_of_a_successful_episode_is_inside_the_align_tolerance():
    from dexcraft_pb.registration import make

    info = evaluate("dispenser", ExpertPolicy, episodes=1, seed=0, n_videos=0)
    episode = info["per_episode"][0]
    assert episode["success"]
    with make("dispenser") as env:
        tolerance = env.thresholds
    assert 0.0 <= episode["closest_position_error"] <= tolerance.position
    assert 0.0 <= episode["closest_rotation_error_deg"] <= tolerance.rotation_deg
    assert info["aggregated"]["median_closest_position_error"] == episode["closest_position_error"]


def _state(pid: int) -> str | None:
    """The process state letter, or None when the process is gone (a zombie counts as gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except FileNotFoundError:
        return None
    return None if fields[0] in "ZX" else fields[0]


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")
def test_pool_workers_end_when_the_evaluator_is_killed():
    script = (
        "import multiprocessing as mp, os, time\n"
        "from learning.eval.rollout import exit_with_parent\n"
        "if __name__ == '__main__':\n"
        "    pool = mp.get_context('spawn').Pool(2, initializer=exit_with_parent, initargs=(os.getpid(), 0.1))\n"
        "    pool.map_async(time.sleep, [60, 60])\n"
        "    time.sleep(2)\n"
        "    print(' '.join(str(p.pid) for p in pool._pool), flush=True)\n"
        "    time.sleep(60)\n")
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        workers = [int(p) for p in parent.stdout.readline().split()]
        assert len(workers) == 2 and all(_state(p) for p in workers)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 10
        while any(_state(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_state(p) for p in workers)
    finally:
        parent.kill()
