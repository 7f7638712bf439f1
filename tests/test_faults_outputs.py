"""Faults on the output side: nothing lost, nothing duplicated, never a traceback.

Two writers into one folder (the second waits, then resumes: exactly ``--num`` items, no seed twice); a bad
output path for every command that writes (one ``dexcraft: error:`` line, exit status 2, the path unchanged);
a disk that fills up during a run (one line, the partial item gone, the dataset still readable, no SIGBUS);
file modes that follow the umask; resuming a collection with another seed.

Only names that exist in every version of the package are imported at the top, so the process-level tests also
run against an older checkout (``PYTHONPATH=<checkout>/src``).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dexcraft_pb.demos.dataset import DemoDataset, DemoWriter, Trajectory
from learning.cli.main import main

BANNER = "pybullet build time"
LOCK_FILE = ".dexcraft.lock"
CLI = [sys.executable, "-m", "learning.cli.main"]
ENOSPC = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


# ---- helpers


def error_lines(stderr: str) -> list[str]:
    """The lines of ``stderr`` that are not PyBullet's build banner (another part of the program prints it)."""
    return [line for line in stderr.splitlines() if line.strip() and not line.startswith(BANNER)]


def snapshot(path: Path) -> dict[str, tuple[bytes | None, int]] | None:
    """Every file and folder under ``path`` (or ``path`` itself, a file) with its bytes and mode; None: missing."""
    if not os.path.lexists(path):
        return None
    if not path.is_dir():
        return {".": (path.read_bytes(), path.stat().st_mode)}
    found: dict[str, tuple[bytes | None, int]] = {".": (None, path.stat().st_mode)}
    for item in sorted(path.rglob("*")):
        found[str(item.relative_to(path))] = (item.read_bytes() if item.is_file() else None, item.stat().st_mode)
    return found


def synthetic_trajectory(seed: int, steps: int = 6, obs_mode: str = "state") -> Trajectory:
    """A trajectory with every key a demo holds, random values, no simulator."""
    from dexcraft_pb.keys import observation_keys

    rng = np.random.default_rng(seed)
    trajectory = Trajectory(seed=seed)
    pose = np.array([0, 0, 0, 0, 0, 0, 1], dtype=np.float32)
    for t in range(steps):
        obs = {key: rng.standard_normal(spec.shape).astype(spec.dtype)
               for key, spec in observation_keys(obs_mode).items()}
        info = {"grasp": t > 1, "align": t > 3, "trigger": False, "success": t == steps - 1,
                "stage": min(t // 2, 2), "joint_position": 0.0}
        trajectory.add(obs, rng.uniform(-0.05, 0.05, 22), info, pose, pose)
    return trajectory


def write_demos(root: Path, n: int, task: str = "pliers", source: str = "expert", obs_mode: str = "state",
                **meta: object) -> Path:
    """A dataset folder of ``n`` synthetic trajectories (seeds 0..n-1), with ``meta`` recorded."""
    writer = DemoWriter(root, {"task": task, "hand": "leap", "source": source, "obs_mode": obs_mode})
    for seed in range(n):
        writer.add(synthetic_trajectory(seed, obs_mode=obs_mode))
    if meta:
        writer.update_meta(**meta)
    del writer  # gives the folder up
    return root


def assert_one_error_line(stderr: str, *fragments: str) -> str:
    lines = error_lines(stderr)
    assert len(lines) == 1, stderr
    assert lines[0].startswith("dexcraft: error: "), lines[0]
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def assert_clean_dataset(root: Path, n: int) -> None:
    """``root`` is a readable dataset of ``n`` whole trajectories, with no temporary or lock file left."""
    dataset = DemoDataset(root)
    assert len(dataset) == n and len(dataset.meta["seeds"]) == n
    for index in range(n):
        dataset.trajectory(index)
    assert not list(root.glob(".tmp-*")) and not (root / LOCK_FILE).exists()


def mount_tmpfs(folder: Path, options: str) -> Path:
    """A fresh tmpfs at ``folder`` (we run as root in CI); skips the test where mounting is not allowed."""
    folder.mkdir(parents=True, exist_ok=True)
    try:
        proc = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)], capture_output=True,
                              text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as err:
        pytest.skip(f"cannot mount a tmpfs here ({err})")
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({proc.stderr.strip()})")
    return folder


@pytest.fixture
def tmpfs(tmp_path):
    """``tmpfs(options)``: mount a small tmpfs under tmp_path; unmounted after the test."""
    mounted: list[Path] = []

    def mount(options: str) -> Path:
        folder = mount_tmpfs(tmp_path / f"disk{len(mounted)}", options)
        mounted.append(folder)
        return folder

    yield mount
    for folder in mounted:
        subprocess.run(["umount", "-l", str(folder)], capture_output=True, timeout=30)


def fill_disk(folder: Path, leave: int = 0) -> None:
    """Fill the filesystem of ``folder`` up to about ``leave`` free bytes (to none with ``leave=0``)."""
    info = os.statvfs(folder)
    free = info.f_bavail * info.f_frsize - leave
    fd = os.open(folder / "filler", os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    try:
        with contextlib.suppress(OSError):
            os.posix_fallocate(fd, 0, max(free, 1))
        while not leave:  # whatever the allocation left, a write takes
            try:
                os.write(fd, b"\0" * 4096)
            except OSError:
                break
    finally:
        os.close(fd)


# ---- two writers, one folder


def test_two_collections_into_one_folder_keep_exactly_num_and_no_seed_twice(tmp_path):
    out = tmp_path / "sources"
    argv = [*CLI, "demos", "collect", "--task", "pliers", "--num", "2", "--source", "expert", "--obs", "state",
            "--out", str(out), "--seed", "0", "--json"]
    procs = [subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [proc.communicate(timeout=600) for proc in procs]
    for proc, (stdout, stderr) in zip(procs, results, strict=True):
        assert proc.returncode == 0, stderr[-2000:]
        summary = json.loads(stdout.strip().splitlines()[-1])
        assert summary["num_trajectories"] == 2 and summary["generation_success_rate"] <= 1.0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["seeds"] == [0, 1] and meta["attempted_seeds"] == [0, 1] and meta["num_trajectories"] == 2
    assert_clean_dataset(out, 2)
    # where the two overlapped, the second writer waited for the first (one notice line, not an error); whether they
    # overlap depends on the machine's load, so the waiting itself is tested against a lock holder below
    waited = [line for _, stderr in results for line in error_lines(stderr) if "waiting for it to finish" in line]
    assert len(waited) <= 1 and all("is being written by another process (pid" in line for line in waited)


def _holder(folder: Path, seconds: float) -> subprocess.Popen:
    """Another process that holds ``folder``'s writer lock for ``seconds``."""
    code = ("import sys, time\nfrom dexcraft_pb.io import FolderLock\nlock = FolderLock(sys.argv[1], wait=False)\n"
            "print('locked', flush=True)\ntime.sleep(float(sys.argv[2]))\n")
    proc = subprocess.Popen([sys.executable, "-c", code, str(folder), str(seconds)], stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "locked"
    return proc


def _toy_training():
    import torch

    from learning.optim import TrainConfig

    class Toy(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.w = torch.nn.Parameter(torch.zeros(3))

        def compute_loss(self, batch: torch.Tensor) -> torch.Tensor:
            return ((self.w - batch) ** 2).mean()

    config = TrainConfig(steps=2, batch_size=1, checkpoint_every=1, log_every=1, warmup_steps=0)
    return Toy(), (lambda: torch.ones(3)), config


def _write_into(writer: str, folder: Path):
    """A call that writes into ``folder`` the way ``writer`` does (its modules imported now, not in the call)."""
    from dexcraft_pb.demos.dataset import relabel_subgoals
    from dexcraft_pb.pretrain.storage import PretrainStore
    from learning.eval.rollout import ZeroPolicy, evaluate
    from learning.train.trainer import train

    if writer == "demo_writer":
        def run() -> None:
            with DemoWriter(folder, {"task": "pliers", "hand": "leap", "source": "expert", "obs_mode": "state"}) as w:
                w.add(synthetic_trajectory(0))
        return run
    if writer == "relabel":
        write_demos(folder, 1)
        return lambda: relabel_subgoals(folder, "closest-approach")
    if writer == "pretrain_store":
        return lambda: PretrainStore(folder, {"source": "synth", "shard_size": 4, "store_pointcloud": False}, 1).close()
    if writer == "train":
        model, batches, config = _toy_training()
        return lambda: train(model, batches, config, folder, progress=False)
    return lambda: evaluate("pliers", ZeroPolicy, 1, out_dir=folder, n_videos=0, max_episode_steps=2)


@pytest.mark.parametrize("writer", ["demo_writer", "relabel", "pretrain_store", "train", "eval"])
def test_every_dataset_writer_waits_for_the_folders_other_writer(tmp_path, capfd, writer):
    folder = tmp_path / "out"
    run = _write_into(writer, folder)
    folder.mkdir(exist_ok=True)
    holder = _holder(folder, 1.5)
    started = time.monotonic()
    run()
    assert time.monotonic() - started > 1.0  # it waited for the holder
    assert holder.wait(timeout=30) == 0
    assert f"is being written by another process (pid {holder.pid}); waiting" in capfd.readouterr().err
    assert not (folder / LOCK_FILE).exists()


# ---- a bad output path, for every command that writes

COMMANDS = {
    "collect": lambda out, src: ["demos", "collect", "--task", "pliers", "--num", "1", "--obs", "state", "--out", out],
    "augment": lambda out, src: ["demos", "augment", "--task", "pliers", "--sources", src, "--num", "1", "--out", out],
    "reobserve": lambda out, src: ["demos", "reobserve", src, "--out", out, "--obs", "state"],
    "relabel": lambda out, src: ["demos", "relabel", out, "--rule", "closest-approach"],
    "pretrain-data": lambda out, src: ["pretrain-data", "generate", "--source", "synth", "--num", "1", "--out", out],
    "train": lambda out, src: ["train", "low", "--task", "pliers", "--demos", src, "--out", out, "--steps", "1"],
    "expert": lambda out, src: ["expert", "--task", "pliers", "--episodes", "1", "--out", out],
    "eval": lambda out, src: ["eval", "--run", src, "--task", "pliers", "--episodes", "1", "--out", out],
    "quickstart": lambda out, src: ["quickstart", "--task", "pliers", "--fast", "--out", out],
}
FAULTS = {  # what the one error line says
    "file": "exists and is not a folder",
    "parent_file": "is not a folder",
    "read_only": "cannot write there (Read-only file system)",
    "proc": "cannot write there",
    "full": "too little free space",
}


def _bad_output(fault: str, tmp_path: Path, tmpfs) -> tuple[Path, Path]:
    """(the --out path, the path whose contents must not change) for ``fault``."""
    if fault == "file":
        (tmp_path / "taken").write_text("not a folder\n")
        return tmp_path / "taken", tmp_path / "taken"
    if fault == "parent_file":
        (tmp_path / "taken").write_text("not a folder\n")
        return tmp_path / "taken" / "out", tmp_path / "taken"
    if fault == "read_only":
        disk = tmpfs("size=1m,ro")
        return disk / "out", disk
    if fault == "proc":
        return Path("/proc/dexcraft-out"), Path("/proc/dexcraft-out")
    disk = tmpfs("size=1m")
    fill_disk(disk, leave=200_000)
    return disk / "out", disk


@pytest.mark.parametrize("fault", list(FAULTS))
@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_bad_output_path_is_one_line_and_exit_2_before_any_work(tmp_path, capsys, tmpfs, command, fault):
    sources = write_demos(tmp_path / "sources", 1)
    out, watched = _bad_output(fault, tmp_path, tmpfs)
    before = snapshot(watched)
    assert main(COMMANDS[command](str(out), str(sources))) == 2
    assert_one_error_line(capsys.readouterr().err, str(out), FAULTS[fault])
    assert snapshot(watched) == before


@pytest.mark.parametrize("command", ["collect", "eval"])
def test_a_bad_output_path_exits_2_with_one_stderr_line(tmp_path, command):
    (tmp_path / "taken").write_text("x")
    proc = subprocess.run([*CLI, *COMMANDS[command](str(tmp_path / "taken"), str(tmp_path / "run"))],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert_one_error_line(proc.stderr, "exists and is not a folder")
    assert (tmp_path / "taken").read_text() == "x"


def test_a_disk_without_room_for_one_point_cloud_trajectory_is_refused(tmp_path, tmpfs):
    disk = tmpfs("size=2m")  # a state trajectory fits, a point-cloud one (~2.8 MB at full length) does not
    proc = subprocess.run([*CLI, "demos", "collect", "--task", "pliers", "--num", "1", "--out", str(disk / "d")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert_one_error_line(proc.stderr, "too little free space")
    assert list(disk.iterdir()) == []


# ---- the disk fills up during a run


def test_collect_on_a_disk_that_fills_up_stops_with_one_line_and_a_readable_dataset(tmp_path, tmpfs):
    disk = tmpfs("size=2m")
    out = disk / "demos"
    proc = subprocess.Popen([*CLI, "demos", "collect", "--task", "pliers", "--num", "3", "--obs", "state",
                             "--out", str(out), "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while not (out / "traj_000000").exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    # The second trajectory (an episode of a few seconds later) finds 16 kB free: where its files were written
    # through memory maps, the mapping of a sparse file got pages the disk did not have, and SIGBUS killed it.
    fill_disk(disk, leave=16_384)
    _, stderr = proc.communicate(timeout=300)
    assert proc.returncode != -signal.SIGBUS and proc.returncode != 128 + signal.SIGBUS, "killed by SIGBUS"
    assert proc.returncode == 2, stderr[-2000:]
    assert_one_error_line(stderr, str(out), "No space left on device")
    (disk / "filler").unlink()
    kept = DemoDataset(out)
    assert len(kept) in (0, 1)  # the first, unless its meta.json update was what hit the full disk
    assert_clean_dataset(out, len(kept))


def test_an_injected_enospc_removes_the_partial_trajectory_and_the_rerun_resumes(tmp_path, capsys, monkeypatch):
    from dexcraft_pb.demos import dataset

    real_write = dataset.write_new_file
    folders: list[str] = []

    def write_until_the_second_trajectory(path, data):
        folder = Path(path).parent.name
        if folder not in folders:
            folders.append(folder)
        if len(folders) == 2 and len(list(Path(path).parent.glob("*.memmap"))) >= 3:
            Path(path).write_bytes(bytes(data)[:5])  # what a full disk leaves: part of a file
            raise ENOSPC
        real_write(path, data)

    monkeypatch.setattr(dataset, "write_new_file", write_until_the_second_trajectory)
    out = tmp_path / "demos"
    argv = ["demos", "collect", "--task", "pliers", "--num", "2", "--obs", "state", "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err  # the progress bar, then the error on a line of its own
    assert err.splitlines()[-1].startswith("dexcraft: error: ") and err.endswith("\n")
    assert_one_error_line("\n".join(line for line in err.splitlines() if not line.startswith("collect pliers")),
                          str(out), "cannot write trajectory 1 (No space left on device)",
                          "keeps its 1 complete trajectories")
    assert_clean_dataset(out, 1)
    monkeypatch.undo()
    assert main(argv) == 0  # room again: the rerun resumes at the next seed
    assert DemoDataset(out).meta["seeds"] == [0, 1]


def test_a_failed_meta_update_takes_the_new_trajectory_out_again(tmp_path, monkeypatch):
    from dexcraft_pb.demos import dataset
    from dexcraft_pb.io import OutputError

    root = write_demos(tmp_path / "d", 1)
    writer = DemoWriter(root, {"task": "pliers", "hand": "leap", "source": "expert", "obs_mode": "state"})

    def full(path, text):
        raise OutputError(f"{path}: cannot write (No space left on device)")

    monkeypatch.setattr(dataset, "write_atomic", full)
    with pytest.raises(OutputError, match="cannot write trajectory 1"):
        writer.add(synthetic_trajectory(1))
    monkeypatch.undo()
    writer.close()
    assert_clean_dataset(root, 1)


def test_a_log_line_cut_off_by_a_full_disk_is_taken_out_again(tmp_path, monkeypatch):
    from dexcraft_pb.io import OutputError
    from dexcraft_pb.pretrain import storage

    log = tmp_path / "attempts.jsonl"
    storage._append_line(log, {"attempt": 0})
    real_write = os.write

    def half_then_full(fd, data):
        if len(data) > 8:
            return real_write(fd, bytes(data[:8]))
        raise ENOSPC

    with monkeypatch.context() as patch:
        patch.setattr(storage.os, "write", half_then_full)
        with pytest.raises(OutputError, match="No space left on device"):
            storage._append_line(log, {"attempt": 1, "accepted": True})
    assert log.read_text() == '{"attempt": 0}\n'


def test_a_video_that_cannot_be_written_is_removed_and_reported(tmp_path, monkeypatch):
    from dexcraft_pb.io import OutputError
    from learning.eval import rollout

    def half_a_gif(frames, path):
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_bytes(b"GIF89a")
        raise ENOSPC

    monkeypatch.setattr(rollout, "write_gif", half_a_gif)
    with pytest.raises(OutputError, match="No space left on device"):
        rollout.evaluate("pliers", rollout.ZeroPolicy, 1, out_dir=tmp_path / "eval", n_videos=1, max_episode_steps=2)
    assert not list((tmp_path / "eval").rglob("*.gif")) and not (tmp_path / "eval" / LOCK_FILE).exists()


# ---- what is written


def test_trajectories_are_the_bytes_tensordict_memmap_writes(tmp_path):
    from dexcraft_pb.demos.dataset import write_tensordict

    td = synthetic_trajectory(3, steps=9, obs_mode="all").to_tensordict(0)
    td.memmap(tmp_path / "memmap", num_threads=0)
    write_tensordict(td, tmp_path / "ours")
    theirs, ours = snapshot(tmp_path / "memmap"), snapshot(tmp_path / "ours")
    assert ours.keys() == theirs.keys() and len(ours) > 20
    assert {k: v[0] for k, v in ours.items()} == {k: v[0] for k, v in theirs.items()}


@pytest.mark.parametrize("mask", [0o022, 0o077])
def test_dataset_files_follow_the_umask(tmp_path, mask):
    old = os.umask(mask)
    try:
        root = write_demos(tmp_path / "d", 1)
    finally:
        os.umask(old)
    for item in [root, *root.rglob("*")]:
        expected = (0o777 if item.is_dir() else 0o666) & ~mask
        assert stat.S_IMODE(item.stat().st_mode) == expected, item


def test_resuming_a_collection_with_another_seed_is_refused(tmp_path, capsys):
    out = write_demos(tmp_path / "demos", 1, attempted_seeds=[0])
    before = snapshot(out)
    argv = ["demos", "collect", "--task", "pliers", "--num", "2", "--obs", "state", "--out", str(out)]
    assert main([*argv, "--seed", "5"]) == 2
    assert_one_error_line(capsys.readouterr().err, "was started with --seed 0, not 5", "resume it with --seed 0")
    assert snapshot(out) == before
