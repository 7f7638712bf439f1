"""Configuration of the low-level policy; saved (as JSON) inside every checkpoint."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from learning.modules.act3d_encoder import Act3DEncoderConfig
from learning.modules.diffusion import GoalDiffusionConfig

PRESETS = ("laptop", "paper")
LAPTOP_SCENE_POINTS = 256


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
    goal_noise_min_stage: perturb only the sub-goals of this task stage and later (0 grasp, 1 align, 2 trigger).
    scene_points: scene points the encoder sees per window, a random subset of the cloud (0: all of it;
        None: the preset's choice — laptop 256, paper 0).
    object_share: share of that subset reserved for object points (`random_point_subset`; 0: uniform).
    network: the diffusion network (built from the preset when None).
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

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; presets: {', '.join(PRESETS)}")
        if self.scene_points is None:
            self.scene_points = LAPTOP_SCENE_POINTS if self.preset == "laptop" else 0
        if self.network is None:
            factory = GoalDiffusionConfig.laptop if self.preset == "laptop" else GoalDiffusionConfig.paper
            self.network = factory(action_dim=self.action_dim, num_keypoints=self.num_keypoints,
                                   point_feature_dim=2 if self.use_point_labels else 0)
            self.network.encoder.zero_goal = self.zero_goal

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GoalDiffusionPolicyConfig:
        data = dict(data)
        net = dict(data.pop("network"))
        encoder = Act3DEncoderConfig(**{k: tuple(v) if isinstance(v, list) else v
                                        for k, v in net.pop("encoder").items()})
        network = GoalDiffusionConfig(encoder=encoder, **{k: tuple(v) if isinstance(v, list) else v
                                                          for k, v in net.items()})
        return cls(network=network, **data)
