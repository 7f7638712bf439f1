from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
import torch

from dexcraft_pb.errors import DexcraftError
from learning.checkpoints import load_checkpoint
from learning.optim import TrainConfig
from learning.train.trainer import train

SCRIPT = """
import sys, time, torch
from torch import nn
from learning.optim import TrainConfig
from learning.train.trainer import train

class Toy(nn.Module):
    def __init__(self):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(4, 32), nn.ReLU(), nn.Linear(32, 1))
    def compute_loss(self, batch):
        x, y = batch
        if len(sys.argv) > 2:
            time.sleep(float(sys.argv[2]))
        return ((self.net(x) - y) ** 2).mean()

def sample():
    x = torch.randn(16, 4)
    return x, x.sum(-1, keepdim=True)

torch.set_num_threads(1)
torch.manual_seed(3)  # weights are initialised before train() runs: seed first
every = int(sys.argv[3]) if len(sys.argv) > 3 else 5
cfg = TrainConfig(steps=60, lr=1e-2, warmup_steps=5, checkpoint_every=every, log_every=5, seed=3)
train(Toy(), sample, cfg, sys.argv[1], progress=False)
"""


def run(run_dir, delay=None, background=False, checkpoint_every=5):
    args = [sys.executable, "-c", SCRIPT, str(run_dir), str(delay or 0), str(checkpoint_every)]
    if background:
        return subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    subprocess.run(args, check=True, timeout=300, capture_output=True)
    return None


def test_resume_after_kill_gives_the_same_weights(tmp_path):
    run(tmp_path / "straight")
    proc = run(tmp_path / "killed", delay=0.02, background=True)
    ckpt = tmp_path / "killed" / "checkpoints" / "last.pt"
    deadline = time.time() + 120
    while time.time() < deadline and not (ckpt.exists() and load_checkpoint(ckpt)["step"] >= 15):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert load_checkpoint(ckpt)["step"] < 60
    run(tmp_path / "killed")  # resume
    a = load_checkpoint(tmp_path / "straight" / "checkpoints" / "last.pt")
    b = load_checkpoint(ckpt)
    assert a["step"] == b["step"] == 60
    for key in a["model"]:
        torch.testing.assert_close(a["model"][key], b["model"][key], rtol=0, atol=0)
    rows = (tmp_path / "killed" / "loss.csv").read_text().strip().splitlines()
    assert [int(r.split(",")[0]) for r in rows[1:]] == list(range(5, 61, 5))  # no duplicated log rows
    assert (tmp_path / "killed" / "loss.png").is_file()


def test_bad_checkpoints_and_diverging_loss_fail_clearly(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(DexcraftError, match="not a readable checkpoint"):
        load_checkpoint(bad)

    class NanModel(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.zeros(1))

        def compute_loss(self, batch):
            return self.w * float("nan")

    with pytest.raises(DexcraftError, match="loss became nan"):
        train(NanModel(), lambda: None, TrainConfig(steps=3, warmup_steps=1), tmp_path / "nan", progress=False)


def test_a_run_killed_before_its_first_checkpoint_starts_over_cleanly(tmp_path):
    run(tmp_path / "straight", checkpoint_every=20)
    # logged every 5 steps, checkpointed every 20: killed once a loss row is on disk but no checkpoint is
    proc = run(tmp_path / "early", delay=0.1, background=True, checkpoint_every=20)
    log = tmp_path / "early" / "loss.csv"
    deadline = time.time() + 120
    while time.time() < deadline and not (log.exists() and len(log.read_text().splitlines()) >= 2):
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert len(log.read_text().splitlines()) >= 2 and not (tmp_path / "early" / "checkpoints" / "last.pt").exists()
    run(tmp_path / "early", checkpoint_every=20)  # the rerun finishes (598d575: a second header, then a crash)
    a = load_checkpoint(tmp_path / "straight" / "checkpoints" / "last.pt")
    b = load_checkpoint(tmp_path / "early" / "checkpoints" / "last.pt")
    for key in a["model"]:
        torch.testing.assert_close(a["model"][key], b["model"][key], rtol=0, atol=0)
    rows = log.read_text().strip().splitlines()
    assert rows[0] == "step,loss,lr" and [int(r.split(",")[0]) for r in rows[1:]] == list(range(5, 61, 5))
    assert (tmp_path / "early" / "loss.png").is_file()
