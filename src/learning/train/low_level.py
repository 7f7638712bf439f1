"""``dexcraft train low``: fit the goal-conditioned diffusion low level on a demo dataset."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from dexcraft_pb.demos.dataset import DemoDataset, subgoal_rule
from dexcraft_pb.errors import DexcraftError
from learning.data.windows import DemoWindows
from learning.policies.goal_diffusion import GoalDiffusionPolicy, GoalDiffusionPolicyConfig
from learning.train.trainer import TrainConfig, load_checkpoint, seed_everything, train

REQUIRED_KEYS = ("pointcloud", "point_labels", "hand_kp", "qpos", "qvel", "prev_target", "eef_pose")


def open_demos(path: str | Path, task: str | None, required_keys: tuple[str, ...] = REQUIRED_KEYS) -> DemoDataset:
    """A LEAP demo dataset of ``task`` holding ``required_keys``, or one clear error."""
    dataset = DemoDataset(path, required_keys=required_keys)
    if dataset.meta.get("hand") != "leap":
        raise DexcraftError(f"{path}: holds {dataset.meta.get('hand')!r}-hand demos; the policy needs 'leap'")
    if task is not None and dataset.meta.get("task") != task:
        raise DexcraftError(f"{path}: holds {dataset.meta.get('task')!r} demos, not {task!r}")
    if len(dataset) == 0:
        raise DexcraftError(f"{path}: the dataset holds no trajectories")
    return dataset


def train_low_level(task: str, demos: str | Path, out: str | Path, preset: str = "laptop", steps: int = 2000,
                    batch_size: int = 32, seed: int = 0, progress: bool = True,
                    stop_after: int | None = None, goal_noise: float = 0.0,
                    goal_rotation_noise_deg: float = 0.0, goal_noise_min_stage: int = 0,
                    scene_points: int | None = None, object_share: float = 0.0) -> dict[str, Any]:
    """``scene_points``: scene points per window (None: the preset's; 0: the whole cloud); ``object_share``:
    the share of them reserved for object points."""
    dataset = open_demos(demos, task)
    seed_everything(seed)
    policy_config = GoalDiffusionPolicyConfig(preset=preset, goal_noise=goal_noise,
                                              goal_rotation_noise_deg=goal_rotation_noise_deg,
                                              goal_noise_min_stage=goal_noise_min_stage, scene_points=scene_points,
                                              object_share=object_share)
    net = policy_config.network
    windows = DemoWindows(dataset, n_obs=net.n_obs_steps, horizon=net.horizon, batch_size=batch_size)
    policy = GoalDiffusionPolicy(policy_config)
    policy.fit_normalizers(windows.data)
    config = TrainConfig(steps=steps, lr=net.lr, betas=net.betas, weight_decay=net.weight_decay,
                         warmup_steps=min(net.warmup_steps, steps // 10), ema_max_decay=net.ema_max_decay,
                         checkpoint_every=max(steps // 10, 1), seed=seed)
    refuse_another_policy_config(out, policy_config)
    meta = {"name": f"train low {task}", "kind": "low", "task": task, "demos": str(demos),
            "num_demos": len(dataset), "subgoals": subgoal_rule(dataset.meta),
            "policy_config": policy_config.to_dict(), "batch_size": batch_size}
    summary = train(policy, windows.sample, config, out, run_meta=meta, progress=progress, stop_after=stop_after)
    summary["samples_per_s"] = round(summary["steps_per_s"] * batch_size, 1)
    return summary


def refuse_another_policy_config(out: str | Path, policy_config: Any) -> None:
    """Resuming must not change the policy (``--goal-noise``, ``--scene-points`` and the like); runs saved before
    a field existed compare with that field's default. ``policy_config``: either policy's config dataclass."""
    checkpoint = Path(out) / "checkpoints" / "last.pt"
    if not checkpoint.exists():
        return
    saved = json.loads(load_checkpoint(checkpoint)["meta"]).get("policy_config")
    if saved is not None and type(policy_config).from_dict(saved).to_dict() != policy_config.to_dict():
        raise DexcraftError(f"{out}: holds a run with another policy config; use a new --out")


def load_low_level(run: str | Path, task: str | None = None, use_ema: bool = True) -> GoalDiffusionPolicy:
    """The trained low level of a run folder (EMA weights by default); checks task and kind."""
    state = load_checkpoint(Path(run) / "checkpoints" / "last.pt")
    meta = json.loads(state["meta"])
    if meta.get("kind") != "low":
        raise DexcraftError(f"{run}: not a low-level run (kind {meta.get('kind')!r})")
    if task is not None and meta.get("task") != task:
        raise DexcraftError(f"{run}: trained on {meta.get('task')!r}, not {task!r}")
    policy = GoalDiffusionPolicy(GoalDiffusionPolicyConfig.from_dict(meta["policy_config"]))
    weights = state["ema"] if use_ema and state["ema"] else state["model"]
    try:
        policy.load_state_dict(weights)
    except RuntimeError as err:
        raise DexcraftError(f"{run}: checkpoint does not match its config ({str(err).splitlines()[0]})") from None
    policy.eval()
    return policy
