"""MimicGen augmentation with worker processes and named schemes: the same folder for any worker count (and the
same trajectories the single-process code wrote before workers existed), the scheme recorded and kept on resume."""

from __future__ import annotations

import hashlib
import io
import json
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import asdict
from pathlib import Path

import pytest

from dexcraft_pb.demos.collect import collect_expert_demos
from dexcraft_pb.demos.dataset import read_meta
from dexcraft_pb.demos.mimicgen import augment
from dexcraft_pb.demos.mimicgen_config import PAPER_CONFIG, PORT_CONFIG, MimicGenConfig, scheme_of
from learning.cli.main import main

# sha256 over each trajectory folder's files (names and contents), as the single-process code wrote them before
# --workers existed: 2 expert pliers sources (seed 0, point clouds), generated from seed 10000.
PORT_TRAJECTORIES = ("9fd95c6392306fea5a035f4a6682b96520b95ccdde75efafa869f75728506889",  # seed 10000
                     "87e9b06b0cad0b9b3a67302d4e063c51a34d9ef35c44a76f62417c19d05c57b0",  # seed 10001
                     "94d6fa80ffd1720053d4ea1c937e6a6798a972c1c06dc3576d2a8064f6c48592")  # seed 10002
PAPER_FIRST = "12e23a645d61135c6fa3791101b80e43dc26dff0c556de2876782885997885fd"  # seed 10002 (10000, 10001 fail)
# What a run spends, not what it made: the CPU seconds and which attempts ran without point clouds.
COST_FIELDS = ("generation_cpu_s", "attempt_modes")


def _tree_hash(root: Path) -> str:
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(hashlib.sha256(path.read_bytes()).digest())
    return h.hexdigest()


def _files(root: Path) -> dict[str, str]:
    """sha256 of every file but the folder's meta.json."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.relative_to(root).as_posix() != "meta.json"}


def _meta_without_costs(root: Path) -> dict:
    return {k: v for k, v in read_meta(root).items() if k not in COST_FIELDS}


@pytest.fixture(scope="module")
def sources(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("mimicgen") / "sources"
    collect_expert_demos("pliers", 2, root, seed=0, obs_mode="pointcloud", progress=False)
    return root


def test_two_workers_write_the_folder_one_worker_writes(sources: Path, tmp_path: Path):
    one, two = tmp_path / "one", tmp_path / "two"
    a = augment("pliers", sources, 3, one, progress=False, workers=1)
    b = augment("pliers", sources, 3, two, progress=False, workers=2)
    assert a["num_trajectories"] == b["num_trajectories"] == 3 and b["workers"] == 2
    assert _files(one) == _files(two)  # every trajectory file, byte for byte
    meta_one, meta_two = _meta_without_costs(one), _meta_without_costs(two)
    assert meta_one == meta_two
    assert meta_one["attempted_seeds"] == [10000, 10001, 10002] and meta_one["seeds"] == [10000, 10001, 10002]
    assert not list(two.glob(".tmp-*"))  # the attempts the stopped workers had in flight left nothing
    # ... and what the single-process code wrote before there were workers.
    assert tuple(_tree_hash(one / f"traj_{i:06d}") for i in range(3)) == PORT_TRAJECTORIES
    assert meta_one["mimicgen_scheme"] == "port" and meta_one["mimicgen_config"] == json.loads(
        json.dumps(asdict(PORT_CONFIG)))


def _cli(args: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        rc = main(args)
    return rc, out.getvalue(), err.getvalue()


def test_paper_scheme_from_the_cli_is_recorded_and_kept_on_resume(sources: Path, tmp_path: Path):
    out = tmp_path / "paper"
    base = ["demos", "augment", "--task", "pliers", "--sources", str(sources), "--out", str(out), "--json"]
    rc, stdout, _ = _cli([*base, "--num", "1", "--scheme", "paper", "--workers", "2"])
    assert rc == 0
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["scheme"] == "paper" and summary["attempted"] == 3 and summary["num_trajectories"] == 1
    meta = read_meta(out)
    assert meta["mimicgen_scheme"] == "paper"
    assert meta["mimicgen_config"] == json.loads(json.dumps(asdict(PAPER_CONFIG)))
    assert meta["attempted_seeds"] == [10000, 10001, 10002] and meta["failure_reasons"] == {"not_aligned": 2}
    assert _tree_hash(out / "traj_000000") == PAPER_FIRST  # two failed attempts ran in the workers before it
    before = (out / "meta.json").read_bytes()
    rc, _, stderr = _cli([*base, "--num", "2"])  # the default scheme, port
    lines = stderr.strip().splitlines()
    assert rc == 2 and len(lines) == 1, stderr
    assert "was made with --scheme paper, not --scheme port" in lines[0]
    assert (out / "meta.json").read_bytes() == before and not (out / "traj_000001").exists()


def test_scheme_names_ignore_the_interpolation_steps():
    assert scheme_of(MimicGenConfig(interpolation_steps=7)) == "port"
    assert scheme_of({**asdict(PAPER_CONFIG), "interpolation_steps": 3}) == "paper"
    assert scheme_of(MimicGenConfig(lift=False)) == "custom"


def test_help_names_both_schemes_and_the_workers():
    buffer = io.StringIO()
    with redirect_stdout(buffer), pytest.raises(SystemExit) as done:
        main(["demos", "augment", "--help"])
    rc, stdout = done.value.code, buffer.getvalue()
    assert rc == 0
    text = " ".join(stdout.split())
    assert "--scheme {port,paper}" in text and "plain MimicGen scheme" in text and "--workers" in text


def test_ray_actors_write_the_folder_one_worker_writes(sources: Path, tmp_path: Path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        summary = augment("pliers", sources, 3, tmp_path / "ray", progress=False, workers=2, ray_address="auto")
    finally:
        ray.shutdown()
    assert summary["num_trajectories"] == 3
    assert tuple(_tree_hash(tmp_path / "ray" / f"traj_{i:06d}") for i in range(3)) == PORT_TRAJECTORIES
