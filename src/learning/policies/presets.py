"""The two presets every policy config offers, and what the paper preset assumes to turn epochs into steps."""

from __future__ import annotations

from typing import Any

from learning.optim import TrainConfig

PRESETS = ("laptop", "paper")
# The paper trains for a number of epochs; its presets here train for that many passes over a 100-demo set of
# 200-step demonstrations (20000 frames; the six experts' demos run 150-280 steps).
PAPER_EPOCH_FRAMES = 100 * 200


def check_preset(preset: str) -> None:
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; presets: {', '.join(PRESETS)}")


def train_config_from_dict(data: dict[str, Any] | None) -> TrainConfig | None:
    """A stored ``training`` field back to a TrainConfig (None for runs saved before configs carried one)."""
    if data is None:
        return None
    return TrainConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})
