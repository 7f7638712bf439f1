"""Configuration of the high-level sub-goal policy; saved (as JSON) inside every checkpoint."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from learning.modules.pointnet2 import PointNet2Config
from learning.objectives.gmm_nll import PAPER_SIGMAS, PAPER_UNIFORM_WEIGHT

PRESETS = ("laptop", "paper")
LAPTOP_SCENE_POINTS = 512
# Per-point input features: one-hot [scene object, scene hand, current-hand keypoint].
N_POINT_FEATURES = 3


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
    """

    preset: str = "laptop"
    num_keypoints: int = 16
    sigmas: tuple[float, ...] = PAPER_SIGMAS
    uniform_weight: float = PAPER_UNIFORM_WEIGHT
    pointcloud_noise: float = 0.002
    backbone: PointNet2Config | None = None
    scene_points: int | None = None
    object_share: float = 0.0

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; presets: {', '.join(PRESETS)}")
        if self.scene_points is None:
            self.scene_points = LAPTOP_SCENE_POINTS if self.preset == "laptop" else 0
        if self.backbone is None:
            factory = PointNet2Config.laptop if self.preset == "laptop" else PointNet2Config.paper
            self.backbone = factory(in_features=N_POINT_FEATURES)
        self.sigmas = tuple(self.sigmas)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SubgoalPolicyConfig:
        data = dict(data)
        backbone = PointNet2Config(**{k: _tuples(v) for k, v in data.pop("backbone").items()})
        return cls(backbone=backbone, **{k: _tuples(v) for k, v in data.items()})


def _tuples(value: Any) -> Any:
    """JSON lists back to (nested) tuples, as the frozen configs declare them."""
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    return value
