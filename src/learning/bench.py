"""Learning benchmarks behind ``dexcraft bench policy|train`` (figures, never CI assertions)."""

from __future__ import annotations

import dataclasses
from typing import Any

from dexcraft_pb.benchmarks import machine_info
from dexcraft_pb.keys import N_POINTS
from learning.modules.pointnet2 import bench_high_level
from learning.policies.dense_gmm import SubgoalPolicyConfig
from learning.policies.goal_diffusion import GoalDiffusionPolicyConfig


def bench_policy(preset: str = "laptop", repeats: int = 10) -> dict[str, Any]:
    """One-core latency: a high-level call, a low-level call (DDIM 10) and one action chunk (both)."""
    from learning.modules.diffusion import bench_low_level

    high_cfg = SubgoalPolicyConfig(preset=preset)
    low_cfg = GoalDiffusionPolicyConfig(preset=preset)
    # The backbone benchmark feeds 2 one-hot channels; the policy's third (keypoint) channel costs nothing.
    # Both levels see the preset's scene-point subset, as the policies do (0: the whole 1024-point cloud).
    high = bench_high_level(dataclasses.replace(high_cfg.backbone, in_features=2), batch=1, threads=1,
                            repeats=repeats, num_scene=high_cfg.scene_points or N_POINTS)
    low = bench_low_level(low_cfg.network, threads=1, repeats=repeats, num_points=low_cfg.scene_points or N_POINTS)
    n_action = low_cfg.network.n_action_steps
    chunk = high["ms_per_forward"] + low["chunk_ms"]
    return {"config": preset, "high_ms": round(high["ms_per_forward"], 2), "low_ms": round(low["chunk_ms"], 2),
            "chunk_ms": round(chunk, 2), "actions_per_chunk": n_action,
            "policy_ms_per_step": round(chunk / n_action, 2), "high_params": high["params"],
            "low_params": low["params"], "machine": {**machine_info(), "torch_threads": 1}}


def bench_train(preset: str = "laptop", low_batch_size: int = 64, high_batch_size: int = 16, repeats: int = 5,
                threads: int = 1) -> dict[str, Any]:
    """Training throughput (samples/s) of the low level and the high level on random inputs.

    The default batch sizes are those `dexcraft train` uses, so the figures match a real training run.
    """
    from learning.modules.diffusion import bench_low_level

    low_cfg = GoalDiffusionPolicyConfig(preset=preset)
    high_cfg = SubgoalPolicyConfig(preset=preset)
    low = bench_low_level(low_cfg.network, threads=threads, repeats=2, train_batch_size=low_batch_size,
                          train_repeats=repeats, num_points=low_cfg.scene_points or N_POINTS)
    high_batch = high_batch_size
    high = bench_high_level(dataclasses.replace(high_cfg.backbone, in_features=2), batch=1, threads=threads,
                            repeats=2, train_batches=(high_batch,), num_scene=high_cfg.scene_points or N_POINTS)
    return {"config": preset, "batch_size": low_batch_size, "samples_per_s": round(low["train_samples_per_s"], 1),
            "low_samples_per_s": round(low["train_samples_per_s"], 1),
            "high_samples_per_s": round(high[f"train_samples_per_s_b{high_batch}"], 1), "high_batch_size": high_batch,
            "threads": threads, "machine": machine_info()}
