"""The choices of ``--transfer`` and ``--normalizer`` (``dexcraft train --init-from``), importable without torch."""

from __future__ import annotations

from typing import Final

# full: the whole pretrained network; encoder: the observation encoder only, the diffusion decoder re-initialised.
TRANSFERS: Final[tuple[str, ...]] = ("full", "encoder")
# task: normalisers fitted on the task demos; pretrain: the pretraining run's.
NORMALIZERS: Final[tuple[str, ...]] = ("task", "pretrain")
DEFAULT_TRANSFER: Final[str] = "full"
DEFAULT_NORMALIZER: Final[str] = "task"
