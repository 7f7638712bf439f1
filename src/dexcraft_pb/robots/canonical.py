"""The canonical hand space (paper §5.2, appendix B.4): the one action and state layout pretraining and transfer share.

Actions, 28-D: a 6-D end-effector delta (xyz m, then roll/pitch/yaw rad) followed by 22 Shadow joint-target
deltas in Dexonomy order (FFJ4..FFJ1, MFJ4..MFJ1, RFJ4..RFJ1, LFJ5..LFJ1, THJ5..THJ1). G2D-Pretrain actions are
already in this layout. A LEAP action (6 end effector + 16 LEAP joints, paper order) enters through
:func:`~dexcraft_pb.robots.adapter.leap_to_shadow` — the end-effector part copied, LEAP joint i in Shadow slot
``LEAP_TO_SHADOW_SLOTS[i]`` (Table 9), the other six Shadow slots zero — and a canonical action leaves for LEAP
through the inverse (the end-effector part copied, the 16 mapped slots picked).

States: ``qpos``, ``qvel`` and ``prev_target`` in the same 28-D layout (6 "arm" slots, then 22 Shadow joints),
``eef_pose`` (7: palm xyz + quaternion xyzw) as both hands store it: 28 + 28 + 28 + 7 = 91. LEAP joints go to
their Table 9 slots; a Shadow joint LEAP lacks stays zero.

The six arm slots are zero for both hands. The two hands store different things there: a G2D state the floating
palm's pose (xyz m + rotation vector rad; its velocity; its commanded target), a LEAP state the six xArm joint
angles (their velocities and targets). Measured on small sets (3 G2D trajectories, 2 pliers expert demos;
``python -m dexcraft_pb.robots.canonical G2D_DIR DEMO_DIR`` prints the table for any two folders): G2D ``qpos``
slots 0-5 span [-0.42, 0.16], [-0.29, 0.31], [0.16, 0.48] m and [-2.2, 2.1], [-2.9, 2.9], [-2.2, 2.2] rad; the
LEAP ones [-0.05, 0.1], [-0.67, 0.45], [-1.48, -0.04], [-0.08, 0.15], [0.59, 1.17], [-1.9, -0.02] rad. The same
slots hold unrelated quantities on overlapping scales, so a network pretrained on one would read the other as a
wrong palm pose. What the slots would carry in common, the palm pose, is already in ``eef_pose`` with one
meaning for both hands (the ``palm`` / ``palm_lower`` pose in the world; measured xyz [-0.42, 0.16] x [-0.29,
0.31] x [0.16, 0.48] m for G2D and [-0.34, -0.09] x [0.03, 0.11] x [0.17, 0.51] m for pliers: one workspace),
so zeroing the arm slots loses no pose information. The palm velocity and the commanded palm target, which a
LEAP state does not observe, are dropped for both alike. (Putting the end-effector pose in the slots for both
would duplicate ``eef_pose``.)

Sub-goal keypoints need no mapping: the 16 keypoints of the two hands correspond link by link
(``joint_orders.LEAP_KEYPOINT_LINKS`` / ``SHADOW_KEYPOINT_LINKS``): palm_lower = palm; index mcp_joint, pip,
dip, fingertip = ffknuckle, ffproximal, ffmiddle, ffdistal; middle (…_2) = mfknuckle, mfproximal, mfmiddle,
mfdistal; ring (…_3) = rfknuckle, rfproximal, rfmiddle, rfdistal; thumb_temp_base, thumb_dip, thumb_fingertip
= thproximal, thmiddle, thdistal. The Shadow little finger has no keypoint.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Final, TypeVar

import numpy as np
import torch

from dexcraft_pb.keys import EEF_POSE, PREV_TARGET, QPOS, QVEL
from dexcraft_pb.robots.adapter import canonical_mask, leap_to_shadow, shadow_to_leap
from dexcraft_pb.robots.joint_orders import EEF_DIM, LEAP_ACTION_DIM, SHADOW_ACTION_DIM

Array = TypeVar("Array", np.ndarray, torch.Tensor)

HANDS: Final[tuple[str, ...]] = ("leap", "shadow")
CANONICAL_ACTION_DIM: Final[int] = SHADOW_ACTION_DIM  # 28
# The per-step state keys in canonical layout and their widths; the policy state is their concatenation.
CANONICAL_JOINT_KEYS: Final[tuple[str, ...]] = (QPOS, QVEL, PREV_TARGET)
EEF_POSE_DIM: Final[int] = 7
CANONICAL_STATE_DIM: Final[int] = len(CANONICAL_JOINT_KEYS) * SHADOW_ACTION_DIM + EEF_POSE_DIM  # 91
ARM_SLOTS: Final[slice] = slice(0, EEF_DIM)


def check_hand(hand: str) -> None:
    if hand not in HANDS:
        raise ValueError(f"unknown hand {hand!r}; hands: {', '.join(HANDS)}")


def action_to_canonical(action: Array, hand: str) -> Array:
    """(..., 22) LEAP or (..., 28) Shadow action -> (..., 28) canonical action (LEAP's unused slots zero)."""
    check_hand(hand)
    if hand == "leap":
        return leap_to_shadow(action)
    if action.shape[-1] != CANONICAL_ACTION_DIM:
        raise ValueError(f"Shadow action must have last dimension {CANONICAL_ACTION_DIM}, got {tuple(action.shape)}")
    return action


def canonical_to_leap_action(action: Array) -> Array:
    """(..., 28) canonical action -> (..., 22) LEAP action: the end effector copied, the 16 mapped slots picked."""
    return shadow_to_leap(action)


def joint_state_to_canonical(x: Array, hand: str) -> Array:
    """(..., 22) LEAP or (..., 28) Shadow ``qpos``/``qvel``/``prev_target`` -> (..., 28), arm slots zero."""
    check_hand(hand)
    if hand == "leap":
        out = leap_to_shadow(x)
    else:
        if x.shape[-1] != SHADOW_ACTION_DIM:
            raise ValueError(f"Shadow state must have last dimension {SHADOW_ACTION_DIM}, got {tuple(x.shape)}")
        out = x.clone() if isinstance(x, torch.Tensor) else x.copy()
    out[..., ARM_SLOTS] = 0
    return out


def state_to_canonical(state: Mapping[str, Array], hand: str) -> dict[str, Array]:
    """The four policy state keys of one hand's state (any leading shape) in canonical layout."""
    out = {key: joint_state_to_canonical(state[key], hand) for key in CANONICAL_JOINT_KEYS}
    out[EEF_POSE] = state[EEF_POSE]
    return out


def loss_mask(hand: str) -> np.ndarray:
    """(28,) bool: the canonical action entries a hand's data fills (LEAP: 22 of 28; Shadow: all)."""
    check_hand(hand)
    return canonical_mask() if hand == "leap" else np.ones(CANONICAL_ACTION_DIM, dtype=bool)


def hand_action_dim(hand: str) -> int:
    check_hand(hand)
    return LEAP_ACTION_DIM if hand == "leap" else SHADOW_ACTION_DIM


def _measure(g2d: str, leap: str) -> None:
    """Print the ranges of the six arm slots and of the palm pose in a G2D folder and a LEAP demo folder."""
    from dexcraft_pb.demos.dataset import DemoDataset
    from dexcraft_pb.pretrain.reader import dataset_shards

    shards = [DemoDataset(s) for s in dataset_shards(g2d)]
    g = [shard.trajectory(i) for shard in shards for i in range(len(shard))]
    demos = DemoDataset(leap)
    t = [demos.trajectory(i) for i in range(len(demos))]
    for name, trajs in (("g2d", g), ("leap", t)):
        for key in (QPOS, QVEL, PREV_TARGET, EEF_POSE):
            values = torch.cat([td[key][:, :EEF_DIM] for td in trajs])
            print(f"{name:5s} {key:12s} min {np.round(values.min(0).values.numpy(), 2)} "
                  f"max {np.round(values.max(0).values.numpy(), 2)}")


if __name__ == "__main__":
    import sys

    _measure(sys.argv[1], sys.argv[2])
