"""Grasp motions the scripted experts share: approach from above, pad pinch, lift, carry to the goal, hold.

Each builds ``Waypoint``s (or a TCP target for one) from a grasp pose and finger targets; a task's expert puts
them in its plan with its own numbers, and keeps what only its tool needs in its own module.
"""

from __future__ import annotations

import numpy as np

from dexcraft_pb.experts.base import Waypoint, carry_to_goal, measured_grasp
from dexcraft_pb.tasks.base import DexToolTask

# TCP target speeds over a grasp approached from above (m, rad per step): fast to the point above the grasp,
# slower on the straight way down, where the fingers slide in beside the tool.
ABOVE_SPEED, ABOVE_ROT_SPEED = 0.015, 0.08
DESCEND_SPEED = 0.008


def raised(pose: np.ndarray, dz: float) -> np.ndarray:
    """``pose`` (4×4) moved up by ``dz`` metres along world z."""
    out = pose.copy()
    out[2, 3] += dz
    return out


def approach_from_above(grasp: np.ndarray, fingers: np.ndarray, height: float, *, above_steps: int,
                        descend_steps: int, above_tolerance: float = 0.0, descend_tolerance: float = 0.0,
                        hold: int = 0) -> list[Waypoint]:
    """``above``: to ``height`` m above the grasp pose, turning into its orientation; ``descend``: straight down.

    The fingers are pre-shaped on the way (``fingers``) and held through the descent; ``hold`` extra steps at
    the grasp pose let the hand settle before the fingers close.
    """
    return [
        Waypoint(raised(grasp, height), fingers, steps=above_steps, speed=ABOVE_SPEED, rot_speed=ABOVE_ROT_SPEED,
                 tolerance=above_tolerance, name="above"),
        Waypoint(grasp, fingers, steps=descend_steps, speed=DESCEND_SPEED, tolerance=descend_tolerance,
                 name="descend", hold=hold),
    ]


def pad_pinch(contact: np.ndarray, squeeze: np.ndarray) -> list[Waypoint]:
    """``close`` the pads onto the tool (``contact``), then ``squeeze`` to targets inside it, the arm still.

    The squeeze targets lie past contact, so the finger torque cap, not the target, sets the grip force; the
    squeeze is slower and holds a few steps so the grip has built up before anything moves.
    """
    return [
        Waypoint(None, contact, steps=20, finger_speed=0.05, name="close"),
        Waypoint(None, squeeze, steps=20, finger_speed=0.03, name="squeeze", hold=5),
    ]


def lift(pose: np.ndarray, height: float, fingers: np.ndarray | None = None, *, steps: int, speed: float,
         tolerance: float = 0.0, hold: int = 0) -> Waypoint:
    """``lift``: ``height`` m straight up from ``pose``, slowly, the grip unchanged (``fingers`` None) or held."""
    return Waypoint(raised(pose, height), fingers, steps=steps, speed=speed, tolerance=tolerance, name="lift",
                    hold=hold)


def hold(steps: int = 30) -> Waypoint:
    """``hold``: keep every target where it is (the episode usually ends during it, on success)."""
    return Waypoint(None, None, steps=steps, name="hold")


class CarryTarget:
    """TCP target that puts the held tool at the goal, from the grasp measured when it is first asked.

    Measured once (at the first step of the waypoint that uses it), with the tool hanging in the hand: how the
    tool really sits there after closing and lifting, not how it was planned to. ``offset`` (4×4, in the goal
    frame) moves the goal first, e.g. back along the tool's axis for a pre-goal pose.
    """

    def __init__(self, offset: np.ndarray | None = None) -> None:
        self.offset = offset
        self.grasp: np.ndarray | None = None

    def __call__(self, env: DexToolTask) -> np.ndarray:
        if self.grasp is None:
            self.grasp = measured_grasp(env)
        if self.offset is None:
            return carry_to_goal(env, self.grasp)
        return env.goal.matrix() @ self.offset @ self.grasp
