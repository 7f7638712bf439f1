"""Initialising a canonical low level from a pretraining run: ``--init-from RUN --transfer full|encoder``.

``full`` loads the whole pretrained network (observation encoder and diffusion decoder); ``encoder`` loads only
the observation encoder and keeps the decoder as freshly initialised (appendix C.3, the GraspXL protocol). The
normalisers are the task data's (``normalizer="task"``, the default: a LEAP task's joint ranges are not the
Shadow grasps') or the pretraining run's (``"pretrain"``). The EMA weights are loaded where the run kept them
(they are what the pretrained policy acts with). What was loaded from where goes into the new run's metadata.
A goal-zeroed low level (``dp3_pt``) loads only a goal-zeroed pretraining run (``dexcraft pretrain --zero-goal``),
a goal-conditioned one only a goal-conditioned run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from dexcraft_pb.errors import DexcraftError
from learning.checkpoints import checkpoint_meta, checkpoint_path, file_digest, load_checkpoint
from learning.init_options import DEFAULT_NORMALIZER, DEFAULT_TRANSFER, NORMALIZERS, TRANSFERS
from learning.policies.hp_pretrain.low import CanonicalDiffusionConfig, CanonicalDiffusionPolicy

# state_dict prefixes each choice loads
_TRANSFER_PREFIXES = {"full": ("net.",), "encoder": ("net.encoder.",)}
_NORMALIZER_PREFIXES = ("action_norm.", "state_norm.")


def pretrained_weights(run: str | Path, config: CanonicalDiffusionConfig) -> tuple[dict[str, torch.Tensor], dict]:
    """(weights, record) of a canonical low-level run whose network matches ``config``'s, or one clear error."""
    path = checkpoint_path(run)
    if not path.is_file():
        raise DexcraftError(f"--init-from {run}: no trained run there (expected {path})")
    state = load_checkpoint(path)
    meta = checkpoint_meta(state)
    saved = meta.get("policy_config")
    if meta.get("kind") != "low" or saved is None:
        raise DexcraftError(f"--init-from {run}: not a low-level run (kind {meta.get('kind')!r})")
    try:
        source = CanonicalDiffusionConfig.from_dict(saved)
    except (TypeError, ValueError) as err:
        raise DexcraftError(f"--init-from {run}: not a canonical (28-D) low level ({err})") from None
    if source.zero_goal != config.zero_goal:  # the goal input is the one difference a user names by method
        raise DexcraftError(f"--init-from {run}: " + (
            "pretrained with its goal zeroed (dexcraft pretrain --zero-goal), but this low level reads its sub-goal"
            if source.zero_goal else "a goal-conditioned pretraining run, but this low level has its goal zeroed "
                                     "(pretrain it with dexcraft pretrain --zero-goal)"))
    if source.architecture() != config.architecture():
        differ = sorted(k for k, v in config.architecture().items() if source.architecture().get(k) != v)
        raise DexcraftError(f"--init-from {run}: another architecture (differs in {', '.join(differ)}; "
                            f"pretrained with --config {source.preset}, this run uses --config {config.preset})")
    use_ema = bool(state.get("ema"))
    record = {"run": str(run), "checkpoint": str(path), "checkpoint_sha256": file_digest(path),
              "step": int(state["step"]), "weights": "ema" if use_ema else "model",
              "source_task": meta.get("task"), "source_hand": saved.get("hand")}
    return (state["ema"] if use_ema else state["model"]), record


def initialise_from(policy: CanonicalDiffusionPolicy, run: str | Path, transfer: str = DEFAULT_TRANSFER,
                    normalizer: str = DEFAULT_NORMALIZER) -> dict[str, Any]:
    """Copy the pretrained tensors ``transfer`` and ``normalizer`` select into ``policy``; returns the record."""
    if transfer not in TRANSFERS:
        raise DexcraftError(f"unknown transfer {transfer!r}; transfers: {', '.join(TRANSFERS)}")
    if normalizer not in NORMALIZERS:
        raise DexcraftError(f"unknown normalizer {normalizer!r}; choices: {', '.join(NORMALIZERS)}")
    weights, record = pretrained_weights(run, policy.config)
    prefixes = _TRANSFER_PREFIXES[transfer] + (_NORMALIZER_PREFIXES if normalizer == "pretrain" else ())
    own = policy.state_dict()
    chosen = {k: v for k, v in weights.items() if k.startswith(prefixes)}
    missing = sorted(k for k in own if k.startswith(prefixes) and k not in chosen)
    wrong = sorted(k for k, v in chosen.items() if k not in own or own[k].shape != v.shape)
    if missing or wrong:
        first = (missing or wrong)[0]
        raise DexcraftError(f"--init-from {run}: the checkpoint does not fit this network ({len(missing)} tensors "
                            f"missing, {len(wrong)} of another shape, e.g. {first})")
    with torch.no_grad():
        for key, value in chosen.items():
            own[key].copy_(value)
    return {**record, "transfer": transfer, "normalizer": normalizer, "loaded_tensors": len(chosen)}
