"""Goal-conditioned diffusion low level: presets, loss, DDIM sampling, benchmark."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from learning.bench import bench_low_level
from learning.modules.act3d_encoder import Act3DEncoderConfig
from learning.modules.diffusion import GoalConditionedDiffusion, GoalDiffusionConfig
from learning.optim import TrainConfig, cosine_with_warmup, make_optimizer

DS = 73  # qpos 22 + qvel 22 + prev_target 22 + eef_pose 7


def _obs(config: GoalDiffusionConfig, batch: int, num_points: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    e, To = config.encoder, config.n_obs_steps
    out = {
        "pointcloud": torch.rand(batch, To, num_points, 3, generator=g) * 0.5,
        "hand_kp": torch.rand(batch, To, e.num_keypoints, 3, generator=g) * 0.5,
        "goal_hand_kp": torch.rand(batch, e.num_keypoints, 3, generator=g) * 0.5,
        "state": torch.randn(batch, To, e.state_dim, generator=g),
    }
    if e.point_feature_dim:
        out["point_features"] = torch.rand(batch, To, num_points, e.point_feature_dim, generator=g)
    return out


def _tiny(action_dim: int = 4, **kw: object) -> GoalDiffusionConfig:
    encoder = Act3DEncoderConfig(
        state_dim=7,
        num_keypoints=5,
        embed_dim=24,
        num_heads=1,
        scene_layers=1,
        goal_layers=1,
        point_mlp_dims=(24,),
        out_dim=16,
        state_mlp_dims=(16, 16),
    )
    config = GoalDiffusionConfig(
        action_dim=action_dim, encoder=encoder, down_dims=(32, 64), step_embed_dim=64
    )
    return replace(config, **kw)


def test_paper_preset_matches_the_table() -> None:
    c = GoalDiffusionConfig.paper()
    assert (c.horizon, c.n_obs_steps, c.n_action_steps) == (16, 2, 4)
    assert (c.num_train_timesteps, c.num_inference_steps, c.beta_schedule) == (100, 10, "squaredcos_cap_v2")
    assert (c.down_dims, c.kernel_size, c.n_groups, c.step_embed_dim) == ((512, 1024, 2048), 5, 8, 128)
    assert (c.encoder.num_keypoints, c.encoder.out_dim, c.encoder.state_mlp_dims) == (16, 64, (64, 64))
    # Built on the meta device: parameter count without allocating ~1 GB.
    with torch.device("meta"):
        model = GoalConditionedDiffusion(c)
    params = sum(p.numel() for p in model.parameters())
    assert 240e6 < params < 290e6
    assert model.unet.global_cond_dim == 2 * (64 + 64)


@pytest.mark.slow
@pytest.mark.parametrize("action_dim", [22, 28])
def test_paper_preset_runs(action_dim: int) -> None:
    config = GoalDiffusionConfig.paper(action_dim=action_dim, state_dim=DS)
    model = GoalConditionedDiffusion(config)
    obs = _obs(config, 1, 1024)
    loss = model.compute_loss(torch.rand(1, 16, action_dim) * 2 - 1, **obs)
    assert loss.dim() == 0 and torch.isfinite(loss)
    actions = model.sample_actions(**obs, generator=torch.Generator().manual_seed(0))
    assert actions.shape == (1, 16, action_dim)


@pytest.mark.parametrize(("action_dim", "num_keypoints"), [(22, 16), (28, 16), (22, 5)])
def test_laptop_preset_loss_and_sampling(action_dim: int, num_keypoints: int) -> None:
    torch.manual_seed(0)
    config = GoalDiffusionConfig.laptop(action_dim=action_dim, num_keypoints=num_keypoints, state_dim=DS)
    model = GoalConditionedDiffusion(config)
    obs = _obs(config, 2, 128)
    action = torch.rand(2, config.horizon, action_dim) * 2 - 1
    loss = model.compute_loss(action, **obs)
    assert loss.dim() == 0 and torch.isfinite(loss)
    loss.backward()
    assert all(p.grad is not None for p in model.parameters())
    actions = model.sample_actions(**obs, generator=torch.Generator().manual_seed(0))
    assert actions.shape == (2, 16, action_dim)
    assert actions.abs().max() <= 1.0  # clip_sample keeps the chunk in the normalised range
    assert actions[:, model.action_slice].shape == (2, 4, action_dim)
    assert model.action_slice == slice(1, 5)


def test_seeded_sampling_is_deterministic() -> None:
    torch.manual_seed(0)
    model = GoalConditionedDiffusion(_tiny()).eval()
    obs = _obs(model.config, 2, 32)
    first = model.sample_actions(**obs, generator=torch.Generator().manual_seed(7))
    again = model.sample_actions(**obs, generator=torch.Generator().manual_seed(7))
    other = model.sample_actions(**obs, generator=torch.Generator().manual_seed(8))
    assert torch.equal(first, again)
    assert not torch.equal(first, other)
    first.mul_(0.5)  # an ordinary tensor: callers may unnormalise in place
    loss_a = model.compute_loss(torch.zeros(2, 16, 4), **obs, generator=torch.Generator().manual_seed(3))
    loss_b = model.compute_loss(torch.zeros(2, 16, 4), **obs, generator=torch.Generator().manual_seed(3))
    assert torch.equal(loss_a, loss_b)


@pytest.mark.parametrize(
    ("prediction_type", "action_dim", "steps"),
    # Epsilon prediction needs far more steps before 10 DDIM steps land on the window; x0 prediction memorises
    # one window almost at once, so it is checked on a wider chunk with fewer steps.
    [("epsilon", 2, 500), ("sample", 4, 150)],
)
def test_overfits_a_single_window(prediction_type: str, action_dim: int, steps: int) -> None:
    torch.manual_seed(0)
    config = _tiny(action_dim, prediction_type=prediction_type)
    model = GoalConditionedDiffusion(config)
    obs = _obs(config, 1, 32, seed=1)
    t = torch.linspace(0.0, 1.0, config.horizon)
    action = torch.stack([0.8 * torch.sin(3.0 * t + i) for i in range(action_dim)], dim=-1)[None]
    batch = 32  # copies of the one window: more noise levels per step
    obs_b = {k: v.expand(batch, *v.shape[1:]) for k, v in obs.items()}
    optimizer = make_optimizer(model, TrainConfig(lr=3e-3))
    scheduler = cosine_with_warmup(optimizer, 10, steps)
    g = torch.Generator().manual_seed(2)
    losses = []
    for _ in range(steps):
        loss = model.compute_loss(action.expand(batch, -1, -1), **obs_b, generator=g)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        scheduler.step()
        losses.append(loss.item())
    assert sum(losses[-20:]) / 20 < 0.02 < sum(losses[:20]) / 20
    model.eval()
    samples = model.sample_actions(
        **{k: v.expand(32, *v.shape[1:]) for k, v in obs.items()}, generator=torch.Generator().manual_seed(0)
    )
    assert (samples - action).abs().mean() < 0.1


def test_model_rejects_wrong_shapes() -> None:
    model = GoalConditionedDiffusion(_tiny())
    obs = _obs(model.config, 1, 16)
    with pytest.raises(ValueError, match="action"):
        model.compute_loss(torch.zeros(1, 8, 4), **obs)
    short = dict(
        obs, pointcloud=obs["pointcloud"][:, :1], hand_kp=obs["hand_kp"][:, :1], state=obs["state"][:, :1]
    )
    with pytest.raises(ValueError, match="pointcloud"):
        model.sample_actions(**short)
    with pytest.raises(ValueError, match="horizon"):
        _tiny(horizon=9)


def test_bench_low_level_reports_figures() -> None:
    threads = torch.get_num_threads()
    out = bench_low_level(_tiny(), threads=1, num_points=32, repeats=1, train_batch_size=2, train_repeats=1)
    for key in (
        "params",
        "encoder_params",
        "unet_params",
        "encoder_ms",
        "unet_ms",
        "chunk_ms",
        "train_step_ms",
        "train_samples_per_s",
    ):
        assert out[key] > 0, key
    assert out["params"] == out["encoder_params"] + out["unet_params"]
    assert torch.get_num_threads() == threads
