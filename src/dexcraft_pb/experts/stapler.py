"""Stapler expert: pinch the lying stapler across its height, stand it up at the goal, press the arm down.

Grasp. The stapler lies on its side: its height axis (tool z: base bottom to arm top) is horizontal, its width
axis (tool y) points up. The palm hovers 0.14 m above it, facing down, with the hand's x axis along the
stapler's -z and its y axis along the stapler's -x. All four digits point straight down beside the stapler
(thumb CMC 1.5 rad, finger MCPs about 1.6 rad): the thumb pad rests on the top face of the arm 6 cm in front of
the hinge, and the index, middle and ring pads on the bottom face of the base, under the thumb and 4.6 and 9.1
cm further forward. Once the stapler is turned upright at the goal, this is "fingers under the base, thumb on
the arm": the three fingers carry its weight from below (their support line spans the centre of mass, so it
cannot tip) and the thumb presses the arm.

Why a light pinch: the thumb pushes the arm toward the base, and the arm's spring is a constant-torque motor
(0.1 N·m), so the pinch can only be as firm as ``0.1 / r`` (1.7 N at ``r`` = 6 cm from the hinge) before the arm
starts to close. That is enough for the 0.2 kg stapler (at friction 1 the pads on the two faces hold about 1.7
times its weight), and the thumb sits 2 cm from the centre of mass, so the pinch carries little twist. As with
the pliers (the regulator and stage plan of ``experts.sprung_pinch``), the expert tightens the pinch until the
arm has moved a little, then keeps the arm angle between two bounds while it carries the stapler, and only
squeezes hard at the goal.

Stage plan:
1. ``above``: TCP 8 cm above the grasp pose (computed from the measured tool pose, so the hand follows the
   seed's yaw), digits pre-shaped 8 mm outside the faces.
2. ``descend``: straight down, so the digits slide in beside the stapler's arm-top and base-bottom faces.
3. ``close``: the pinch tightens until the arm has been pushed to ``q_hold``.
4. ``lift``: 10 cm straight up.
5. ``carry``: to 8 cm above the goal, already upright. The TCP target is goal @ (TCP in the tool frame),
   re-measured every step. Standing the stapler up is a 90° turn about its length axis, which the arm does as
   a wrist pitch while it moves; the digits end up pointing down with the fingers under the base. (Turning it
   on a straight path to a low goal would swing the fingers under it through the table.)
6. ``place``: straight down onto the goal.
7. ``actuate``: the pinch closes hard while the TCP keeps tracking the goal: the thumb drives the arm down onto
   the base.
As for the pliers, the held stapler moves on a bounded-acceleration profile, and ``GoalTarget`` checks the path
with the arm's IK first. The palm sits 0.14 m beside the upright stapler, so for far goals turned away from the
robot the exact pose is out of reach; the goal is then turned by 10-20° about the vertical, inside the 30°
tolerance (measured: 9 of seeds 0-99).
"""

from __future__ import annotations

import numpy as np

from dexcraft_pb.experts.sprung_pinch import SpringLimitedPinchExpert

# Finger targets (paper order), solved by finger inverse kinematics on the LEAP model for the grasp below: the
# four pads 8 mm outside their faces (OPEN) and 6 mm past them (CLOSED). Everything points straight down; the
# closing motion is mostly finger MCP flexion and thumb MCP/IP flexion.
OPEN = np.array([1.548, 1.542, 1.542, 1.496, -0.005, 0.002, -0.002, 0.0, 0.0, 0.012, 0.014, -0.231, 0.022, 0.016,
                 0.015, 0.288])
CLOSED = np.array([1.695, 1.699, 1.694, 1.495, 0.0, 0.002, -0.002, 0.003, 0.016, 0.002, 0.0, 0.176, -0.131, -0.122,
                   -0.099, -0.21])

# TCP pose in the stapler frame. Hand axes in tool coordinates: x = -z, y = -x, z = +y (palm over the side
# lying up). The origin puts the thumb pad on the arm top at x = -0.015 (about 6 cm in front of the hinge, just
# behind the centre of mass) and all pads 4 mm above the stapler's mid-width.
GRASP_ROTATION = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])  # columns: hand x, y, z
GRASP_ORIGIN = np.array([-0.007, 0.145, -0.0574])


def grasp_in_tool() -> np.ndarray:
    """TCP pose (4×4) in the stapler frame for the height-wise pinch described in the module docstring."""
    out = np.eye(4)
    out[:3, :3] = GRASP_ROTATION
    out[:3, 3] = GRASP_ORIGIN
    return out


class StaplerExpert(SpringLimitedPinchExpert):
    """Scripted stapler expert; see the module docstring for the grasp and the stage plan."""

    open_fingers = OPEN
    pinch_unit = CLOSED - OPEN  # squeeze 1.0 = 6 mm past contact
    q_hold = 0.17  # rad: stop tightening once the arm has been pushed this far from 0.2
    q_low = 0.09  # rad: loosen if the arm closes past this while carrying (success threshold: 0.05)
    q_high = 0.195  # rad: tighten if the spring pushes the arm back to its stop
    close_rate = 0.04
    trim_rate = 0.01
    actuate_rate = 0.08
    max_squeeze = 3.0

    close_steps = 40
    lift_steps = 40
    lift_speed = 0.006
    carry_steps = 100
    goal_speed = 0.008
    goal_rot_speed = 0.04

    def tcp_in_tool(self) -> np.ndarray:
        return grasp_in_tool()
