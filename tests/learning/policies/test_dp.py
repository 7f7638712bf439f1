"""The image Diffusion Policy baseline: presets, the image pipeline, overfitting, demo images, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dexcraft_pb.demos.dataset import DemoDataset
from learning.cli.main import main
from learning.optim import TrainConfig, cosine_with_warmup, make_optimizer
from learning.policies.dp.config import DPConfig, ImageDiffusionConfig, ImageEncoderConfig
from learning.policies.dp.network import ImageConditionedDiffusion
from tests.learning.random_demos import record_random_demos

TINY_STATE = 7


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    return record_random_demos(tmp_path_factory.mktemp("demos"), "pen", episodes=2, steps=12)


@pytest.fixture(scope="module")
def rgb_demos(demos, tmp_path_factory):
    out = tmp_path_factory.mktemp("rgb") / "demos"
    assert main(["demos", "reobserve", str(demos), "--out", str(out), "--obs", "rgb", "--json"]) == 0
    return out


def _tiny(**kw: object) -> ImageDiffusionConfig:
    encoder = ImageEncoderConfig(image_size=16, resize=16, crop=12, state_dim=TINY_STATE)
    return ImageDiffusionConfig(**{"action_dim": 4, "encoder": encoder, "down_dims": (32, 64), "step_embed_dim": 64,
                                   "num_inference_steps": 10, "prediction_type": "sample", "sampler": "ddim", **kw})


def _inputs(batch: int, seed: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    rgb = torch.randint(0, 256, (1, 2, 2, 3, 16, 16), dtype=torch.uint8, generator=g)
    state = torch.randn(1, 2, TINY_STATE, generator=g)
    return rgb.expand(batch, *rgb.shape[1:]), state.expand(batch, *state.shape[1:])


def test_paper_preset_matches_the_table() -> None:
    config = DPConfig(preset="paper")
    net, train = config.network, config.training
    assert (net.n_obs_steps, net.horizon, net.n_action_steps) == (2, 16, 8)
    assert (net.num_train_timesteps, net.num_inference_steps, net.sampler) == (100, 100, "ddpm")
    assert (net.beta_schedule, net.prediction_type, net.step_embed_dim) == ("squaredcos_cap_v2", "epsilon", 128)
    assert (net.down_dims, net.kernel_size, net.n_groups) == ((512, 1024, 2048), 5, 8)
    enc = net.encoder
    assert (enc.views, enc.image_size, enc.resize, enc.crop, enc.norm, enc.imagenet_norm) == (
        2, 128, 128, 76, "group", True)
    assert (train.lr, train.betas, train.weight_decay, train.batch_size, train.warmup_steps, train.ema_max_decay) == (
        1e-4, (0.95, 0.999), 1e-6, 64, 500, 0.9999)
    with torch.device("meta"):
        model = ImageConditionedDiffusion(net)
    assert model.unet.global_cond_dim == 2 * (2 * 512 + 73)
    assert sum(p.numel() for p in model.encoder.parameters()) == 2 * 11_176_512
    laptop = DPConfig().network
    assert (laptop.n_obs_steps, laptop.horizon, laptop.n_action_steps, laptop.encoder.norm) == (2, 16, 8, "group")
    assert DPConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config


def test_crops_are_random_in_training_and_centred_in_evaluation() -> None:
    torch.manual_seed(0)
    model = ImageConditionedDiffusion(_tiny())
    rgb = torch.randint(0, 256, (6, 3, 16, 16), dtype=torch.uint8)
    centre = (rgb[:, :, 2:14, 2:14].float() / 255 - model.encoder.mean) / model.encoder.std
    model.eval()
    torch.testing.assert_close(model.encoder.preprocess(rgb), centre)
    model.train()
    crops = model.encoder.preprocess(rgb, torch.Generator().manual_seed(0))
    assert crops.shape == (6, 3, 12, 12) and not torch.allclose(crops, centre)
    # each crop is a window of its own image
    pixels = (crops * model.encoder.std + model.encoder.mean) * 255
    for image, crop in zip(rgb.float(), pixels, strict=True):
        windows = image.unfold(1, 12, 1).unfold(2, 12, 1)  # [3, 5, 5, 12, 12]
        assert ((windows - crop[:, None, None]).abs().amax(dim=(0, 3, 4)) < 1e-3).any()


def test_overfits_one_window() -> None:
    torch.manual_seed(0)
    model = ImageConditionedDiffusion(_tiny())
    rgb, state = _inputs(8)
    t = torch.linspace(0.0, 1.0, 16)
    action = torch.stack([0.8 * torch.sin(3.0 * t + i) for i in range(4)], dim=-1)[None].expand(8, -1, -1)
    steps = 50
    optimizer = make_optimizer(model, TrainConfig(lr=3e-3))
    scheduler = cosine_with_warmup(optimizer, 10, steps)
    g = torch.Generator().manual_seed(2)
    losses = []
    for _ in range(steps):
        loss = model.compute_loss(action, rgb, state, generator=g)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        scheduler.step()
        losses.append(loss.item())
    assert sum(losses[-10:]) / 10 < 0.01 < sum(losses[:10]) / 10
    model.eval()
    samples = model.sample_actions(*_inputs(16), generator=torch.Generator().manual_seed(0))
    assert (samples - action[:1]).abs().mean() < 0.1


def test_ddpm_sampler_is_seeded_and_leaves_the_training_schedule_alone() -> None:
    torch.manual_seed(0)
    model = ImageConditionedDiffusion(_tiny(sampler="ddpm", num_inference_steps=100, prediction_type="epsilon")).eval()
    rgb, state = _inputs(2)
    first = model.sample_actions(rgb, state, generator=torch.Generator().manual_seed(5))
    again = model.sample_actions(rgb, state, generator=torch.Generator().manual_seed(5))
    other = model.sample_actions(rgb, state, generator=torch.Generator().manual_seed(6))
    assert first.shape == (2, 16, 4) and first.abs().max() <= 1.0
    assert torch.equal(first, again) and not torch.equal(first, other)
    assert len(model.sampler.timesteps) == 100 and model.sampler is not model.noise_scheduler
    assert len(model.noise_scheduler.timesteps) == 100  # never set for sampling: still the training steps
    with pytest.raises(ValueError, match="sampler"):
        _tiny(sampler="euler")


def test_reobserve_rgb_adds_the_images_and_keeps_every_other_array(demos, rgb_demos) -> None:
    source, images = DemoDataset(demos), DemoDataset(rgb_demos)
    assert images.meta["obs_mode"] == "rgb" and images.meta["seeds"] == source.meta["seeds"]
    for index in range(len(source)):
        before, after = source.trajectory(index), images.trajectory(index)
        assert set(after.keys()) == set(before.keys()) - {"pointcloud", "point_labels"} | {"rgb"}
        rgb = after["rgb"]
        assert rgb.dtype == torch.uint8 and rgb.shape == (12, 2, 3, 128, 128)
        assert rgb.float().std() > 10 and not torch.equal(rgb[:, 0], rgb[:, 1])  # two different views
        for key in set(after.keys()) - {"rgb"}:  # the stored bytes, not just the values
            name = source.names[index]
            assert (rgb_demos / name / f"{key}.memmap").read_bytes() == (demos / name / f"{key}.memmap").read_bytes()


def test_training_on_demos_without_images_is_one_clear_error(demos, tmp_path, capsys) -> None:
    out = tmp_path / "dp" / "low"
    assert main(["train", "low", "--method", "dp", "--task", "pen", "--demos", str(demos), "--out", str(out),
                 "--steps", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no camera images" in err[0] and "demos reobserve" in err[0] and "--obs rgb" in err[0]
    assert not (out / "checkpoints").exists()


def test_dp_trains_and_evaluates_on_rendered_images_from_the_cli(rgb_demos, tmp_path) -> None:
    run = tmp_path / "dp"
    assert main(["train", "low", "--method", "dp", "--task", "pen", "--demos", str(rgb_demos), "--out",
                 str(run / "low"), "--steps", "1", "--batch-size", "2", "--json"]) == 0
    assert main(["eval", "--method", "dp", "--run", str(run), "--task", "pen", "--episodes", "2", "--max-steps",
                 "6", "--videos", "0", "--json"]) == 0
    info = json.loads((run / "eval_pen" / "eval_info.json").read_text())
    assert info["method"] == "dp" and [r["length"] for r in info["per_episode"]] == [6, 6]
    assert set(info["aggregated"]) >= {"pc_success", "stage_rates", "ci95"}
    assert np.isfinite(info["aggregated"]["avg_sum_reward"])
    # a dp run is no DP3 run, and it has no high level to evaluate as HP-Scratch
    assert main(["eval", "--method", "dp3", "--run", str(run), "--task", "pen", "--episodes", "1"]) == 2
    assert main(["eval", "--run", str(run), "--task", "pen", "--episodes", "1"]) == 2
