"""Sub-goal labels from stage signals (the paper's e_g(t)).

A trajectory's ``stage`` (per step: 0 grasp, 1 align, 2 trigger; monotone) splits it into up to three
segments. The sub-goal frame of a segment is its last frame — the first frame of the next stage, or the
trajectory's last frame for the final segment — and ``goal_hand_kp[t]`` is the hand keypoints at the sub-goal
frame of the segment that step t belongs to.
"""

from __future__ import annotations

import numpy as np

N_STAGES = 3


def subgoal_frames(stage: np.ndarray) -> np.ndarray:
    """(T,) monotone stage ids -> (T,) index of the sub-goal frame for every step."""
    stage = np.asarray(stage)
    if stage.ndim != 1 or len(stage) == 0:
        raise ValueError(f"stage must be a non-empty 1-D array, got shape {stage.shape}")
    if np.any(np.diff(stage) < 0):
        raise ValueError("stage must be non-decreasing (0 grasp, 1 align, 2 trigger)")
    last = len(stage) - 1
    # End frame of stage s: the first frame at a later stage (the moment the stage is completed), else the last.
    ends = {}
    for s in range(N_STAGES):
        later = np.nonzero(stage > s)[0]
        ends[s] = int(later[0]) if len(later) else last
    return np.array([ends[int(s)] for s in stage], dtype=np.int64)


def stage_end_frames(stage: np.ndarray) -> list[int]:
    """Sorted distinct sub-goal frames of a trajectory (one per stage it visits)."""
    return sorted(set(subgoal_frames(stage).tolist()))


def subgoal_labels(hand_kp: np.ndarray, stage: np.ndarray) -> np.ndarray:
    """(T, K, 3) keypoints + (T,) stages -> (T, K, 3) goal keypoints ``goal_hand_kp``."""
    hand_kp = np.asarray(hand_kp)
    if hand_kp.ndim != 3 or hand_kp.shape[0] != len(stage):
        raise ValueError(f"hand_kp must be (T, K, 3) with T = len(stage) = {len(stage)}, got {hand_kp.shape}")
    return hand_kp[subgoal_frames(stage)]
