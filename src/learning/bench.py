"""Learning benchmarks behind ``dexcraft bench policy|train`` (figures, never CI assertions).

The policy benchmarks time the networks on random inputs of the real shapes, with the optimiser the trainer
builds for the preset (``learning.optim``), so a figure here is what a training run gets. On CUDA every timed
call waits for the GPU (``torch.cuda.synchronize``) before its clock stops.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import Tensor

from dexcraft_pb.benchmarks import machine_info, median_ms
from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.keys import N_POINTS
from learning.device import autocast, backward_step, check_amp, grad_scaler, synchronize
from learning.modules.dense_gmm import DenseGMMHead, DenseGMMNet
from learning.modules.diffusion import GoalConditionedDiffusion, GoalDiffusionConfig
from learning.modules.pointnet2 import PointNet2Config, PointNet2MSG
from learning.objectives.gmm_nll import high_level_gmm_loss
from learning.optim import TrainConfig, make_optimizer


def _method_configs(method: str, preset: str) -> dict[str, Any]:
    """The configs of ``method``'s levels for ``preset``, as ``dexcraft train`` builds them, for the levels these
    benchmarks can time (high: the dense GMM, low: the goal diffusion, or subclasses of them: Cond-5's 5
    keypoints, the canonical 28-D space of hp_pretrain, DP3's zeroed goal)."""
    from learning.policies.dense_gmm import SubgoalPolicy
    from learning.policies.goal_diffusion import GoalDiffusionPolicy
    from learning.policies.registry import get_method

    timed = {"high": SubgoalPolicy, "low": GoalDiffusionPolicy}
    levels = get_method(method).levels
    unknown = sorted(name for name, cls in levels.items() if not issubclass(cls, timed.get(name, ())))
    if unknown or "low" not in levels:
        raise DexcraftError(f"method {method!r}: no benchmark for its {', '.join(unknown) or 'levels'}")
    return {name: cls.config_class(preset=preset) for name, cls in levels.items()}


def _synced(fn: Callable[[], object], device: torch.device) -> Callable[[], None]:
    """``fn`` and a wait for the device, so a timer around it measures the GPU's work too."""

    def run() -> None:
        fn()
        synchronize(device)

    return run


def bench_policy(preset: str = "laptop", repeats: int = 10, method: str = "hp_scratch",
                 device: str | torch.device = "cpu") -> dict[str, Any]:
    """One-core latency of ``method``'s levels on ``device``: a high-level call, a low-level call (DDIM 10) and
    one action chunk (every level of the method once)."""
    levels = _method_configs(method, preset)
    device = torch.device(device)
    low_cfg, high_cfg = levels["low"], levels.get("high")
    keypoints = low_cfg.num_keypoints
    figures: dict[str, Any] = {"method": method, "config": preset, "num_keypoints": keypoints,
                               "action_dim": low_cfg.network.action_dim}
    chunk = 0.0
    if "high" in levels:
        # The backbone benchmark feeds 2 one-hot channels; the policy's third (keypoint) channel costs nothing.
        # Both levels see the preset's scene-point subset, as the policies do (0: the whole 1024-point cloud).
        high = bench_high_level(dataclasses.replace(high_cfg.backbone, in_features=2), batch=1, threads=1,
                                repeats=repeats, num_scene=high_cfg.scene_points or N_POINTS,
                                num_keypoints=keypoints, device=device)
        figures.update(high_ms=round(high["ms_per_forward"], 2), high_params=high["params"])
        chunk += high["ms_per_forward"]
    low = bench_low_level(low_cfg.network, threads=1, repeats=repeats, num_points=low_cfg.scene_points or N_POINTS,
                          device=device)
    n_action = low_cfg.network.n_action_steps
    chunk += low["chunk_ms"]
    figures.update(low_ms=round(low["chunk_ms"], 2), low_params=low["params"], chunk_ms=round(chunk, 2),
                   actions_per_chunk=n_action, policy_ms_per_step=round(chunk / n_action, 2),
                   device=str(device), machine={**machine_info(), "torch_threads": 1})
    return figures


def bench_train(preset: str = "laptop", low_batch_size: int | None = None, high_batch_size: int | None = None,
                repeats: int = 5, threads: int = 1, method: str = "hp_scratch", device: str | torch.device = "cpu",
                amp: str = "off") -> dict[str, Any]:
    """Training throughput (samples/s) of ``method``'s levels on random inputs (``samples_per_s``: the low level),
    on ``device`` with ``amp`` mixed precision (``learning.device``).

    The default batch sizes (None) are the preset's, those `dexcraft train` uses, so the figures match a real
    training run; the optimiser is the one the trainer builds for the preset.
    """
    levels = _method_configs(method, preset)
    device = torch.device(device)
    check_amp(amp, device)
    low_cfg, high_cfg = levels["low"], levels.get("high")
    keypoints = low_cfg.num_keypoints
    low_batch_size = low_batch_size or low_cfg.training.batch_size
    low = bench_low_level(low_cfg.network, threads=threads, repeats=2, train_batch_size=low_batch_size,
                          train_repeats=repeats, num_points=low_cfg.scene_points or N_POINTS,
                          training=low_cfg.training, device=device, amp=amp)
    figures: dict[str, Any] = {"method": method, "config": preset, "num_keypoints": keypoints,
                               "device": str(device), "amp": amp,
                               "batch_size": low_batch_size,
                               "samples_per_s": round(low["train_samples_per_s"], 1),
                               "low_samples_per_s": round(low["train_samples_per_s"], 1)}
    if "high" in levels:
        high_batch = high_batch_size or high_cfg.training.batch_size
        high = bench_high_level(dataclasses.replace(high_cfg.backbone, in_features=2), batch=1, threads=threads,
                                repeats=2, train_batches=(high_batch,), num_scene=high_cfg.scene_points or N_POINTS,
                                num_keypoints=keypoints, training=high_cfg.training, device=device, amp=amp)
        figures.update(high_samples_per_s=round(high[f"train_samples_per_s_b{high_batch}"], 1),
                       high_batch_size=high_batch)
    figures.update(threads=threads, machine=machine_info())
    return figures


def _synthetic_batch(
    config: GoalDiffusionConfig, batch: int, num_points: int, seed: int
) -> dict[str, Tensor]:
    """Random inputs of the right shapes and plausible metric ranges (a 0.5 m workspace)."""
    g = torch.Generator().manual_seed(seed)
    c, To = config.encoder, config.n_obs_steps
    out = {
        "pointcloud": torch.rand(batch, To, num_points, 3, generator=g) * 0.5,
        "hand_kp": torch.rand(batch, To, c.num_keypoints, 3, generator=g) * 0.5,
        "goal_hand_kp": torch.rand(batch, c.num_keypoints, 3, generator=g) * 0.5,
        "state": torch.randn(batch, To, c.state_dim, generator=g),
    }
    if c.point_feature_dim:
        out["point_features"] = torch.rand(batch, To, num_points, c.point_feature_dim, generator=g)
    return out


def bench_low_level(
    config: GoalDiffusionConfig,
    threads: int = 1,
    num_points: int = 1024,
    repeats: int = 10,
    train_batch_size: int = 0,
    train_repeats: int = 5,
    seed: int = 0,
    training: TrainConfig | None = None,
    device: torch.device | None = None,
    amp: str = "off",
) -> dict[str, float]:
    """Time one low-level policy call on ``device`` (the CPU by default; medians over ``repeats``, after warm-up).

    Args:
        config: network to build (random weights).
        threads: torch intra-op threads during the measurement (restored afterwards).
        num_points: scene points per observation step.
        repeats: timed repetitions per figure.
        train_batch_size: when > 0, also time training steps (loss, backward, AdamW step) at this batch size.
        train_repeats: timed training steps.
        seed: seed of the weights and inputs.
        training: the optimiser settings to time (the ones ``dexcraft train`` uses for the preset).
        device: where the network and inputs are (random numbers are drawn on the CPU, as in training).
        amp: mixed precision of the timed training steps (``learning.device.autocast``).

    Returns:
        ``params`` (total), ``encoder_params``, ``unet_params``, ``encoder_ms`` (batch 1, To steps),
        ``unet_ms`` (one denoising pass, condition term precomputed), ``chunk_ms`` (encoder once + all DDIM
        steps, batch 1), ``threads``, and with training ``train_step_ms`` and ``train_samples_per_s``.
    """
    device = torch.device(device or "cpu")
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        with torch.random.fork_rng(devices=[]):  # seeded weights without disturbing the caller's global RNG
            torch.manual_seed(seed)
            model = GoalConditionedDiffusion(config).eval().to(device)
        obs = {k: v.to(device) for k, v in _synthetic_batch(config, 1, num_points, seed).items()}
        gen = torch.Generator().manual_seed(seed)
        with torch.no_grad():
            cond_film = model.unet.condition_film(model.encode(**obs))
            x = torch.randn(1, config.horizon, config.action_dim).to(device)
            t = torch.tensor([config.num_train_timesteps - 1], device=device)
            result: dict[str, float] = {
                "params": float(sum(p.numel() for p in model.parameters())),
                "encoder_params": float(sum(p.numel() for p in model.encoder.parameters())),
                "unet_params": float(sum(p.numel() for p in model.unet.parameters())),
                "threads": float(threads),
                "encoder_ms": median_ms(_synced(lambda: model.encode(**obs), device), repeats, 2),
                "unet_ms": median_ms(_synced(lambda: model.unet.denoise(x, t, cond_film), device), repeats, 2),
                "chunk_ms": median_ms(_synced(lambda: model.sample_actions(**obs, generator=gen), device), repeats, 2),
            }
        if train_batch_size > 0:
            model.train()
            synthetic = _synthetic_batch(config, train_batch_size, num_points, seed + 1)
            batch = {k: v.to(device) for k, v in synthetic.items()}
            action = torch.rand(train_batch_size, config.horizon, config.action_dim, generator=gen) * 2 - 1
            action = action.to(device)
            optimizer = make_optimizer(model, training or TrainConfig())
            scaler = grad_scaler(device, amp)

            def train_step() -> None:
                optimizer.zero_grad(set_to_none=True)
                with autocast(device, amp):
                    loss = model.compute_loss(action, **batch, generator=gen)
                backward_step(loss, model, optimizer, scaler)

            step_ms = median_ms(_synced(train_step, device), train_repeats, 1)
            result["train_step_ms"] = step_ms
            result["train_samples_per_s"] = train_batch_size / (step_ms / 1e3)
        return result
    finally:
        torch.set_num_threads(previous_threads)


def _toy_high_level_input(
    batch: int, num_scene: int, num_hand: int, generator: torch.Generator
) -> tuple[Tensor, Tensor]:
    """Random tabletop-sized input: ``xyz`` ``B,N,3`` in a 0.3 m cube, one-hot [scene, hand] ``B,N,2``."""
    xyz = torch.rand(batch, num_scene + num_hand, 3, generator=generator) * 0.3
    labels = torch.zeros(batch, num_scene + num_hand, 2)
    labels[:, :num_scene, 0] = 1.0
    labels[:, num_scene:, 1] = 1.0
    return xyz, labels


def bench_high_level(
    config: PointNet2Config,
    batch: int = 1,
    threads: int = 1,
    num_scene: int = 1024,
    num_keypoints: int = 16,
    repeats: int = 10,
    train_batches: Sequence[int] = (),
    training: TrainConfig | None = None,
    device: torch.device | None = None,
    amp: str = "off",
) -> dict[str, float]:
    """Time the high-level network (backbone + dense GMM head) on random 1024 + 16 point inputs.

    Args:
        config: backbone architecture.
        batch: batch size of the timed inference forward (eval mode, no grad).
        threads: torch intra-op threads during the measurement (restored afterwards, as is the global RNG).
        num_scene: scene points; ``num_keypoints`` hand keypoints are appended (and predicted).
        repeats: timed repetitions (median reported) after one warm-up call.
        train_batches: optional batch sizes for which to time a full training step (forward, GMM loss over the
            paper's five sigmas, backward, AdamW step).
        training: the optimiser settings to time (the ones ``dexcraft train`` uses for the preset).
        device: where the network and inputs are (the CPU by default).
        amp: mixed precision of the timed training steps (``learning.device.autocast``).

    Returns:
        ``{"ms_per_forward", "params", "batch", "threads", "num_points"}`` plus, per training batch size b,
        ``"train_samples_per_s_b{b}"``.
    """
    device = torch.device(device or "cpu")
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        with torch.random.fork_rng(devices=[]):  # seeded init without touching the caller's RNG
            torch.manual_seed(0)
            gen = torch.Generator().manual_seed(0)
            net = DenseGMMNet(PointNet2MSG(config), DenseGMMHead(config.out_dim, num_keypoints)).to(device)
            params = sum(p.numel() for p in net.parameters())
            xyz, labels = (t.to(device) for t in _toy_high_level_input(batch, num_scene, num_keypoints, gen))
            net.eval()
            times = []
            with torch.no_grad():
                net(xyz, labels)
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    net(xyz, labels)
                    synchronize(device)
                    times.append(time.perf_counter() - t0)
            out = {
                "ms_per_forward": 1e3 * statistics.median(times),
                "params": params,
                "batch": batch,
                "threads": threads,
                "num_points": num_scene + num_keypoints,
            }
            net.train()
            opt = make_optimizer(net, training or TrainConfig())
            scaler = grad_scaler(device, amp)
            for b in train_batches:
                xyz_t, labels_t = (t.to(device) for t in _toy_high_level_input(b, num_scene, num_keypoints, gen))
                target = (torch.rand(b, num_keypoints, 3, generator=gen) * 0.3).to(device)
                step_times = []
                for i in range(max(2, repeats // 3) + 1):
                    t0 = time.perf_counter()
                    with autocast(device, amp):
                        means, logits = net(xyz_t, labels_t)
                        loss = high_level_gmm_loss(means, logits, target)
                    opt.zero_grad(set_to_none=True)
                    backward_step(loss, net, opt, scaler)
                    synchronize(device)
                    if i > 0:  # first step is warm-up (allocator, AdamW state)
                        step_times.append(time.perf_counter() - t0)
                out[f"train_samples_per_s_b{b}"] = b / statistics.median(step_times)
            return out
    finally:
        torch.set_num_threads(previous_threads)
