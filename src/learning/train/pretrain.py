"""``dexcraft pretrain``: train the canonical low level on G2D-Pretrain folders, through the one trainer.

The low level of ``hp_pretrain`` (``CanonicalDiffusionPolicy``, hand ``shadow``) learns from the shards' windows
(:class:`~learning.data.canonical.PretrainWindows`): the stored point clouds (re-rendered where a folder keeps
none), the stage-end keypoints ``goal_hand_kp`` as sub-goals, canonical states and 28-D actions. EMA, atomic
checkpoints, exact resume, the loss curve and the progress bar are the trainer's (``learning.train.trainer``).
``dexcraft train low --method hp_pretrain --init-from RUN`` fine-tunes the result. With ``zero_goal`` the goal
keypoints are zeroed (the DP3-PT baseline's pretraining), and ``--method dp3_pt`` fine-tunes that run instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from dexcraft_pb.pretrain.folder import TASK_NAME
from learning.data.canonical import PretrainWindows
from learning.policies.hp_pretrain.low import CanonicalDiffusionConfig, CanonicalDiffusionPolicy
from learning.train.distributed import check_batch_split, launched_ranks
from learning.train.run import level_config, refuse_another_policy_config
from learning.train.trainer import seed_everything, train

PRETRAIN_METHOD = "hp_pretrain"
ZERO_GOAL_PRETRAIN_METHOD = "dp3_pt"  # the method whose low level a goal-zeroed pretraining run initialises


def pretrain_low(data: Sequence[str | Path], out: str | Path, preset: str = "laptop", steps: int | None = None,
                 batch_size: int | None = None, seed: int = 0, progress: bool = True, stop_after: int | None = None,
                 overrides: dict[str, Any] | None = None, device: str | torch.device = "cpu",
                 amp: str = "off", zero_goal: bool = False) -> dict[str, Any]:
    """Pretrain (or resume) the canonical low level on the G2D-Pretrain folders ``data`` into ``out`` (on
    ``device``, in ``amp`` precision: ``learning.train.trainer.train``); ``zero_goal``: with its goal input zeroed
    (resuming a run of the other kind is refused, as any other change of the policy config)."""
    seed_everything(seed)  # the weights below are drawn from this seed
    config: CanonicalDiffusionConfig = level_config(CanonicalDiffusionPolicy, preset,
                                                    {**(overrides or {}), "hand": "shadow", "zero_goal": zero_goal})
    refuse_another_policy_config(out, config)
    assert config.training is not None and config.network is not None
    training = config.training.for_run(steps, batch_size, seed)
    check_batch_split(training.batch_size, launched_ranks())  # under torchrun: before the data is opened
    net = config.network
    sampler = PretrainWindows(data, n_obs=net.n_obs_steps, horizon=net.horizon, batch_size=training.batch_size)
    try:
        policy = CanonicalDiffusionPolicy(config)
        policy.prepare(sampler)
        method = ZERO_GOAL_PRETRAIN_METHOD if zero_goal else PRETRAIN_METHOD
        meta = {"name": "pretrain low", "kind": policy.kind, "method": method, "task": TASK_NAME,
                "hand": "shadow", "data": [str(d) for d in data], "num_trajectories": len(sampler),
                "num_frames": sampler.num_frames, "policy_config": config.to_dict(),
                "batch_size": training.batch_size}
        summary = train(policy, sampler.sample, training, out, run_meta=meta, progress=progress,
                        stop_after=stop_after, device=device, amp=amp)
    finally:
        sampler.close()
    summary["samples_per_s"] = round(summary["steps_per_s"] * training.batch_size, 1)
    return summary
