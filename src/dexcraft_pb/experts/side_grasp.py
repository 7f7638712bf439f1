"""The side power grasp of an upright bottle and its stage machine, shared by the spray-bottle and dispenser experts.

The palm comes at the standing bottle from its right-hand side (tool -y), vertical, fingers horizontal, index on
top (``palm_lower`` y along the bottle axis), turned by a yaw about the bottle axis. Some fingers wrap the
bottle against the palm (a power grasp held by friction only); one finger stays free to work the tool.

Stage plan (``SideGraspExpert.plan``; every motion is a bounded 22-D delta action through ``env.step``)
    1. ``clear``: lift the hand straight up to 0.32 m (above the tallest tool) so nothing sweeps the bottle.
    2. ``turn``: roll the palm vertical and turn it to the grasp yaw, up high, above the pre-grasp point.
    3. ``descend``: down to the pre-grasp, 6 cm out along the back of the hand, fingers pre-shaped.
    4. ``approach``: slide in along the palm normal until the palm almost touches the bottle.
    5. ``close``: the wrapping fingers to targets beyond contact; the 0.95 N·m torque cap sets the grip.
    6. ``lift``: straight up.
    7. ``carry``: the grasp is measured (TCP in the tool frame) and the TCP is driven to ``goal @ grasp``, so the
       bottle lands on the goal whatever the seed's spawn and goal poses; meanwhile the free finger is shaped
       by IK (on the measured bottle pose) to hover just off the tool's press point.
    8. the actuation (``squeeze``, ``press``): the free finger's targets move past the press point, slowly, and
       the torque cap sets the force; the episode ends on success.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from dexcraft_pb.experts.base import ScriptedExpert, Waypoint
from dexcraft_pb.experts.motions import CarryTarget, lift
from dexcraft_pb.robots.leap_fingers import hand_targets, with_finger
from dexcraft_pb.sim.pose import Pose
from dexcraft_pb.tasks.base import DexToolTask

# Palm axes in an upright tool frame for the side grasp: fingers along tool +x, palm y (index side) up the tool
# axis, the back of the hand toward tool -y, so the palm faces the tool from its -y side.
SIDE_PALM_AXES = np.column_stack([(1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)])
CLEAR_HEIGHT = 0.32  # m, TCP height for the transit: above the tallest tool top (0.244 m) with the hand below it
CLEAR_BACK = 0.04  # m, the first move also backs off this much toward the robot
# Finger targets lie beyond contact, so the torque cap (0.95 N·m), not the target, sets the grip force.
WRAP = (1.5, 0.0, 1.5, 1.3)  # MCP flex, side, PIP, DIP of a finger wrapping the bottle

# Finger name -> its four joint targets (``robots.leap_fingers`` order); fingers not named are open (0).
HandShape = Mapping[str, tuple[float, float, float, float]]


@dataclass(frozen=True)
class SideGrasp:
    """Where the palm goes for a side power grasp of an upright bottle, in the tool's upright frame.

    Attributes:
        yaw: turn of the hand about the tool axis away from "fingers along tool +x" (rad).
        axis_x, axis_z: where the tool axis lies in ``palm_lower`` coordinates when the fingers start to close
            (m); the fingers then pull the bottle deeper into the hand.
        height: ``palm_lower`` origin height along the tool axis (m), which sets each finger's height.
        standoff: pre-grasp distance out along the back of the hand (m).
    """

    yaw: float
    axis_x: float
    axis_z: float
    height: float
    standoff: float = 0.06

    def palm_in_tool(self) -> np.ndarray:
        """4x4 ``palm_lower`` pose in the upright tool frame at the grasp."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ SIDE_PALM_AXES
        out = np.eye(4)
        out[:3, :3] = rot
        # Put the tool axis at (axis_x, ., axis_z) in palm coordinates, then slide along the axis to the height.
        out[:3, 3] = -rot @ np.array([self.axis_x, 0.0, self.axis_z])
        out[2, 3] = self.height
        return out

    def pregrasp_in_tool(self) -> np.ndarray:
        """The grasp pose backed off along the back of the hand (palm +z)."""
        out = self.palm_in_tool()
        out[:3, 3] += out[:3, 2] * self.standoff
        return out


def upright_frame(pose: Pose) -> np.ndarray:
    """The tool's pose reduced to its position and heading (yaw of its x axis): the frame the grasp is planned in.

    Dropping the millimetre-scale settling tilt keeps the palm vertical, which the grasp geometry assumes.
    """
    m = pose.matrix()
    yaw = math.atan2(m[1, 0], m[0, 0])
    out = np.eye(4)
    out[:3, :3] = np.array([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0],
                            [0.0, 0.0, 1.0]])
    out[:3, 3] = m[:3, 3]
    return out


def transit_waypoints(env: DexToolTask, grasp: np.ndarray, pregrasp: np.ndarray,
                      pregrasp_fingers: np.ndarray) -> list[Waypoint]:
    """Rest -> above the pre-grasp -> pre-grasp -> grasp, the hand turned while it is clear of everything.

    At the rest pose the fingertips are level with a tall tool's head and only centimetres behind it, so the
    first move is straight up (and a little back); turning the palm happens up there, and the hand comes down
    to the pre-grasp beside the tool, from where the approach is a short straight slide along the palm normal.
    """
    clear = env.robot.tcp_target.copy()
    clear[0, 3] -= CLEAR_BACK
    clear[2, 3] = CLEAR_HEIGHT
    turned = pregrasp.copy()
    turned[2, 3] = max(CLEAR_HEIGHT, pregrasp[2, 3])
    open_hand = np.zeros(16)
    return [
        Waypoint(clear, open_hand, steps=40, speed=0.015, tolerance=0.005, name="clear"),
        Waypoint(turned, open_hand, steps=80, speed=0.015, rot_speed=0.08, tolerance=0.005, name="turn"),
        Waypoint(pregrasp, pregrasp_fingers, steps=80, speed=0.012, rot_speed=0.06, tolerance=0.003,
                 name="descend"),
        Waypoint(grasp, pregrasp_fingers, steps=40, speed=0.006, tolerance=0.002, name="approach"),
    ]


@dataclass
class SideGraspExpert(ScriptedExpert):
    """Side power grasp, carry to the goal, then the free finger works the tool (the module's stage plan).

    A task's expert names the fingers (class attributes below) and implements ``palm_height``, ``hover_pose``
    and ``actuate_pose``.

    Attributes:
        hand_yaw: the hand's turn about the bottle axis at the approach (rad); it keeps the hand's yaw within
            the arm's comfortable range.
        lift_height: straight lift after closing (m).
        actuate_speed: finger target speed during the actuation (rad/step).
    """

    pregrasp: ClassVar[HandShape]  # the fingers during the approach
    grip: ClassVar[HandShape]  # the fingers of the closed grasp
    actuator: ClassVar[str]  # the free finger that works the tool
    actuate_stage: ClassVar[str]  # the last stage's name

    hand_yaw: float = math.radians(-20.0)
    lift_height: float = 0.08
    actuate_speed: float = 0.015
    _hover: np.ndarray | None = field(default=None, repr=False)

    def palm_height(self, env: DexToolTask) -> float:
        """``palm_lower`` origin height along the tool axis (m) for this tool."""
        raise NotImplementedError

    def hover_pose(self, env: DexToolTask) -> np.ndarray:
        """The free finger's 4 joints while carrying: just off the press point (computed when the carry starts)."""
        raise NotImplementedError

    def actuate_pose(self, env: DexToolTask, hover: np.ndarray) -> np.ndarray:
        """The free finger's 4 targets for the actuation, from its ``hover`` pose."""
        raise NotImplementedError

    def grasp_geometry(self, env: DexToolTask) -> SideGrasp:
        """The side grasp for this tool: the bottle axis 6.5 cm in front of the palm, at ``palm_height``."""
        return SideGrasp(yaw=self.hand_yaw, axis_x=0.0, axis_z=-0.065, height=self.palm_height(env))

    def plan(self, env: DexToolTask) -> list[Waypoint]:
        self._hover = None
        frame = upright_frame(env.tool.pose())
        geometry = self.grasp_geometry(env)
        grasp = frame @ geometry.palm_in_tool()
        closed = hand_targets(**self.grip)
        return [
            *transit_waypoints(env, grasp, frame @ geometry.pregrasp_in_tool(), hand_targets(**self.pregrasp)),
            Waypoint(grasp, closed, steps=30, hold=6, name="close"),
            lift(grasp, self.lift_height, closed, steps=30, speed=0.006, tolerance=0.002),
            Waypoint(CarryTarget(), closed, steps=150, speed=0.01, rot_speed=0.04, tolerance=0.003, hold=5,
                     name="carry", on_start=self._start_carry),
            Waypoint(None, closed, steps=60, finger_speed=self.actuate_speed, name=self.actuate_stage,
                     on_start=self._start_actuate),
        ]

    def _start_carry(self, env: DexToolTask, wp: Waypoint) -> None:
        # Shaped with the bottle hanging in the hand, after the lift has loaded the grasp with its weight.
        assert isinstance(wp.fingers, np.ndarray)
        self._hover = self.hover_pose(env)
        wp.fingers = with_finger(wp.fingers, self.actuator, self._hover)

    def _start_actuate(self, env: DexToolTask, wp: Waypoint) -> None:
        assert self._hover is not None
        wp.fingers = with_finger(env.robot.prev_target[6:], self.actuator, self.actuate_pose(env, self._hover))
