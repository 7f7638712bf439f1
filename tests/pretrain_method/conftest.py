"""Fixtures for the hp_pretrain tests: tiny G2D-Pretrain folders, a tiny LEAP demo set, one pretraining run, and a
spy on the weights fine-tuning starts from (the dp3_pt tests use them too)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from learning.cli.main import main
from learning.train import run as run_module
from tests.learning.random_demos import record_random_demos
from tests.pretrain.test_trajectories import write_scripted_dexonomy

TASK = "pliers"
PRETRAIN_STEPS = 20
BATCH = 4


def weights_at_first_step(monkeypatch: pytest.MonkeyPatch) -> dict[str, torch.Tensor]:
    """A dict that the next ``train_level`` fills with the policy's weights as the trainer receives them, before
    its first step (after any ``--init-from``)."""
    seen: dict[str, torch.Tensor] = {}
    real_train = run_module.train

    def spy(model, *args, **kwargs):
        seen.update({k: v.detach().clone() for k, v in model.state_dict().items()})
        return real_train(model, *args, **kwargs)

    monkeypatch.setattr(run_module, "train", spy)
    return seen


def generate(source: Path, out: Path, num: int, seed: int, *extra: str) -> Path:
    assert main(["pretrain-data", "generate", "--source", "dexonomy", str(source), "--num", str(num), "--out",
                 str(out), "--seed", str(seed), "--json", *extra]) == 0
    return out


@pytest.fixture(scope="session")
def grasp_source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("scripted_grasps")
    write_scripted_dexonomy(root, 6, seed=0)
    return root


@pytest.fixture(scope="session")
def g2d(grasp_source: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """3 trajectories with stored clouds (the pretraining data)."""
    return generate(grasp_source, tmp_path_factory.mktemp("g2d") / "train", 3, 0, "--store-pointcloud")


@pytest.fixture(scope="session")
def g2d_held_out(grasp_source: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """2 trajectories of another seed, no stored clouds (re-rendered when sampled)."""
    return generate(grasp_source, tmp_path_factory.mktemp("g2d") / "held_out", 2, 1)


@pytest.fixture(scope="session")
def leap_demos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_random_demos(tmp_path_factory.mktemp("leap") / "demos", TASK, episodes=2, steps=20)


@pytest.fixture(scope="session")
def pretrain_run(g2d: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "pretrain"
    assert main(["pretrain", "--data", str(g2d), "--out", str(out), "--steps", str(PRETRAIN_STEPS),
                 "--batch-size", str(BATCH), "--threads", "1", "--json"]) == 0
    return out
