"""``dexcraft train high``: fit the dense-GMM sub-goal predictor on the frames of a demo dataset."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer

from dexcraft_pb.demos.dataset import subgoal_rule
from dexcraft_pb.errors import DexcraftError
from learning.data.keys import GOAL_HAND_KP
from learning.policies.dense_gmm import SubgoalPolicy, SubgoalPolicyConfig
from learning.train.low_level import open_demos, refuse_another_policy_config
from learning.train.trainer import TrainConfig, load_checkpoint, seed_everything, train

HIGH_KEYS = ("pointcloud", "point_labels", "hand_kp", GOAL_HAND_KP)


def frame_buffer(frames: TensorDict, batch_size: int) -> TensorDictReplayBuffer:
    """Single frames drawn uniformly (the high level sees one observation, not a window)."""
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(frames.batch_size[0]), sampler=RandomSampler(),
                                    batch_size=batch_size)
    buffer.extend(frames)
    return buffer


def train_high_level(task: str, demos: str | Path, out: str | Path, preset: str = "laptop", steps: int = 2000,
                     batch_size: int = 16, seed: int = 0, lr: float = 1e-3, progress: bool = True,
                     stop_after: int | None = None, scene_points: int | None = None,
                     object_share: float = 0.0) -> dict[str, Any]:
    """``scene_points``: scene points per frame (None: the preset's; 0: the whole cloud); ``object_share``: the
    share of them reserved for object points."""
    dataset = open_demos(demos, task)
    seed_everything(seed)
    frames = torch.cat([td.select(*HIGH_KEYS) for td in dataset], dim=0)
    buffer = frame_buffer(frames, batch_size)
    policy_config = SubgoalPolicyConfig(preset=preset, scene_points=scene_points, object_share=object_share)
    refuse_another_policy_config(out, policy_config)
    policy = SubgoalPolicy(policy_config)
    config = TrainConfig(steps=steps, lr=lr, warmup_steps=min(100, steps // 10), ema_max_decay=0.0,
                         checkpoint_every=max(steps // 10, 1), seed=seed, grad_clip=1.0)
    meta = {"name": f"train high {task}", "kind": "high", "task": task, "demos": str(demos),
            "num_demos": len(dataset), "subgoals": subgoal_rule(dataset.meta),
            "policy_config": policy_config.to_dict(), "batch_size": batch_size}
    summary = train(policy, buffer.sample, config, out, run_meta=meta, progress=progress, stop_after=stop_after)
    summary["samples_per_s"] = round(summary["steps_per_s"] * batch_size, 1)
    return summary


def load_high_level(run: str | Path, task: str | None = None) -> SubgoalPolicy:
    state = load_checkpoint(Path(run) / "checkpoints" / "last.pt")
    meta = json.loads(state["meta"])
    if meta.get("kind") != "high":
        raise DexcraftError(f"{run}: not a high-level run (kind {meta.get('kind')!r})")
    if task is not None and meta.get("task") != task:
        raise DexcraftError(f"{run}: trained on {meta.get('task')!r}, not {task!r}")
    policy = SubgoalPolicy(SubgoalPolicyConfig.from_dict(meta["policy_config"]))
    try:
        policy.load_state_dict(state["model"])
    except RuntimeError as err:
        raise DexcraftError(f"{run}: checkpoint does not match its config ({str(err).splitlines()[0]})") from None
    return policy.eval()
