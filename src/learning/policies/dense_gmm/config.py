"""Configuration of the high-level sub-goal policy (architecture and training); saved (as JSON) in checkpoints."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from learning.modules.pointnet2 import PointNet2Config
from learning.objectives.gmm_nll import PAPER_SIGMAS, PAPER_UNIFORM_WEIGHT
from learning.optim import TrainConfig, steps_for_epochs
from learning.policies.presets import PAPER_EPOCH_FRAMES, PRESETS, check_preset, train_config_from_dict

LAPTOP_SCENE_POINTS = 512
# Per-point input features: one-hot [scene object, scene hand, current-hand keypoint].
N_POINT_FEATURES = 3

# Training presets; neither uses an EMA (the GMM head is evaluated with its last weights). Laptop: AdamW lr 1e-3,
# gradient norm clipped to 1, 100 warm-up steps, batch 16, 16000 steps (the held-out sub-goal error of spray
# bottle's align stage drops from 6.1 to 4.7 cm between 8000 and 16000 steps; `dexcraft eval-subgoals`).
# Paper (appendix B.1): AdamW lr 3e-4, batch 32, 50 epochs (steps for a set of PAPER_EPOCH_FRAMES frames); the
# paper gives no warm-up or clipping, so those stay the laptop's.
TRAINING = {
    "laptop": TrainConfig(steps=16000, batch_size=16, lr=1e-3, warmup_steps=100, ema_max_decay=0.0, grad_clip=1.0),
    "paper": TrainConfig(steps=steps_for_epochs(50, PAPER_EPOCH_FRAMES, 32), batch_size=32, lr=3e-4,
                         warmup_steps=100, ema_max_decay=0.0, grad_clip=1.0),
}


@dataclass
class SubgoalPolicyConfig:
    """Attributes:
    preset: "laptop" (measured to fit 2 CPU cores) or "paper" (the paper's PointNet++ MSG table).
    num_keypoints: 16, or 5 for the fingertip + palm ablation.
    sigmas, uniform_weight: the multi-sigma NLL (paper: 0.01 … 0.5 m, 0.1).
    pointcloud_noise: std of Gaussian jitter on training clouds, m.
    backbone: PointNet++ configuration (built from the preset when None).
    scene_points: scene points fed to the backbone per call, a random subset of the cloud (0: all of it;
        None: the preset's choice — laptop 512, paper 0).
    object_share: share of that subset reserved for object points (`random_point_subset`; 0: uniform).
    training: optimiser, schedule, default steps and batch size (the preset's when None).
    """

    preset: str = "laptop"
    num_keypoints: int = 16
    sigmas: tuple[float, ...] = PAPER_SIGMAS
    uniform_weight: float = PAPER_UNIFORM_WEIGHT
    pointcloud_noise: float = 0.002
    backbone: PointNet2Config | None = None
    scene_points: int | None = None
    object_share: float = 0.0
    training: TrainConfig | None = None

    def __post_init__(self) -> None:
        check_preset(self.preset)
        if self.scene_points is None:
            self.scene_points = LAPTOP_SCENE_POINTS if self.preset == "laptop" else 0
        if self.backbone is None:
            factory = PointNet2Config.laptop if self.preset == "laptop" else PointNet2Config.paper
            self.backbone = factory(in_features=N_POINT_FEATURES)
        self.sigmas = tuple(self.sigmas)
        if self.training is None:
            self.training = TRAINING[self.preset]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SubgoalPolicyConfig:
        data = dict(data)
        backbone = PointNet2Config(**{k: _tuples(v) for k, v in data.pop("backbone").items()})
        training = train_config_from_dict(data.pop("training", None))
        return cls(backbone=backbone, training=training, **{k: _tuples(v) for k, v in data.items()})


def _tuples(value: Any) -> Any:
    """JSON lists back to (nested) tuples, as the frozen configs declare them."""
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    return value


__all__ = ["PRESETS", "TRAINING", "SubgoalPolicyConfig"]
