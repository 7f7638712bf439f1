"""Batch keys of the learning code: which observation keys each policy reads, and the windowed batch layout.

Observation keys and their shapes come from ``dexcraft_pb.keys`` (the data contract); this module declares, once,
which of them the policies read and how a training batch is laid out. A training batch is a TensorDict [B]:
    ``obs/<key>``      (B, To, ...)  the last To observations (To = n_obs, 2 by default)
    ``action``         (B, H, Da)    the action chunk starting at the first observation (H = horizon, 16)
    ``goal_hand_kp``   (B, K, 3)     the sub-goal keypoints of the current (last observed) step
    ``is_pad``         (B, H) bool   actions that lie past the end of the trajectory (held, zero)
    ``stage``          (B,)          the task stage of the current step (``dexcraft_pb.keys.Stage``)
"""

from __future__ import annotations

import math
from typing import Final

from dexcraft_pb.keys import (
    ACTION,
    EEF_POSE,
    GOAL_HAND_KP,
    HAND_KP,
    POINT_LABELS,
    POINTCLOUD,
    PREV_TARGET,
    QPOS,
    QVEL,
    RGB,
    STAGE,
)
from dexcraft_pb.keys import STATE_KEYS as _STATE_SPECS

OBS = "obs"
IS_PAD = "is_pad"
EPISODE = "episode"
STEP = "step"

# The low-dimensional robot state fed to the policies, concatenated in this order (22 + 22 + 22 + 7 = 73).
POLICY_STATE_KEYS: Final[tuple[str, ...]] = (QPOS, QVEL, PREV_TARGET, EEF_POSE)
POLICY_STATE_DIM: Final[int] = sum(math.prod(_STATE_SPECS[key].shape) for key in POLICY_STATE_KEYS)
# The observation window of the low level: the scene cloud with its labels, the hand keypoints and the state.
LOW_OBS_KEYS: Final[tuple[str, ...]] = (POINTCLOUD, POINT_LABELS, HAND_KP, *POLICY_STATE_KEYS)
# The high level's single-frame input and its target.
HIGH_OBS_KEYS: Final[tuple[str, ...]] = (POINTCLOUD, POINT_LABELS, HAND_KP)
HIGH_FRAME_KEYS: Final[tuple[str, ...]] = (*HIGH_OBS_KEYS, GOAL_HAND_KP)

__all__ = ["ACTION", "EEF_POSE", "EPISODE", "GOAL_HAND_KP", "HAND_KP", "HIGH_FRAME_KEYS", "HIGH_OBS_KEYS",
           "IS_PAD", "LOW_OBS_KEYS", "OBS", "POINTCLOUD", "POINT_LABELS", "POLICY_STATE_DIM", "POLICY_STATE_KEYS",
           "PREV_TARGET", "QPOS", "QVEL", "RGB", "STAGE", "STEP"]
