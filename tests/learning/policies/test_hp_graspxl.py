"""hp_graspxl: pretrained on converted GraspXL-format data, fine-tuned with encoder-only transfer by default (the
encoder's weights are the pretrained ones, the decoder re-initialised, the run records it), evaluated from the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from learning.checkpoints import checkpoint_meta, checkpoint_path, load_checkpoint
from learning.cli.main import main
from learning.policies.registry import get_method
from learning.train import run as run_module
from tests.learning.random_demos import record_random_demos
from tests.pretrain.test_graspxl_convert import write_graspxl_fixture

TASK = "pliers"


@pytest.fixture(scope="module")
def pretrain_run(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("graspxl")
    traj, objects = write_graspxl_fixture(root)
    data, run = root / "g2d", root / "pretrain"
    assert main(["pretrain-data", "convert-graspxl", str(traj), "--objects", str(objects), "--out", str(data),
                 "--json"]) == 0
    assert main(["pretrain", "--data", str(data), "--out", str(run), "--steps", "5", "--batch-size", "4",
                 "--threads", "1", "--json"]) == 0
    return run


def test_registered_with_hp_pretrains_high_level_and_rollout():
    method, base = get_method("hp_graspxl"), get_method("hp_pretrain")
    assert method.levels["high"] is base.levels["high"] and method.actor is base.actor
    assert issubclass(method.levels["low"], base.levels["low"])


def test_finetunes_with_encoder_transfer_by_default_and_evaluates(pretrain_run, tmp_path, monkeypatch, capsys):
    demos = record_random_demos(tmp_path / "demos", TASK, episodes=2, steps=12)
    pretrained = load_checkpoint(checkpoint_path(pretrain_run))["ema"]
    seen: dict[str, torch.Tensor] = {}
    real_train = run_module.train

    def spy(model, *args, **kwargs):  # the weights as the trainer receives them, before its first step
        if not seen:
            seen.update({k: v.detach().clone() for k, v in model.state_dict().items()})
        return real_train(model, *args, **kwargs)

    monkeypatch.setattr(run_module, "train", spy)
    run = tmp_path / "run"
    common = ["--method", "hp_graspxl", "--task", TASK, "--demos", str(demos), "--steps", "2", "--batch-size", "4",
              "--threads", "1", "--json"]
    assert main(["train", "low", *common, "--out", str(run / "low"), "--init-from", str(pretrain_run)]) == 0
    encoder = [k for k in pretrained if k.startswith("net.encoder.")]
    decoder = [k for k in pretrained if k.startswith("net.unet.")]
    assert encoder and decoder
    assert all(torch.equal(seen[k], pretrained[k]) for k in encoder)
    assert not any(torch.equal(seen[k], pretrained[k]) for k in decoder[:5])  # re-initialised, not loaded
    record = checkpoint_meta(load_checkpoint(checkpoint_path(run / "low")))["init_from"]
    assert record["transfer"] == "encoder" and record["run"] == str(pretrain_run)
    assert json.loads((run / "low" / "run.json").read_text())["init_from"]["transfer"] == "encoder"
    assert main(["train", "high", *common, "--out", str(run / "high")]) == 0
    capsys.readouterr()
    assert main(["eval", "--method", "hp_graspxl", "--run", str(run), "--task", TASK, "--episodes", "2",
                 "--max-steps", "10", "--out", str(tmp_path / "eval"), "--json"]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    info = json.loads(Path(line["eval_info"]).read_text())
    assert info["aggregated"]["n_episodes"] == 2 and len(info["per_episode"]) == 2
    assert info["method"] == "hp_graspxl" and info["run"] == str(run)


def test_full_transfer_is_still_available(pretrain_run, tmp_path):
    demos = record_random_demos(tmp_path / "demos", TASK, episodes=1, steps=12)
    out = tmp_path / "low"
    assert main(["train", "low", "--method", "hp_graspxl", "--task", TASK, "--demos", str(demos), "--out", str(out),
                 "--steps", "1", "--batch-size", "4", "--threads", "1", "--init-from", str(pretrain_run),
                 "--transfer", "full", "--json"]) == 0
    assert checkpoint_meta(load_checkpoint(checkpoint_path(out)))["init_from"]["transfer"] == "full"
