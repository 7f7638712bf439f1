"""G2D-Pretrain generation: storage, determinism, kill -9 and resume, stats, and clear errors for bad input.

The grasps are the hand-built power grasps of ``test_trajectories`` stored as Dexonomy files, so nothing here
depends on the grasp synthesizer (only the ``slow`` synthesizer test does).
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest
import torch

from dexcraft_pb.demos.dataset import STEP_KEYS, DemoDataset
from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.keys import PretrainStage
from dexcraft_pb.pretrain.generator import GenerateConfig, generate
from dexcraft_pb.pretrain.reader import PretrainDataset
from learning.cli.main import main
from learning.data.keys import POLICY_STATE_KEYS
from learning.data.windows import DemoWindows, state_vector
from tests.pretrain.test_trajectories import write_scripted_dexonomy

SEED = 0
SHARD = 3  # small shards, so four trajectories span two of them


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("scripted_dexonomy")
    write_scripted_dexonomy(root, 8, seed=0)
    return root


def _generate(source: Path, out: Path, num: int, workers: int = 1, **kw: object) -> dict:
    config = GenerateConfig(source="dexonomy", source_path=source, num=num, out=out, workers=workers, seed=SEED,
                            shard_size=SHARD, **kw)
    return generate(config, progress=False)


@pytest.fixture(scope="module")
def generated(source: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("g2d") / "data"
    summary = _generate(source, out, 4)
    assert summary["num_trajectories"] == 4
    return out


def _traj_dirs(root: Path) -> list[Path]:
    return sorted(root.glob("shard_*/traj_*"))


def _same_tree(a: Path, b: Path) -> None:
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert files_a == files_b
    for rel in files_a:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel


def _attempts(root: Path) -> list[dict]:
    return [json.loads(line) for line in (root / "attempts.jsonl").read_text().splitlines()]


def test_four_trajectories_in_demo_format(generated: Path):
    attempts = _attempts(generated)
    assert [row["attempt"] for row in attempts] == list(range(len(attempts)))
    assert sum(row["accepted"] for row in attempts) == 4
    dirs = _traj_dirs(generated)
    assert [d.parent.name for d in dirs] == ["shard_00000"] * 3 + ["shard_00001"]
    episodes = []
    for shard in sorted(generated.glob("shard_*")):
        demos = DemoDataset(shard)  # every shard is an ordinary demo dataset
        assert demos.meta["hand"] == "shadow"
        for td in demos:
            assert set(STEP_KEYS) <= set(td.keys())
            assert td["action"].shape[1:] == (28,) and td["qpos"].shape[1:] == (28,)
            assert td["hand_kp"].shape[1:] == (16, 3) and td["goal_hand_kp"].shape[1:] == (16, 3)
            episodes.append(int(td["episode"][0]))
    assert episodes == [0, 1, 2, 3]
    meta = json.loads((generated / "pretrain.json").read_text())
    assert meta["num_trajectories"] == 4 and meta["shards"] == ["shard_00000", "shard_00001"]
    # The folder documents its stage ids by the enum they come from.
    assert all(f"{stage:d} {stage.name}" in meta["keys"]["stage"] for stage in PretrainStage)


def test_shards_feed_the_training_windows(generated: Path):
    """The learning side's window sampler reads a shard as it reads demos: 28-D Shadow states and actions."""
    windows = DemoWindows(DemoDataset(generated / "shard_00000"), n_obs=2, horizon=16, batch_size=4,
                          obs_keys=("hand_kp", *POLICY_STATE_KEYS))
    batch = windows.sample()
    assert batch["action"].shape == (4, 16, 28)
    assert batch["obs", "qpos"].shape == (4, 2, 28) and batch["goal_hand_kp"].shape == (4, 16, 3)
    assert state_vector(batch["obs"]).shape == (4, 2, 28 * 3 + 7)
    assert torch.isfinite(batch["action"]).all()


def test_pointclouds_are_regenerated_at_load(generated: Path):
    dataset = PretrainDataset(generated)
    try:
        td = dataset.trajectory(0, frames=slice(0, 2))
        assert td["pointcloud"].shape == (2, 1024, 3) and td["point_labels"].shape == (2, 1024, 2)
        labels = td["point_labels"].numpy()
        assert labels[..., 0].sum() > 50 and labels[..., 1].sum() > 50  # object and hand both seen
    finally:
        dataset.close()


def test_same_seed_same_bytes(generated: Path, source: Path, tmp_path: Path):
    """A second run with the seed gives bitwise the same trajectories and log (a prefix, for fewer wanted)."""
    out = tmp_path / "again"
    _generate(source, out, 2)
    for a, b in zip(_traj_dirs(generated)[:2], _traj_dirs(out), strict=True):
        _same_tree(a, b)
    assert _attempts(out) == _attempts(generated)[: len(_attempts(out))]


@pytest.mark.slow
def test_same_bytes_with_two_workers(generated: Path, source: Path, tmp_path: Path):
    out = tmp_path / "workers"
    _generate(source, out, 4, workers=2)
    for name in ("shard_00000", "shard_00001", "objects"):
        _same_tree(generated / name, out / name)
    assert (out / "attempts.jsonl").read_bytes() == (generated / "attempts.jsonl").read_bytes()
    assert (out / "pretrain.json").read_bytes() == (generated / "pretrain.json").read_bytes()


def test_kill_9_then_rerun_gives_exactly_n(generated: Path, source: Path, tmp_path: Path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "learning.cli.main", "pretrain-data", "generate", "--source", "dexonomy",
           str(source), "--num", "3", "--out", str(out), "--seed", str(SEED), "--shard-size", str(SHARD), "--json"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not list(out.glob("shard_*/traj_*")) and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        assert proc.poll() is None, "the generation finished before it could be killed"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.strip().splitlines()[-1])["num_trajectories"] == 3
    dirs = _traj_dirs(out)
    assert len(dirs) == 3 and not list(out.rglob(".tmp-*"))
    for a, b in zip(_traj_dirs(generated)[:3], dirs, strict=True):
        _same_tree(a, b)  # nothing lost, duplicated or truncated: the very trajectories of an unbroken run
    attempts = _attempts(out)
    assert [row["attempt"] for row in attempts] == list(range(len(attempts)))
    assert attempts == _attempts(generated)[: len(attempts)]
    assert len(PretrainDataset(out, pointcloud=False)) == 3


def test_stats_json(generated: Path, tmp_path: Path):
    stdout = io.StringIO()
    with redirect_stdout(stdout):
        rc = main(["pretrain-data", "stats", str(generated), "--json", "--figures", str(tmp_path / "fig"),
                   "--cloud-trajectories", "2"])
    assert rc == 0
    summary = json.loads(stdout.getvalue().strip().splitlines()[-1])
    for key in ("num_trajectories", "acceptance_rate", "bytes_per_trajectory", "grasp_type_counts",
                "allocated_bytes_per_trajectory", "rejection_reasons", "per_type", "workspace",
                "pointcloud_stats", "trajectories_per_core_hour"):
        assert key in summary, key
    assert summary["num_trajectories"] == 4 and summary["grasp_type_counts"]["1_Large_Diameter"] == 4
    assert len(summary["grasp_type_counts"]) >= 31 and 0 < summary["acceptance_rate"] <= 1
    assert 0 < summary["bytes_per_trajectory"] <= 100_000
    for path in summary["figures"].values():
        assert Path(path).stat().st_size > 1000
    with redirect_stdout(io.StringIO()):  # the alias, and the table
        assert main(["pretrain-data", "inspect", str(generated), "--no-figures", "--cloud-trajectories", "1"]) == 0


def _cli_error(args: list[str]) -> str:
    stderr = io.StringIO()
    with redirect_stderr(stderr), redirect_stdout(io.StringIO()):
        assert main(args) == 2
    lines = stderr.getvalue().strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dexcraft: error:")
    return lines[0]


def test_bad_input_is_one_clear_line(tmp_path: Path, source: Path, generated: Path):
    out = tmp_path / "never"
    assert "unknown grasp source" in _cli_error(["pretrain-data", "generate", "--source", "nope", "--num", "2",
                                                 "--out", str(out)])
    assert "no such Dexonomy folder" in _cli_error(["pretrain-data", "generate", "--source", "dexonomy",
                                                    str(tmp_path / "missing"), "--num", "2", "--out", str(out)])
    assert "needs exactly one path" in _cli_error(["pretrain-data", "generate", "--source", "dexonomy", "--num",
                                                   "2", "--out", str(out)])
    assert "ray" in _cli_error(["pretrain-data", "generate", "--source", "dexonomy", str(source), "--num", "2",
                                "--out", str(out), "--ray", "auto"])
    assert not out.exists()  # no partial output
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "holds no Dexonomy grasp files" in _cli_error(["pretrain-data", "generate", "--source", "dexonomy",
                                                          str(empty), "--num", "2", "--out", str(out)])
    assert "other settings (seed)" in _cli_error(["pretrain-data", "generate", "--source", "dexonomy", str(source),
                                                  "--num", "4", "--out", str(generated), "--seed", "5",
                                                  "--shard-size", str(SHARD)])
    assert "not a G2D-Pretrain folder" in _cli_error(["pretrain-data", "stats", str(empty), "--no-figures"])
    assert "no such dataset folder" in _cli_error(["pretrain-data", "stats", str(tmp_path / "x"), "--json"])


def test_rerun_of_a_finished_folder_adds_nothing(generated: Path, source: Path):
    before = [p.stat().st_mtime_ns for p in _traj_dirs(generated)]
    summary = _generate(source, generated, 4)
    assert summary["num_trajectories"] == 4 and summary["this_run"]["attempts"] == 0
    assert [p.stat().st_mtime_ns for p in _traj_dirs(generated)] == before


def test_approach_only_ends_at_the_grasp(source: Path, tmp_path: Path):
    out = tmp_path / "approach"
    _generate(source, out, 1, approach_only=True)
    td = PretrainDataset(out, pointcloud=False).stored(0)
    stage = td["stage"].numpy()
    assert set(np.unique(stage)) == {PretrainStage.APPROACH, PretrainStage.CLOSE}  # no LIFT
    assert bool(td["grasp"][-1])  # fingers on the object, which was not lifted
    assert float(td["tool_pose"][0, 2] - td["tool_pose"][-1, 2]) < 0.04  # not knocked off its pedestal


@pytest.mark.slow
def test_synthesizer_source(tmp_path: Path):
    summary = generate(GenerateConfig(source="synth", num=1, out=tmp_path / "synth", seed=1, synth_group=4,
                                      max_attempts=40), progress=False)
    assert summary["num_trajectories"] == 1


def test_generate_rejects_bad_config(tmp_path: Path):
    with pytest.raises(DexcraftError, match="takes no path"):
        generate(GenerateConfig(source="synth", source_path=tmp_path, num=1, out=tmp_path / "o"), progress=False)
    with pytest.raises(DexcraftError, match="at least 1"):
        generate(GenerateConfig(source="synth", num=0, out=tmp_path / "o"), progress=False)
    assert not (tmp_path / "o").exists()


def test_same_bytes_through_ray(generated: Path, source: Path, tmp_path: Path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        out = tmp_path / "ray"
        _generate(source, out, 4, workers=2, ray_address="auto")
    finally:
        ray.shutdown()
    for name in ("shard_00000", "shard_00001", "objects"):
        _same_tree(generated / name, out / name)
    assert (out / "attempts.jsonl").read_bytes() == (generated / "attempts.jsonl").read_bytes()
