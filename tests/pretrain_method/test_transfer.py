"""Pretraining, fine-tuning from it (full and encoder transfer), resume after kill -9, clear errors, evaluation."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from learning.checkpoints import checkpoint_meta, checkpoint_path, load_checkpoint, save_checkpoint
from learning.cli.main import main
from tests.pretrain_method.conftest import BATCH, PRETRAIN_STEPS, TASK, weights_at_first_step

ROOT = Path(__file__).resolve().parents[2]


def _finetune(demos: Path, out: Path, *extra: str, steps: int = 20) -> int:
    return main(["train", "low", "--method", "hp_pretrain", "--task", TASK, "--demos", str(demos), "--out", str(out),
                 "--steps", str(steps), "--batch-size", str(BATCH), "--threads", "1", "--json", *extra])


@pytest.mark.parametrize("transfer", ["full", "encoder"])
def test_finetuning_starts_from_the_pretrained_weights(transfer: str, pretrain_run: Path, leap_demos: Path,
                                                       tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pretrained = load_checkpoint(checkpoint_path(pretrain_run))["ema"]
    seen = weights_at_first_step(monkeypatch)
    out = tmp_path / "low"
    assert _finetune(leap_demos, out, "--init-from", str(pretrain_run), "--transfer", transfer) == 0
    encoder = [k for k in pretrained if k.startswith("net.encoder.")]
    decoder = [k for k in pretrained if k.startswith("net.unet.")]
    assert encoder and decoder
    for key in encoder:
        assert torch.equal(seen[key], pretrained[key]), key
    same_decoder = [torch.equal(seen[k], pretrained[k]) for k in decoder]
    if transfer == "full":
        assert all(same_decoder)
    else:
        assert not any(same_decoder[:5])  # re-initialised, not loaded
    # normalisers refitted on the task (default): LEAP-fitted ranges, not the pretraining ones
    assert not torch.equal(seen["action_norm.high"], pretrained["action_norm.high"])
    meta = checkpoint_meta(load_checkpoint(checkpoint_path(out)))
    record = meta["init_from"]
    assert record["transfer"] == transfer and record["normalizer"] == "task" and record["run"] == str(pretrain_run)
    digest = hashlib.sha256(checkpoint_path(pretrain_run).read_bytes()).hexdigest()
    assert record["checkpoint_sha256"] == digest
    assert json.loads((out / "run.json").read_text())["init_from"] == record
    assert load_checkpoint(checkpoint_path(out))["step"] == 20


def test_pretrain_normalizer_option_keeps_the_pretraining_ranges(pretrain_run: Path, leap_demos: Path,
                                                                 tmp_path: Path) -> None:
    out = tmp_path / "low"
    assert _finetune(leap_demos, out, "--init-from", str(pretrain_run), "--normalizer", "pretrain",
                     "--mask-unused-slots", steps=2) == 0
    state = load_checkpoint(checkpoint_path(out))
    pretrained = load_checkpoint(checkpoint_path(pretrain_run))["ema"]
    assert torch.equal(state["model"]["action_norm.high"], pretrained["action_norm.high"])
    assert checkpoint_meta(state)["policy_config"]["mask_unused_slots"] is True


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": f"{ROOT / 'src'}{os.pathsep}{ROOT}", "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "learning.cli.main", *args], capture_output=True, text=True,
                          env=env, timeout=300)


def test_bad_init_from_gives_one_clear_error(pretrain_run: Path, leap_demos: Path, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    assert _finetune(leap_demos, tmp_path / "a", "--init-from", str(tmp_path / "missing")) == 2
    assert "no trained run there" in capsys.readouterr().err
    # another architecture: the same run with another network recorded
    state = load_checkpoint(checkpoint_path(pretrain_run))
    meta = checkpoint_meta(state)
    meta["policy_config"]["network"]["down_dims"] = [16, 32]
    save_checkpoint(checkpoint_path(tmp_path / "other"), {**state, "meta": json.dumps(meta)})
    assert _finetune(leap_demos, tmp_path / "b", "--init-from", str(tmp_path / "other")) == 2
    err = capsys.readouterr().err
    assert err.startswith("dexcraft: error:") and "another architecture" in err and "down_dims" in err
    assert not (tmp_path / "b").exists()
    # a 22-D hp_scratch low level is not a canonical one
    assert main(["train", "low", "--method", "hp_scratch", "--task", TASK, "--demos", str(leap_demos), "--out",
                 str(tmp_path / "scratch"), "--steps", "1", "--batch-size", "2", "--json"]) == 0
    capsys.readouterr()
    assert _finetune(leap_demos, tmp_path / "c", "--init-from", str(tmp_path / "scratch")) == 2
    assert "not a canonical (28-D) low level" in capsys.readouterr().err
    # hp_scratch has nothing to initialise from
    assert main(["train", "low", "--method", "hp_scratch", "--task", TASK, "--demos", str(leap_demos), "--out",
                 str(tmp_path / "d"), "--init-from", str(pretrain_run)]) == 2
    assert "cannot be initialised" in capsys.readouterr().err
    result = _cli("train", "low", "--method", "hp_pretrain", "--task", TASK, "--demos", str(leap_demos), "--out",
                  str(tmp_path / "e"), "--transfer", "encoder")
    lines = [line for line in result.stderr.strip().splitlines() if not line.startswith("pybullet build time")]
    assert result.returncode == 2 and lines == [
        "dexcraft: error: --transfer and --normalizer apply only with --init-from RUN"]
    # Ours trained from scratch would be a mislabelled cell: the fine-tuned low levels need their pretraining run
    for method in ("hp_pretrain", "dp3_pt", "hp_graspxl"):
        assert main(["train", "low", "--method", method, "--task", TASK, "--demos", str(leap_demos), "--out",
                     str(tmp_path / f"scratch_{method}"), "--steps", "1", "--json"]) == 2
        assert "fine-tunes a pretraining run" in capsys.readouterr().err
        assert not (tmp_path / f"scratch_{method}").exists()


def test_killed_pretraining_resumes_to_the_same_weights(g2d: Path, tmp_path: Path) -> None:
    args = ["pretrain", "--data", str(g2d), "--steps", str(PRETRAIN_STEPS), "--batch-size", "2", "--threads", "1",
            "--json"]
    assert _cli(*args, "--out", str(tmp_path / "straight")).returncode == 0
    killed = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": f"{ROOT / 'src'}{os.pathsep}{ROOT}", "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "learning.cli.main", *args, "--out", str(killed)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    ckpt = checkpoint_path(killed)
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if ckpt.exists():
            try:
                if load_checkpoint(ckpt)["step"] >= 4:
                    break
            except Exception:  # being replaced at this moment
                pass
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert load_checkpoint(ckpt)["step"] < PRETRAIN_STEPS
    assert _cli(*args, "--out", str(killed)).returncode == 0
    a, b = load_checkpoint(checkpoint_path(tmp_path / "straight")), load_checkpoint(ckpt)
    assert a["step"] == b["step"] == PRETRAIN_STEPS
    for part in ("model", "ema"):
        for key in a[part]:
            assert torch.equal(a[part][key], b[part][key]), (part, key)
    assert (killed / "loss.png").is_file()


def test_eval_pretrain_writes_its_json(pretrain_run: Path, g2d_held_out: Path, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "eval"
    assert main(["eval-pretrain", "--run", str(pretrain_run), "--data", str(g2d_held_out), "--episodes", "2",
                 "--max-steps", "8", "--out", str(out), "--json"]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    saved = json.loads((out / "eval_pretrain.json").read_text())
    assert saved["episodes"] == line["episodes"] == 2 and len(saved["per_episode"]) == 2
    lo, hi = saved["ci95"]
    assert 0.0 <= lo <= saved["success_rate"] <= hi <= 1.0
    assert {r["trajectory"] for r in saved["per_episode"]} == {0, 1}  # a seeded order over the held-out scenes
    assert [p.name for p in out.iterdir()] == ["eval_pretrain.json"]  # no temporary file left behind
    assert main(["eval-pretrain", "--run", str(tmp_path / "none"), "--data", str(g2d_held_out)]) == 2


def test_eval_rolls_out_a_finetuned_hp_pretrain_run(pretrain_run: Path, leap_demos: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    assert _finetune(leap_demos, run / "low", "--init-from", str(pretrain_run), steps=2) == 0
    assert main(["train", "high", "--method", "hp_pretrain", "--task", TASK, "--demos", str(leap_demos), "--out",
                 str(run / "high"), "--steps", "2", "--batch-size", "2", "--json"]) == 0
    capsys.readouterr()
    assert main(["eval", "--method", "hp_pretrain", "--run", str(run), "--task", TASK, "--episodes", "1",
                 "--max-steps", "8", "--videos", "0", "--json"]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    info = json.loads(Path(line["eval_info"]).read_text())
    assert info["aggregated"]["n_episodes"] == 1 and len(info["per_episode"]) == 1
