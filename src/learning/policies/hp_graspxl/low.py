"""The ``hp_graspxl`` low level: ``hp_pretrain``'s canonical low level whose fine-tuning loads the encoder only."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from learning.init_options import DEFAULT_NORMALIZER
from learning.policies.hp_pretrain.low import CanonicalDiffusionPolicy

# Appendix C.3: for GraspXL only the observation encoder is transferred; the decoder is re-initialised.
DEFAULT_GRASPXL_TRANSFER = "encoder"


class EncoderTransferDiffusionPolicy(CanonicalDiffusionPolicy):
    """The canonical low level (same network, data and rollout) with ``encoder`` as its default transfer."""

    def initialise_from(self, run: str | Path, transfer: str = DEFAULT_GRASPXL_TRANSFER,
                        normalizer: str = DEFAULT_NORMALIZER) -> dict[str, Any]:
        return super().initialise_from(run, transfer, normalizer)
