"""Configuration of the low-level policy (architecture and training); saved (as JSON) inside every checkpoint."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from learning.modules.act3d_encoder import Act3DEncoderConfig
from learning.modules.diffusion import GoalDiffusionConfig
from learning.optim import TrainConfig, steps_for_epochs
from learning.policies.presets import PAPER_EPOCH_FRAMES, PRESETS, check_preset, train_config_from_dict

LAPTOP_SCENE_POINTS = 256

# Training presets. Laptop: lr 1e-3 instead of the paper's 1e-4 — a 1.8 M-parameter network on a CPU budget;
# measured on pliers (100 demos, batch 64, 256 scene points): diffusion loss 0.0052 vs 0.0094 after 900 steps.
# 18000 steps at batch 64: pliers 22% at 9000 steps and 30% at 18000 (the loss was still falling at 9000).
# Paper (appendix B.2): AdamW lr 1e-4, weight decay 1e-6, batch 128, 500 epochs, cosine, 500 warm-up steps, EMA
# 0.9999; epochs become steps for a set of PAPER_EPOCH_FRAMES frames.
TRAINING = {
    "laptop": TrainConfig(steps=18000, batch_size=64, lr=1e-3, betas=(0.95, 0.999), weight_decay=1e-6,
                          warmup_steps=500, ema_max_decay=0.9999),
    "paper": TrainConfig(steps=steps_for_epochs(500, PAPER_EPOCH_FRAMES, 128), batch_size=128, lr=1e-4,
                         betas=(0.95, 0.999), weight_decay=1e-6, warmup_steps=500, ema_max_decay=0.9999),
}
# Network fields that older checkpoints stored inside the network config (they now live in ``training``).
_LEGACY_NETWORK_FIELDS = ("lr", "betas", "weight_decay", "warmup_steps", "ema_power", "ema_inv_gamma",
                          "ema_max_decay")


@dataclass
class GoalDiffusionPolicyConfig:
    """Attributes:
    preset: "laptop" (sized for 2 CPU cores, by measurement) or "paper" (the paper's hyperparameters).
    action_dim: 22 (LEAP) or 28 (canonical Shadow space, for pretraining and transfer).
    num_keypoints: 16, or 5 for the fingertip + palm ablation.
    use_point_labels: feed the one-hot [is_object, is_hand] point labels as per-point features.
    pointcloud_noise: std of Gaussian jitter added to training point clouds, m (augmentation).
    zero_goal: feed an all-zero goal (the DP3 baseline: same network, no sub-goal).
    goal_noise, goal_rotation_noise_deg: std of a random rigid motion of the training sub-goal (m, degrees), so
        the low level sees sub-goals that miss the demo's by as much as a learned high level's do.
    goal_noise_min_stage: perturb only the sub-goals of this task stage and later (``dexcraft_pb.keys.Stage``).
    scene_points: scene points the encoder sees per window, a random subset of the cloud (0: all of it;
        None: the preset's choice — laptop 256, paper 0).
    object_share: share of that subset reserved for object points (`random_point_subset`; 0: uniform).
    network: the diffusion network (built from the preset when None).
    training: optimiser, schedule, EMA, default steps and batch size (the preset's when None).
    """

    preset: str = "laptop"
    action_dim: int = 22
    num_keypoints: int = 16
    use_point_labels: bool = True
    pointcloud_noise: float = 0.002
    zero_goal: bool = False
    goal_noise: float = 0.0
    goal_rotation_noise_deg: float = 0.0
    goal_noise_min_stage: int = 0
    scene_points: int | None = None
    object_share: float = 0.0
    network: GoalDiffusionConfig | None = None
    training: TrainConfig | None = None

    def __post_init__(self) -> None:
        check_preset(self.preset)
        if self.scene_points is None:
            self.scene_points = LAPTOP_SCENE_POINTS if self.preset == "laptop" else 0
        if self.network is None:
            factory = GoalDiffusionConfig.laptop if self.preset == "laptop" else GoalDiffusionConfig.paper
            self.network = factory(action_dim=self.action_dim, num_keypoints=self.num_keypoints,
                                   point_feature_dim=2 if self.use_point_labels else 0)
            self.network.encoder.zero_goal = self.zero_goal
        if self.training is None:
            self.training = TRAINING[self.preset]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GoalDiffusionPolicyConfig:
        data = dict(data)
        net = {k: v for k, v in data.pop("network").items() if k not in _LEGACY_NETWORK_FIELDS}
        encoder = Act3DEncoderConfig(**{k: tuple(v) if isinstance(v, list) else v
                                        for k, v in net.pop("encoder").items()})
        network = GoalDiffusionConfig(encoder=encoder, **{k: tuple(v) if isinstance(v, list) else v
                                                          for k, v in net.items()})
        training = train_config_from_dict(data.pop("training", None))
        return cls(network=network, training=training, **data)


__all__ = ["PRESETS", "TRAINING", "GoalDiffusionPolicyConfig"]
