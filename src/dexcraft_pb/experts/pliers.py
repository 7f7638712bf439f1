"""Pliers expert: a light thumb-index pinch across both handles, carried to the goal, then squeezed shut.

Grasp. The palm hovers 0.14 m above the pliers, facing down, with the hand's x axis (the direction the fingers
point when straight) along the pliers' +y: the thumb points straight down (CMC flexed 1.5 rad) with its pad on
the outer face of the fixed handle (-y), the index points straight down (MCP 1.5 rad) and its pad closes onto the
outer face of the moving handle (+y). This is the LEAP's natural precision pinch: thumb and index pads oppose
each other along the hand's x axis about 0.14 m below the palm. The middle and ring fingers stay straight, 0.12 m
above the tool, out of the way.

Why such a light pinch: the pinch pushes the handles together, so whatever squeezes them also closes the jaws.
The return spring is a constant-torque motor (0.08 N·m), so the pinch can only be as firm as the spring's push
back on the pads, ``0.08 / r`` at a distance ``r`` from the pivot, before the jaws start to close. The pinch is
therefore placed close to the pivot (``r`` = 0.04 m: 2 N per pad, about twice the friction the 0.18 kg tool
needs) and right above the tool's centre of mass, which is also where its block is, so gravity puts no twist on
the two-point pinch. The pads reach down beside the handles, just outside the 0.04 m block. While closing, the
expert watches the joint and stops tightening once the jaws have moved a little (the spring is then fully
loaded and the pinch carries exactly its force); through the carry it keeps the jaw angle between two bounds
with small finger corrections, as a person keeps a sprung tool open without thinking about it.
That regulation and the stage plan are ``experts.sprung_pinch``'s, shared with the stapler expert (its arm spring
limits its pinch the same way).

Stage plan:
1. ``above``: TCP 8 cm above the grasp pose (computed from the measured tool pose, so the hand follows the
   seed's yaw), thumb and index pre-shaped to point down: the thumb pad 3 mm outside the fixed handle, the
   index pad about 1.5 cm outside the moving one.
2. ``descend``: straight down onto the grasp pose, slowly, so the pads slide in beside the handles.
3. ``close``: the pinch tightens a little per step until the jaw angle drops to ``q_hold``.
4. ``lift``: 10 cm straight up; the pliers leave the block.
5. ``carry``: to 8 cm above the goal, already in the goal orientation. The TCP target is goal @ (TCP in the
   tool frame), re-measured every step, so the held tool, not the hand, goes to the goal; the pitch (up to 60°
   jaws-up) becomes a roll about the hand's x axis, which the xArm mostly does with its last joint.
6. ``place``: straight down onto the goal.
7. ``actuate``: the pinch closes hard (targets well past contact) while the TCP keeps tracking the goal, until
   the jaws are shut.
While the tool is held, the TCP follows a trapezoidal velocity profile (bounded acceleration), and
``GoalTarget`` checks the path with the arm's IK first: if the arm could not follow it to the exact goal, or
only by whipping its wrist through the singularity, the goal is turned by 10-20° about the vertical, inside
the 30° tolerance (measured: 12 of seeds 0-99 need it).
"""

from __future__ import annotations

import numpy as np

from dexcraft_pb.experts.sprung_pinch import SpringLimitedPinchExpert
from dexcraft_pb.robots.leap_fingers import hand_targets

# Pre-shape: thumb and index point straight down (thumb CMC, index MCP flexed), the other fingers stay straight
# (out of the way).
PRESHAPE = hand_targets(thumb=(1.5, 0.0, 0.0, 0.0), index=(1.5, 0.0, 0.0, 0.0))
# One unit of pinch: thumb MCP and index PIP flex 1 rad each, moving the two pads toward each other.
PINCH_UNIT = hand_targets(thumb=(0.0, 0.0, 1.0, 0.0), index=(0.0, 0.0, 1.0, 0.0))

# Pinch geometry in the palm frame (forward kinematics of the pre-shape): the thumb pad's surface faces +x at
# x = -0.0715; the thumb and index pads sit at y = 0.008, about 0.142 below the palm.
THUMB_PAD_FACE_X = -0.0715
PINCH_Y = 0.008
PINCH_DEPTH = 0.142
PRELOAD_GAP = 0.003  # m, thumb pad clearance from its handle at the grasp pose
FIXED_HANDLE_OUTER_Y = -0.018  # m, outer face of the fixed handle in the tool frame (handle gap/2 + width)

PINCH_RADIUS = 0.04  # m from the pivot along the handles (above the centre of mass and the block)


def grasp_in_tool(radius: float = PINCH_RADIUS) -> np.ndarray:
    """TCP pose (4×4) in the pliers frame for the pinch ``radius`` metres behind the pivot.

    Hand x = tool +y, hand z = tool +z (palm down over the flat pliers), so hand y = tool -x. The thumb pad is
    placed ``PRELOAD_GAP`` outside the fixed handle's outer face; the handles' mid-plane is ``PINCH_DEPTH``
    below the palm. (The thumb goes on the fixed half because that half does not move as the jaws close.)
    """
    out = np.eye(4)
    out[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # columns: hand x, y, z
    thumb_face = np.array([THUMB_PAD_FACE_X - PRELOAD_GAP, PINCH_Y, -PINCH_DEPTH])
    fixed_outer_face = np.array([-radius, FIXED_HANDLE_OUTER_Y, 0.0])
    out[:3, 3] = fixed_outer_face - out[:3, :3] @ thumb_face
    return out


class PliersExpert(SpringLimitedPinchExpert):
    """Scripted pliers expert; see the module docstring for the grasp and the stage plan."""

    open_fingers = PRESHAPE
    pinch_unit = PINCH_UNIT
    q_hold = 0.24  # rad: stop tightening once the jaws have closed this far from 0.3
    q_low = 0.12  # rad: loosen if the jaws close past this while carrying (success threshold: 0.05)
    q_high = 0.28  # rad: tighten if the spring pushes the jaws back open

    def tcp_in_tool(self) -> np.ndarray:
        return grasp_in_tool()
