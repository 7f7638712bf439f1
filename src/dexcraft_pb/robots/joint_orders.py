"""Joint orders, adapter slots and keypoint links: defined here once, imported everywhere else.

LEAP action/state order is the paper's (its Table 9 adapter uses it; it is the breadth-first order of the LEAP
URDF tree): MCP-flexion of index, middle, ring + thumb CMC, then MCP-side of index, middle, ring + thumb axial,
then PIP ×3 + thumb MCP, then DIP ×3 + thumb IP. Joints are always mapped by URDF name, never by PyBullet index.
"""

from __future__ import annotations

from typing import Final

# URDF joint names of the LEAP hand, in action/state order (paper order).
LEAP_JOINT_ORDER: Final[tuple[str, ...]] = (
    "1", "5", "9", "12",
    "0", "4", "8", "13",
    "2", "6", "10", "14",
    "3", "7", "11", "15",
)  # fmt: skip

# xArm6 joint names, in action/state order.
XARM6_JOINT_ORDER: Final[tuple[str, ...]] = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")

# The 22-D LEAP-task state/action joint layout: 6 arm joints, then the 16 hand joints in paper order.
ARM_HAND_JOINT_ORDER: Final[tuple[str, ...]] = XARM6_JOINT_ORDER + LEAP_JOINT_ORDER

# Shadow hand joints in Dexonomy's order (its MuJoCo qpos order).
SHADOW_JOINT_ORDER: Final[tuple[str, ...]] = (
    "FFJ4", "FFJ3", "FFJ2", "FFJ1",
    "MFJ4", "MFJ3", "MFJ2", "MFJ1",
    "RFJ4", "RFJ3", "RFJ2", "RFJ1",
    "LFJ5", "LFJ4", "LFJ3", "LFJ2", "LFJ1",
    "THJ5", "THJ4", "THJ3", "THJ2", "THJ1",
)  # fmt: skip

# Shadow fingers whose distal (J1) and middle (J2) joints share one tendon actuator, as on the real hand.
SHADOW_COUPLED_FINGERS: Final[tuple[str, ...]] = ("FF", "MF", "RF", "LF")

# LEAP joint i (paper order) -> slot in the 22 Shadow joints (paper Table 9). Unused Shadow slots stay zero.
LEAP_TO_SHADOW_SLOTS: Final[tuple[int, ...]] = (1, 5, 9, 18, 0, 4, 8, 17, 2, 6, 10, 20, 3, 7, 11, 21)

EEF_DIM: Final[int] = 6  # delta end effector: xyz (m) + roll, pitch, yaw (rad)
LEAP_ACTION_DIM: Final[int] = EEF_DIM + len(LEAP_JOINT_ORDER)  # 22
SHADOW_ACTION_DIM: Final[int] = EEF_DIM + len(SHADOW_JOINT_ORDER)  # 28, the canonical pretraining action

# The palm link is the tool centre point (TCP) and the end effector of each hand.
LEAP_TCP_LINK: Final[str] = "palm_lower"
SHADOW_TCP_LINK: Final[str] = "palm"

# One keypoint per hand link (link-frame origins), 16 per hand; the Shadow list corresponds entry by entry to
# the LEAP one (palm; index/first, middle, ring × 4 links; thumb × 3), so goal conditioning transfers.
LEAP_KEYPOINT_LINKS: Final[tuple[str, ...]] = (
    "palm_lower",
    "mcp_joint", "pip", "dip", "fingertip",
    "mcp_joint_2", "pip_2", "dip_2", "fingertip_2",
    "mcp_joint_3", "pip_3", "dip_3", "fingertip_3",
    "thumb_temp_base", "thumb_dip", "thumb_fingertip",
)  # fmt: skip
SHADOW_KEYPOINT_LINKS: Final[tuple[str, ...]] = (
    "palm",
    "ffknuckle", "ffproximal", "ffmiddle", "ffdistal",
    "mfknuckle", "mfproximal", "mfmiddle", "mfdistal",
    "rfknuckle", "rfproximal", "rfmiddle", "rfdistal",
    "thproximal", "thmiddle", "thdistal",
)  # fmt: skip

# The 5-keypoint variant for the conditioning ablation: the palm and four fingertips.
LEAP_KEYPOINT_LINKS_5: Final[tuple[str, ...]] = (
    "palm_lower", "index_tip_head", "middle_tip_head", "ring_tip_head", "thumb_tip_head",
)  # fmt: skip
SHADOW_KEYPOINT_LINKS_5: Final[tuple[str, ...]] = ("palm", "fftip", "mftip", "rftip", "thtip")

KEYPOINT_LINKS: Final[dict[str, dict[int, tuple[str, ...]]]] = {
    "leap": {16: LEAP_KEYPOINT_LINKS, 5: LEAP_KEYPOINT_LINKS_5},
    "shadow": {16: SHADOW_KEYPOINT_LINKS, 5: SHADOW_KEYPOINT_LINKS_5},
}


def shadow_to_leap_slots() -> tuple[int, ...]:
    """For each LEAP joint (paper order), the Shadow slot it reads from: the reverse of the adapter."""
    return LEAP_TO_SHADOW_SLOTS


def _check_tables() -> None:
    # Cheap invariants, checked at import so a bad edit fails loudly everywhere.
    assert sorted(LEAP_JOINT_ORDER, key=int) == [str(i) for i in range(16)]
    assert len(set(LEAP_TO_SHADOW_SLOTS)) == 16 and max(LEAP_TO_SHADOW_SLOTS) < len(SHADOW_JOINT_ORDER)
    assert len(LEAP_KEYPOINT_LINKS) == len(SHADOW_KEYPOINT_LINKS) == 16


_check_tables()

# LEAP links per finger, for contact counting (a finger touches when any of its links does).
LEAP_FINGER_LINKS: Final[dict[str, tuple[str, ...]]] = {
    "index": ("mcp_joint", "pip", "dip", "fingertip", "index_tip_head"),
    "middle": ("mcp_joint_2", "pip_2", "dip_2", "fingertip_2", "middle_tip_head"),
    "ring": ("mcp_joint_3", "pip_3", "dip_3", "fingertip_3", "ring_tip_head"),
    "thumb": ("thumb_temp_base", "thumb_pip", "thumb_dip", "thumb_fingertip", "thumb_tip_head"),
}
