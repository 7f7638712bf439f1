"""The DP3-PT baseline: DP3 (goal zeroed) pretrained on G2D-Pretrain, fine-tuned on LEAP demos, evaluated alone."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from dexcraft_pb.demos.dataset import DemoDataset
from learning.checkpoints import checkpoint_meta, checkpoint_path, load_checkpoint
from learning.cli.main import main
from learning.data.canonical import CanonicalDemoWindows
from learning.data.windows import DemoWindows
from learning.policies.dp3_pt.model import DP3PTConfig, DP3PTPolicy
from learning.policies.hp_pretrain.low import CanonicalLow
from tests.learning.random_demos import record_random_demos
from tests.pretrain.test_trajectories import write_scripted_dexonomy
from tests.pretrain_method.conftest import TASK, generate, weights_at_first_step

STEPS, BATCH = 3, 2


def _pretrain(g2d: Path, out: Path, *extra: str) -> int:
    return main(["pretrain", "--data", str(g2d), "--out", str(out), "--steps", str(STEPS), "--batch-size",
                 str(BATCH), "--threads", "1", "--json", *extra])


def _finetune(demos: Path, out: Path, *extra: str, method: str = "dp3_pt") -> int:
    return main(["train", "low", "--method", method, "--task", TASK, "--demos", str(demos), "--out", str(out),
                 "--steps", str(STEPS), "--batch-size", str(BATCH), "--threads", "1", "--json", *extra])


def _eval(method: str, run: Path) -> int:
    return main(["eval", "--method", method, "--run", str(run), "--task", TASK, "--episodes", "2", "--max-steps",
                 "6", "--videos", "0", "--json"])


@pytest.fixture(scope="module")
def g2d(tmp_path_factory: pytest.TempPathFactory) -> Path:
    source = tmp_path_factory.mktemp("scripted_grasps")
    write_scripted_dexonomy(source, 4, seed=0)
    return generate(source, tmp_path_factory.mktemp("g2d") / "train", 2, 0, "--store-pointcloud")


@pytest.fixture(scope="module")
def leap_demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_random_demos(tmp_path_factory.mktemp("leap") / "demos", TASK, episodes=2, steps=12)


@pytest.fixture(scope="module")
def zero_goal_pretrain(g2d: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "pretrain_dp3"
    assert _pretrain(g2d, out, "--zero-goal") == 0
    return out


def test_dp3_pt_never_reads_the_goal(leap_demos: Path) -> None:
    torch.manual_seed(0)
    policy = DP3PTPolicy(DP3PTConfig()).eval()
    dataset = DemoDataset(leap_demos)
    policy.fit_normalizers(CanonicalDemoWindows(dataset, batch_size=2).data)
    batch = DemoWindows(dataset, batch_size=2).sample()  # LEAP windows, as the rollout sees them
    low = CanonicalLow(policy, "leap")
    chunks = [low.predict_chunk(batch["obs"], goal, generator=torch.Generator().manual_seed(3))
              for goal in (batch["goal_hand_kp"], torch.randn(2, 16, 3), torch.zeros(2, 16, 3))]
    assert chunks[0].shape == (2, 4, 22)  # the 28-D canonical chunk mapped back to LEAP
    assert all(torch.equal(chunks[0], c) for c in chunks[1:])
    other_seed = low.predict_chunk(batch["obs"], batch["goal_hand_kp"], generator=torch.Generator().manual_seed(4))
    assert not torch.equal(chunks[0], other_seed)  # the chunk is sampled, not constant
    with pytest.raises(ValueError, match="zero_goal"):
        DP3PTConfig(zero_goal=False)


def test_pretrain_finetune_and_evaluate_from_the_cli(zero_goal_pretrain: Path, leap_demos: Path, tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    saved = checkpoint_meta(load_checkpoint(checkpoint_path(zero_goal_pretrain)))
    assert saved["policy_config"]["zero_goal"] is True and saved["policy_config"]["hand"] == "shadow"
    assert saved["method"] == "dp3_pt" and saved["policy_config"]["network"]["encoder"]["zero_goal"] is True
    pretrained = load_checkpoint(checkpoint_path(zero_goal_pretrain))["ema"]
    seen = weights_at_first_step(monkeypatch)
    run = tmp_path / "dp3pt"
    assert _finetune(leap_demos, run / "low", "--init-from", str(zero_goal_pretrain), "--transfer", "full") == 0
    network = [k for k in pretrained if k.startswith("net.")]
    assert any(k.startswith("net.encoder.") for k in network) and any(k.startswith("net.unet.") for k in network)
    assert all(torch.equal(seen[k], pretrained[k]) for k in network)
    state = load_checkpoint(checkpoint_path(run / "low"))
    meta = checkpoint_meta(state)
    assert meta["kind"] == "dp3_pt" and meta["method"] == "dp3_pt" and state["step"] == STEPS
    assert meta["init_from"]["run"] == str(zero_goal_pretrain) and meta["init_from"]["transfer"] == "full"
    assert any(not torch.equal(state["model"][k], pretrained[k]) for k in network)  # and then it trained

    assert _eval("dp3_pt", run) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    info = json.loads((run / "eval_pliers" / "eval_info.json").read_text())
    assert line["eval_info"] == str(run / "eval_pliers" / "eval_info.json")
    assert info["method"] == "dp3_pt" and list(info["checkpoints"]) == ["low"]
    assert [r["length"] for r in info["per_episode"]] == [6, 6] and info["aggregated"]["n_episodes"] == 2

    # the same layout as an hp_scratch evaluation
    hp = tmp_path / "hp"
    for level in ("high", "low"):
        assert main(["train", level, "--task", TASK, "--demos", str(leap_demos), "--out", str(hp / level),
                     "--steps", "1", "--batch-size", str(BATCH), "--json"]) == 0
    assert _eval("hp_scratch", hp) == 0
    reference = json.loads((hp / "eval_pliers" / "eval_info.json").read_text())
    assert set(info) == set(reference) and set(info["aggregated"]) == set(reference["aggregated"])
    assert [set(r) for r in info["per_episode"]] == [set(r) for r in reference["per_episode"]]
    # neither run is evaluated as the other's method (kinds differ; dp3_pt has no high level)
    capsys.readouterr()
    assert _eval("dp3_pt", hp) == 2
    assert "not a dp3_pt-level run" in capsys.readouterr().err
    assert _eval("hp_scratch", run) == 2


def test_the_pretraining_run_must_match_the_goal_input(g2d: Path, zero_goal_pretrain: Path, leap_demos: Path,
                                                       tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    conditioned = tmp_path / "pretrain"
    assert _pretrain(g2d, conditioned) == 0
    assert checkpoint_meta(load_checkpoint(checkpoint_path(conditioned)))["method"] == "hp_pretrain"
    capsys.readouterr()
    assert _finetune(leap_demos, tmp_path / "a", "--init-from", str(conditioned)) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("dexcraft: error: --init-from")
    assert "goal-conditioned pretraining run" in err and "--zero-goal" in err
    assert not (tmp_path / "a").exists()
    # and the other way round: hp_pretrain reads its sub-goal, a goal-zeroed pretraining cannot start it
    assert _finetune(leap_demos, tmp_path / "b", "--init-from", str(zero_goal_pretrain), method="hp_pretrain") == 2
    assert "pretrained with its goal zeroed" in capsys.readouterr().err
    # nor does a pretraining run resume with the goal input switched
    assert _pretrain(g2d, conditioned, "--zero-goal") == 2
    assert "another policy config" in capsys.readouterr().err
    # a dp3 run is 22-D and of kind dp3: neither a pretraining run nor a dp3_pt run
    dp3 = tmp_path / "dp3"
    assert _finetune(leap_demos, dp3 / "low", method="dp3") == 0
    capsys.readouterr()
    assert _finetune(leap_demos, tmp_path / "c", "--init-from", str(dp3 / "low")) == 2
    assert "not a low-level run" in capsys.readouterr().err
    assert _eval("dp3_pt", dp3) == 2
    assert "not a dp3_pt-level run" in capsys.readouterr().err
