"""Evaluation through Ray (``dexcraft eval --ray``): the same episodes as the local workers, with the run's levels
sent through the object store rather than read from the run folder."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from learning.cli.main import main
from learning.eval.ray_eval import ShippedRun, _chunk_task, pack_folders
from learning.eval.rollout import JOURNAL_NAME, episode_stream
from learning.policies.registry import ActOptions
from learning.train.run import train_level
from tests.learning.random_demos import record_random_demos

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("ray_eval")
    demos = record_random_demos(root / "demos", "lighter", episodes=2, steps=20)
    for level in ("high", "low"):
        train_level("lighter", demos, root / "run" / level, level, steps=2, batch_size=4, progress=False)
    return root / "run"


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def _eval(run: Path, out: Path, *extra: str) -> dict:
    assert main(["eval", "--method", "hp_scratch", "--run", str(run), "--task", "lighter", "--episodes", "3",
                 "--seed", "500", "--max-steps", "14", "--batch-envs", "2", "--workers", "2", "--videos", "1",
                 "--out", str(out), "--json", *extra]) == 0
    return json.loads((out / "eval_info.json").read_text())


def _without_video(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "video"} for r in records]


def test_eval_through_ray_equals_the_local_eval(run, local_ray, tmp_path):
    local = _eval(run, tmp_path / "local")
    remote = _eval(run, tmp_path / "ray", "--ray", "auto")
    assert _without_video(remote["per_episode"]) == _without_video(local["per_episode"])
    assert len({r["sum_reward"] for r in local["per_episode"]}) == 3
    assert {k: v for k, v in remote.items() if k not in ("aggregated", "per_episode", "video_paths")} == \
        {k: v for k, v in local.items() if k not in ("aggregated", "per_episode", "video_paths")}
    # the GIF came back as bytes, under the local name in this evaluation's own folder
    (video,) = remote["video_paths"]
    assert video == str(tmp_path / "ray" / "videos" / "eval_episode_500.gif")
    assert Path(video).read_bytes() == Path(local["video_paths"][0]).read_bytes()
    # the journal holds every episode, so a rerun resumes instead of rerunning
    journal = (tmp_path / "ray" / JOURNAL_NAME).read_text().splitlines()
    assert len(journal) == 4
    again = _eval(run, tmp_path / "ray", "--ray", "auto")
    assert again["aggregated"]["resumed_episodes"] == 3 and again["per_episode"] == remote["per_episode"]


def test_a_chunk_task_needs_only_the_shipment(run, tmp_path):
    """The task's own code, in this process: the run folder is gone once packed, and the episodes are the same."""
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    shipped = ShippedRun("hp_scratch", str(copy), "lighter", ActOptions(seed=1))
    assert set(shipped.folders()) == {"run/high", "run/low"}
    data = pack_folders(shipped.folders())
    env = {"obs_mode": "pointcloud", "max_episode_steps": 10}
    expected = list(episode_stream("lighter", shipped, [900, 901], None, set(), env, 2))
    shutil.rmtree(copy)
    assert list(_chunk_task("lighter", shipped, data, [900, 901], False, set(), env, 2)) == expected
