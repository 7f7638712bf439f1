"""LEAP <-> canonical Shadow space (paper Table 9): a fixed, parameter-free embedding.

A 22-D LEAP vector (6 end-effector + 16 LEAP joints, paper order) becomes a 28-D canonical vector (6 end
effector + 22 Shadow joints, Dexonomy order): the end-effector part is copied, LEAP joint i goes to Shadow
slot ``LEAP_TO_SHADOW_SLOTS[i]``, every other Shadow slot is zero. The reverse reads those slots back.
Works on numpy arrays and torch tensors with any leading batch shape.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import torch

from dexcraft_pb.robots.joint_orders import EEF_DIM, LEAP_ACTION_DIM, LEAP_TO_SHADOW_SLOTS, SHADOW_ACTION_DIM

Array = TypeVar("Array", np.ndarray, torch.Tensor)

# Column of the 28-D canonical vector that each column of the 22-D LEAP vector lands in.
LEAP_TO_CANONICAL_COLUMNS: tuple[int, ...] = tuple(range(EEF_DIM)) + tuple(EEF_DIM + s for s in LEAP_TO_SHADOW_SLOTS)


def _check_last_dim(x: Array, dim: int, what: str) -> None:
    if x.shape[-1] != dim:
        raise ValueError(f"{what} must have last dimension {dim}, got shape {tuple(x.shape)}")


def leap_to_shadow(x: Array) -> Array:
    """(..., 22) LEAP action/state -> (..., 28) canonical Shadow vector, unused slots zero."""
    _check_last_dim(x, LEAP_ACTION_DIM, "LEAP vector")
    cols = list(LEAP_TO_CANONICAL_COLUMNS)
    if isinstance(x, torch.Tensor):
        out = x.new_zeros((*x.shape[:-1], SHADOW_ACTION_DIM))
    else:
        out = np.zeros((*x.shape[:-1], SHADOW_ACTION_DIM), dtype=x.dtype)
    out[..., cols] = x
    return out


def shadow_to_leap(x: Array) -> Array:
    """(..., 28) canonical Shadow vector -> (..., 22) LEAP vector (the slots LEAP uses)."""
    _check_last_dim(x, SHADOW_ACTION_DIM, "canonical Shadow vector")
    return x[..., list(LEAP_TO_CANONICAL_COLUMNS)]


def canonical_mask() -> np.ndarray:
    """(28,) bool: which canonical entries a LEAP vector fills (for masking losses on unused slots)."""
    mask = np.zeros(SHADOW_ACTION_DIM, dtype=bool)
    mask[list(LEAP_TO_CANONICAL_COLUMNS)] = True
    return mask
