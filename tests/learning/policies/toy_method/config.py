"""The toy method's config: no architecture to speak of, only the training preset."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from learning.optim import TrainConfig
from learning.policies.presets import check_preset, train_config_from_dict

TRAINING = {"laptop": TrainConfig(steps=20, batch_size=8, lr=1e-2, warmup_steps=0, ema_max_decay=0.0),
            "paper": TrainConfig(steps=40, batch_size=16, lr=1e-2, warmup_steps=0, ema_max_decay=0.0)}


@dataclass
class ToyConfig:
    """Attributes: preset ("laptop" or "paper"); training (the preset's when None)."""

    preset: str = "laptop"
    training: TrainConfig | None = None

    def __post_init__(self) -> None:
        check_preset(self.preset)
        if self.training is None:
            self.training = TRAINING[self.preset]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ToyConfig:
        data = dict(data)
        return cls(training=train_config_from_dict(data.pop("training", None)), **data)
