"""Batch keys of the learning code. Observation keys come from ``dexcraft_pb.keys`` (the data contract); this
module adds the windowed batch layout that the policies read.

A training batch is a TensorDict with batch size [B]:
    ``obs/<key>``      (B, To, ...)  the last To observations (To = n_obs, 2 by default)
    ``action``         (B, H, Da)    the action chunk starting at the first observation (H = horizon, 16)
    ``goal_hand_kp``   (B, K, 3)     the sub-goal keypoints of the current (last observed) step
    ``is_pad``         (B, H) bool   actions that lie past the end of the trajectory (held, zero)
"""

from __future__ import annotations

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

OBS = "obs"
IS_PAD = "is_pad"
EPISODE = "episode"
STEP = "step"
# The low-dimensional robot state fed to the policies, concatenated in this order (22 + 22 + 22 + 7 = 73).
STATE_KEYS = (QPOS, QVEL, PREV_TARGET, EEF_POSE)
STATE_DIM = 73

__all__ = ["ACTION", "EEF_POSE", "EPISODE", "GOAL_HAND_KP", "HAND_KP", "IS_PAD", "OBS", "POINTCLOUD",
           "POINT_LABELS", "PREV_TARGET", "QPOS", "QVEL", "RGB", "STAGE", "STATE_DIM", "STATE_KEYS", "STEP"]
