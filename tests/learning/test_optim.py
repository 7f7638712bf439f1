"""The one optimiser, schedule and EMA of every policy, and the training presets the configs carry."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from learning.optim import TrainConfig, cosine_with_warmup, ema_decay, make_ema, make_optimizer, update_ema
from learning.policies.dense_gmm import SubgoalPolicyConfig
from learning.policies.goal_diffusion import GoalDiffusionPolicyConfig


def test_ema_decay_schedule() -> None:
    assert ema_decay(0) == 0.0
    assert ema_decay(1) == pytest.approx(1 - 2**-0.75)
    assert ema_decay(100) == pytest.approx(1 - 101**-0.75)
    assert ema_decay(10**9) == 0.9999


def test_ema_starts_from_the_copy_and_averages_with_the_step_decay() -> None:
    torch.manual_seed(0)
    model = nn.Sequential(nn.Linear(3, 4), nn.BatchNorm1d(4))
    ema = make_ema(model, max_decay=0.9999)
    start = [p.detach().clone() for p in model.parameters()]
    for step in (1, 2, 3):
        before = [p.detach().clone() for p in ema.module.parameters()]
        with torch.no_grad():
            for p in model.parameters():
                p.add_(1.0)
            model[1].running_mean.add_(0.5)
        update_ema(ema, model)
        d = ema_decay(step)
        for a, old, cur in zip(ema.module.parameters(), before, model.parameters(), strict=True):
            torch.testing.assert_close(a, d * old + (1 - d) * cur)
        assert torch.equal(ema.module[1].running_mean, model[1].running_mean)  # buffers follow the model
    assert not any(torch.equal(a, b) for a, b in zip(ema.module.parameters(), start, strict=True))
    assert ema.module(torch.zeros(2, 3)).shape == (2, 4)


def test_optimizer_and_cosine_warmup() -> None:
    config = GoalDiffusionPolicyConfig(preset="paper").training  # the paper's AdamW + schedule
    model = nn.Linear(3, 3)
    optimizer = make_optimizer(model, config)
    scheduler = cosine_with_warmup(optimizer, config.warmup_steps, 2000)
    group = optimizer.param_groups[0]
    assert isinstance(optimizer, torch.optim.AdamW)
    assert (group["betas"], group["weight_decay"]) == ((0.95, 0.999), 1e-6)
    lrs = []
    for _ in range(2000):
        lrs.append(optimizer.param_groups[0]["lr"])
        optimizer.step()
        scheduler.step()
    assert lrs[0] == 0.0
    assert lrs[250] == pytest.approx(0.5e-4)
    assert max(lrs) == pytest.approx(1e-4) and lrs.index(max(lrs)) == 500
    assert lrs[1250] == pytest.approx(1e-4 * 0.5 * (1 + math.cos(math.pi * 0.5)))
    assert lrs[-1] < 1e-9


def test_presets_carry_the_papers_training_values() -> None:
    low = GoalDiffusionPolicyConfig(preset="paper").training
    assert (low.lr, low.betas, low.weight_decay, low.batch_size, low.warmup_steps, low.ema_max_decay) == (
        1e-4, (0.95, 0.999), 1e-6, 128, 500, 0.9999)
    high = SubgoalPolicyConfig(preset="paper").training
    assert (high.lr, high.batch_size, high.ema_max_decay) == (3e-4, 32, 0.0)
    # the laptop presets: what `dexcraft train` defaults to
    assert GoalDiffusionPolicyConfig().training.lr == pytest.approx(1e-3)
    assert (GoalDiffusionPolicyConfig().training.steps, GoalDiffusionPolicyConfig().training.batch_size) == (18000, 64)
    assert (SubgoalPolicyConfig().training.steps, SubgoalPolicyConfig().training.batch_size) == (16000, 16)


def test_a_run_caps_warmup_and_checkpoints_ten_times() -> None:
    run = TrainConfig(steps=5000, warmup_steps=500).for_run(steps=300, seed=7)
    assert (run.steps, run.warmup_steps, run.checkpoint_every, run.seed) == (300, 30, 30, 7)
    assert TrainConfig(steps=5000, batch_size=8).for_run().batch_size == 8


def test_configs_round_trip_with_their_training_preset() -> None:
    for config in (GoalDiffusionPolicyConfig(preset="paper", goal_noise=0.01), SubgoalPolicyConfig(scene_points=0)):
        again = type(config).from_dict(config.to_dict())
        assert again.to_dict() == config.to_dict() and again.training == config.training


def test_configs_saved_before_training_presets_still_load() -> None:
    saved = GoalDiffusionPolicyConfig().to_dict()
    saved.pop("training")
    saved["network"].update(lr=1e-3, betas=[0.95, 0.999], weight_decay=1e-6, warmup_steps=500, ema_power=0.75,
                            ema_inv_gamma=1.0, ema_max_decay=0.9999)  # where older runs kept the optimiser
    assert GoalDiffusionPolicyConfig.from_dict(saved).to_dict() == GoalDiffusionPolicyConfig().to_dict()
