"""What ``dexcraft robots info`` prints: joint orders, adapter slots, keypoint links and limits."""

from __future__ import annotations

from typing import Any

from dexcraft_pb.robots.joint_orders import (
    KEYPOINT_LINKS,
    LEAP_JOINT_ORDER,
    LEAP_TCP_LINK,
    LEAP_TO_SHADOW_SLOTS,
    SHADOW_JOINT_ORDER,
    SHADOW_TCP_LINK,
    XARM6_JOINT_ORDER,
)
from dexcraft_pb.robots.leap_model import leap_joint_limits
from dexcraft_pb.robots.shadow_model import shadow_joint_limits
from dexcraft_pb.robots.xarm6_model import xarm6_joint_limits


def robots_info() -> dict[str, Any]:
    """A JSON-ready summary of both robots' conventions."""
    leap_limits, shadow_limits, arm_limits = leap_joint_limits(), shadow_joint_limits(), xarm6_joint_limits()
    return {
        "leap_joint_order": list(LEAP_JOINT_ORDER),
        "arm_joint_order": list(XARM6_JOINT_ORDER),
        "shadow_joint_order": list(SHADOW_JOINT_ORDER),
        "leap_to_shadow_slots": list(LEAP_TO_SHADOW_SLOTS),
        "keypoints": {hand: list(links[16]) for hand, links in KEYPOINT_LINKS.items()},
        "keypoints_5": {hand: list(links[5]) for hand, links in KEYPOINT_LINKS.items()},
        "tcp_link": {"leap": LEAP_TCP_LINK, "shadow": SHADOW_TCP_LINK},
        "joint_limits": {
            "leap": {name: list(leap_limits[name]) for name in LEAP_JOINT_ORDER},
            "arm": {name: list(arm_limits[name]) for name in XARM6_JOINT_ORDER},
            "shadow": {name: list(shadow_limits[name]) for name in SHADOW_JOINT_ORDER},
        },
        "action_layout": {
            "leap": "22 = 6 TCP delta (xyz m, roll/pitch/yaw rad, world axes) + 16 LEAP joint-target deltas",
            "shadow": "28 = 6 palm delta + 22 Shadow joint-target deltas (Dexonomy order)",
        },
    }
