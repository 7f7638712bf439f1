"""Data-parallel training under torchrun (2 gloo processes on the CPU) trains what one process trains."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from dexcraft_pb.errors import DexcraftError
from learning.checkpoints import checkpoint_path, load_checkpoint
from learning.train.distributed import GlobalBatchDraws, Ranks, process_group, rank_share
from learning.train.run import train_level
from tests.learning.random_demos import record_random_demos

STEPS, BATCH = 10, 8
REPO = Path(__file__).resolve().parents[3]
# float32 sums over 4 rows per rank and an all-reduce instead of over 8 rows: the losses and weights differ by
# rounding only (measured: 1.9e-7 at most on weights up to 14.6 after 10 steps). A wrong batch or wrong noise
# moves AdamW's weights by ~lr (1e-4) per step and the loss by percents, far outside these.
LOSS_RTOL, WEIGHT_ATOL = 1e-4, 1e-5


def torchrun(out: Path, demos: Path, batch: int = BATCH) -> subprocess.Popen:
    """``torchrun --standalone --nproc-per-node 2 -m learning.cli.main train low ...`` (a free port of its own)."""
    env = {**os.environ, "PYTHONPATH": str(REPO / "src"), "OMP_NUM_THREADS": "1", "RL_WARNINGS": "0"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
           "-m", "learning.cli.main", "train", "low", "--task", "lighter", "--demos", str(demos), "--out", str(out),
           "--steps", str(STEPS), "--batch-size", str(batch), "--device", "cpu", "--threads", "1"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finished(process: subprocess.Popen, timeout: float = 80) -> tuple[int, str]:
    _, err = process.communicate(timeout=timeout)
    return process.returncode, err


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The demos, a one-process run at the global batch and its 2-process torchrun twin."""
    root = tmp_path_factory.mktemp("ddp")
    demos = record_random_demos(root / "demos", "lighter", episodes=2, steps=20)
    torch.set_num_threads(1)
    train_level("lighter", demos, root / "one", "low", steps=STEPS, batch_size=BATCH, progress=False)
    code, err = finished(torchrun(root / "two", demos))
    assert code == 0, err[-3000:]
    return root


def final_loss(run: Path) -> float:
    rows = (run / "loss.csv").read_text().splitlines()
    assert rows[0] == "step,loss,lr" and rows.count(rows[0]) == 1
    return float(rows[-1].split(",")[1])


def assert_same_training(one: Path, two: Path) -> None:
    a, b = load_checkpoint(checkpoint_path(one)), load_checkpoint(checkpoint_path(two))
    assert a["step"] == b["step"] == STEPS
    assert torch.equal(a["torch_rng"], b["torch_rng"])  # the ranks drew exactly the one process's numbers
    for part in ("model", "ema"):
        assert a[part].keys() == b[part].keys()
        for key in a[part]:
            torch.testing.assert_close(b[part][key], a[part][key], rtol=0, atol=WEIGHT_ATOL, msg=f"{part}.{key}")
    assert final_loss(two) == pytest.approx(final_loss(one), rel=LOSS_RTOL)


def test_two_processes_train_what_one_process_trains_at_the_same_global_batch(runs):
    assert_same_training(runs / "one", runs / "two")
    # only rank 0 wrote: the same files, one log with one row per logged step, no stray lock or temp files
    assert sorted(p.name for p in (runs / "two").rglob("*")) == sorted(p.name for p in (runs / "one").rglob("*"))
    rows = (runs / "two" / "loss.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == [r.split(",")[0] for r in
                                                   (runs / "one" / "loss.csv").read_text().splitlines()[1:]]


def test_a_killed_and_resumed_two_process_run_ends_where_one_process_does(runs, tmp_path):
    batch = 32  # steps of ~1 s on 2 cores: time to kill the run between its checkpoints
    train_level("lighter", runs / "demos", tmp_path / "one", "low", steps=STEPS, batch_size=batch, progress=False)
    out = tmp_path / "resumed"
    process = torchrun(out, runs / "demos", batch=batch)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and process.poll() is None:  # kill it after its 2nd checkpoint
        if checkpoint_path(out).exists() and load_checkpoint(checkpoint_path(out))["step"] >= 2:
            break
        time.sleep(0.1)
    assert process.poll() is None, "the run ended before it could be killed"
    # torchrun starts each rank in a session of its own: kill the ranks themselves, then torchrun gives up
    ranks = Path(f"/proc/{process.pid}/task/{process.pid}/children").read_text().split()
    assert len(ranks) == 2
    for pid in ranks:
        os.kill(int(pid), signal.SIGKILL)
    finished(process)
    assert load_checkpoint(checkpoint_path(out))["step"] < STEPS
    code, err = finished(torchrun(out, runs / "demos", batch=batch))
    assert code == 0, err[-3000:]
    assert_same_training(tmp_path / "one", out)


def test_a_batch_that_does_not_split_over_the_processes_is_refused(runs, tmp_path):
    code, err = finished(torchrun(tmp_path / "odd", runs / "demos", batch=7))
    assert code != 0
    assert "dexcraft: error: a batch of 7 does not split over 2 processes" in err
    assert not checkpoint_path(tmp_path / "odd").exists()


def test_loss_draws_at_the_rank_share_are_the_global_draws_rows():
    def draws(batch: int) -> list[torch.Tensor]:
        points = torch.zeros(batch, 2, 50, 3)
        return [torch.rand((batch, 50)), torch.randn(batch, 3), torch.randint(0, 100, (batch,)),
                torch.randint(7, size=(batch * 2,)), torch.randn_like(points, device="cpu"),
                torch.empty(batch, 4).normal_()]

    torch.manual_seed(0)
    full, end_state = draws(8), torch.get_rng_state()
    for rank in range(2):
        torch.manual_seed(0)
        with GlobalBatchDraws(Ranks(rank, 2, rank), 4):
            part = draws(4)
        assert torch.equal(torch.get_rng_state(), end_state)
        for whole, mine in zip(full, part, strict=True):
            rows = mine.shape[0]
            assert torch.equal(whole[rank * rows:(rank + 1) * rows], mine)
    assert torch.equal(rank_share(full[0], Ranks(1, 2, 1), 4), full[0][4:])
    with GlobalBatchDraws(Ranks(0, 2, 0), 4), pytest.raises(DexcraftError, match="does not scale"):
        torch.randn(3)
    with GlobalBatchDraws(Ranks(0, 2, 0), 4), pytest.raises(DexcraftError, match="multinomial"):
        torch.multinomial(torch.ones(4, 3), 1)


def test_a_missing_backend_is_one_clear_error(monkeypatch):
    import torch.distributed as dist

    monkeypatch.setattr(dist, "is_backend_available", lambda backend: False)
    with pytest.raises(DexcraftError, match="gloo backend"), process_group(Ranks(0, 2, 0), torch.device("cpu")):
        pass
