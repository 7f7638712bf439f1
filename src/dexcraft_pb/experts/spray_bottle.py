"""Spray-bottle expert: a side power grasp with the index on the trigger, carried to the goal, then a squeeze.

Grasp
    The hand comes at the standing bottle from its right-hand side (tool -y) with the palm vertical, the fingers
    horizontal and the index on top, i.e. ``palm_lower`` y along the bottle axis. Middle and ring wrap the front
    and far side of the bottle, the thumb closes around its back and the palm bears on the near side: a power
    grasp held by friction only. Three choices make it work:

    - **Index on top.** The top finger sits at the trigger's height (the palm origin is placed so the index pad
      is level with the lever's pad point), and its flexion plane is horizontal, the plane the lever swings in:
      flexing MCP, PIP and DIP pulls the pad straight back along the press direction, the way a person squeezes
      a spray trigger (the benchmark's teleop squeezes with the same three index joints).
    - **Hand turned 20° from "fingers along the nozzle".** Closing spins the bottle by about -12° about its
      axis and settles its axis at palm (-0.033, -0.068) (measured, steady across seeds; reference pitfall 6).
      Started at -20°, the lever ends about 32° around from the finger direction, where the index reaches the
      lever face with a natural curl (MCP 0.8, PIP straight, DIP 1.3 rad) and its pad square to the push (IK
      residual below 0.1 mm, pad normal within 6° of the push on seeds 0-19).
      The turn also keeps the hand's yaw at tool yaw - 20° ∈ [-50°, 10°]: with more yaw the back of the hand
      (where the arm attaches) would face away from the robot and the arm runs out of reach near x = 0.
    - **Thumb pre-rotated before the approach.** Rotated at the CMC joint while the hand is still away, the
      thumb passes behind the bottle; swept in beside the bottle, its tip caught the back of the sprayer head
      and left the bottle tilted 12-16° in the hand.

    The side approach also suits the goal: its pitch turns about world y, which stays near the palm normal, so the
    hand only rolls in its own plane while carrying and the arm stays in a comfortable posture.

Stage plan (every motion is a bounded 22-D delta action through ``env.step``)
    1. ``clear``: lift the hand straight up to 0.32 m (above the tallest tool) so nothing sweeps the bottle.
    2. ``turn``: roll the palm vertical and turn it to the grasp yaw, up high, above the pre-grasp point.
    3. ``descend``: down to the pre-grasp, 6 cm out along the back of the hand, thumb pre-rotated.
    4. ``approach``: slide in along the palm normal until the palm almost touches the bottle.
    5. ``close``: middle, ring and thumb to targets beyond contact; the 0.95 N·m torque cap sets the grip.
    6. ``lift``: 8 cm straight up.
    7. ``carry``: the grasp is measured (TCP in the tool frame) and the TCP is driven to ``goal @ grasp``, so the
       bottle lands on the goal whatever the seed's spawn and goal poses; meanwhile the index is shaped by IK
       (on the measured bottle pose) to hover 4 mm in front of the lever face.
    8. ``squeeze``: the index flexes at all three joints, slowly (the 20 g lever is speed-limited, and a fast
       finger would drive into it), pulling the trigger past 0.3 rad; the episode ends on success.

The module also holds the pieces the dispenser expert shares: a numpy model of the LEAP fingers (pad forward
kinematics and pad IK), the side-grasp geometry, the transit waypoints and a waypoint type whose targets are
completed when it starts, from the state the earlier stages left.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cache
from typing import Any, NamedTuple

import numpy as np
from scipy.optimize import least_squares

from dexcraft_pb.experts.base import ScriptedExpert, Waypoint, carry_to_goal, measured_grasp
from dexcraft_pb.robots.joint_orders import LEAP_JOINT_ORDER
from dexcraft_pb.robots.leap_model import build_leap_hand
from dexcraft_pb.sim.pose import Pose
from dexcraft_pb.sim.urdf import Capsule, Joint
from dexcraft_pb.tasks.base import DexToolTask
from dexcraft_pb.tools.spec import joint_motion, local_to_tool

# ------------------------------------------------------------------------------------------------ LEAP fingers
# Per finger, its four URDF joints in the paper's group order: MCP flexion (thumb CMC), MCP side (thumb axial),
# PIP (thumb MCP), DIP (thumb IP). Each tuple is also the joint chain from the palm to the fingertip.
FINGER_JOINTS: dict[str, tuple[str, str, str, str]] = {
    "index": ("1", "0", "2", "3"),
    "middle": ("5", "4", "6", "7"),
    "ring": ("9", "8", "10", "11"),
    "thumb": ("12", "13", "14", "15"),
}
TIP_LINKS = {"index": "fingertip", "middle": "fingertip_2", "ring": "fingertip_3", "thumb": "thumb_fingertip"}
_SLOTS = {finger: [LEAP_JOINT_ORDER.index(j) for j in joints] for finger, joints in FINGER_JOINTS.items()}


def hand_targets(**fingers: Sequence[float]) -> np.ndarray:
    """The 16 LEAP joint targets (paper order) from per-finger 4-tuples; fingers not named stay open (0)."""
    q = np.zeros(16)
    for finger, values in fingers.items():
        q[_SLOTS[finger]] = values
    return q


def with_finger(q16: np.ndarray, finger: str, q4: Sequence[float]) -> np.ndarray:
    """A copy of the 16 targets with one finger's four joints replaced."""
    out = np.array(q16, dtype=np.float64)
    out[_SLOTS[finger]] = q4
    return out


class PadSolution(NamedTuple):
    q: np.ndarray  # the finger's four joints (rad)
    position_error: float  # pad centre distance from the target (m)
    normal_cos: float  # cosine between the pad normal and the wanted normal


class FingerModel:
    """Forward kinematics of one LEAP finger's contact pad in the ``palm_lower`` frame, and an IK for it.

    Built from the same description as the simulated hand (``leap_model.build_leap_hand``), in numpy: planning
    with it reads no simulator state and moves nothing. The pad is the capsule on the fingertip's flexion side;
    its outward normal is the tip frame's -x.
    """

    def __init__(self, finger: str) -> None:
        hand = build_leap_hand()
        joints = {j.name: j for j in hand.joints}
        self.finger = finger
        self.joints = [joints[name] for name in FINGER_JOINTS[finger]]
        self.lower = np.array([j.lower for j in self.joints])
        self.upper = np.array([j.upper for j in self.joints])
        tip = next(link for link in hand.links if link.name == TIP_LINKS[finger])
        pad = next(s for s in tip.shapes if isinstance(s.geometry, Capsule))
        self.pad_centre_local = np.asarray(pad.xyz, dtype=np.float64)
        self.pad_radius = float(pad.geometry.radius)  # type: ignore[union-attr]

    def tip_frame(self, q4: Sequence[float]) -> np.ndarray:
        """4x4 fingertip frame in the palm frame."""
        frame = np.eye(4)
        for joint, q in zip(self.joints, q4, strict=True):
            frame = frame @ joint_motion(joint, float(q))
        return frame

    def pad(self, q4: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """(pad centre, outward pad normal) in the palm frame."""
        frame = self.tip_frame(q4)
        return frame[:3, :3] @ self.pad_centre_local + frame[:3, 3], -frame[:3, 0]

    def solve(self, centre: np.ndarray, normal: np.ndarray, seeds: Sequence[Sequence[float]], *,
              normal_weight: float = 0.5, side_weight: float = 0.02, stay_weight: float = 0.0) -> PadSolution:
        """Joints that put the pad centre at ``centre`` with its normal along ``normal`` (palm frame).

        The position residual is in centimetres, so with ``normal_weight`` 0.5 one millimetre of pad position
        weighs as much as about 0.2 rad (11°) of normal error. ``side_weight`` keeps the sideways (abduction)
        joint near zero when the rest is free; ``stay_weight`` keeps the answer near the first seed (a small
        press from a known pose, not a new pose). Each seed starts one local solve; the best one is returned.
        """
        anchor = np.asarray(seeds[0], dtype=np.float64)

        def residual(q4: np.ndarray) -> np.ndarray:
            p, n = self.pad(q4)
            return np.concatenate([(p - centre) * 100.0, (n - normal) * normal_weight, [q4[1] * side_weight],
                                   (q4 - anchor) * stay_weight])

        best = None
        for seed in seeds:
            start = np.clip(np.asarray(seed, dtype=np.float64), self.lower, self.upper)
            result = least_squares(residual, start, bounds=(self.lower, self.upper))
            if best is None or result.cost < best.cost:
                best = result
        assert best is not None
        p, n = self.pad(best.x)
        return PadSolution(best.x, float(np.linalg.norm(p - centre)), float(n @ normal))


@cache
def finger_model(finger: str) -> FingerModel:
    """The (immutable) model of one finger, built once per process."""
    return FingerModel(finger)


# ------------------------------------------------------------------------------------------------ grasp geometry
# Palm axes in an upright tool frame for the side grasp: fingers along tool +x, palm y (index side) up the tool
# axis, the back of the hand toward tool -y, so the palm faces the tool from its -y side.
SIDE_PALM_AXES = np.column_stack([(1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)])
CLEAR_HEIGHT = 0.32  # m, TCP height for the transit: above the tallest tool top (0.244 m) with the hand below it
CLEAR_BACK = 0.04  # m, the first move also backs off this much toward the robot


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


def functional_point_in_palm(env: DexToolTask, joint_position: float) -> tuple[np.ndarray, np.ndarray]:
    """The tool's press point and push direction in the palm frame, for the joint at ``joint_position``.

    Uses the measured hand-tool pose (privileged state), so the finger targets follow how the tool actually
    sits in the hand after closing, not how it was planned to.
    """
    spec = env.spec
    joint = _functional_joint(spec.params, spec.joint_name)
    point, direction = local_to_tool(joint, joint_position, spec.functional_point_local,
                                     spec.press_direction_local)
    tool_in_palm = np.linalg.inv(measured_grasp(env))
    return (tool_in_palm[:3, :3] @ np.asarray(point) + tool_in_palm[:3, 3],
            tool_in_palm[:3, :3] @ np.asarray(direction))


@cache
def _functional_joint(params: Any, joint_name: str) -> Joint:
    # Tool parameter records are frozen dataclasses, so one build per tool variant serves every episode.
    return params.build().joint(joint_name)


# ------------------------------------------------------------------------------------------------ staged expert
@dataclass
class StageWaypoint(Waypoint):
    """A waypoint whose targets are completed by ``on_start(env, waypoint)`` at its first step.

    Finger targets that depend on how the tool settled in the hand (known only after closing) are filled in
    here; a TCP target that depends on it is better given as a callable ``tcp``.
    """

    on_start: Callable[[DexToolTask, StageWaypoint], None] | None = None


@dataclass
class StagedExpert(ScriptedExpert):
    """``ScriptedExpert`` that runs each ``StageWaypoint``'s ``on_start`` hook when the waypoint begins."""

    def act(self, obs: dict[str, np.ndarray] | None = None, info: dict[str, Any] | None = None) -> np.ndarray:
        wp = self.current
        if isinstance(wp, StageWaypoint) and wp.on_start is not None and self._steps_in == 0:
            wp.on_start(self.env, wp)
        return super().act(obs, info)


# ------------------------------------------------------------------------------------------------ spray bottle
# Finger targets lie beyond contact, so the torque cap (0.95 N·m), not the target, sets the grip force.
WRAP = (1.5, 0.0, 1.5, 1.3)  # MCP flex, side, PIP, DIP of a finger wrapping the bottle
THUMB_WRAP = (1.8, 0.6, 0.8, 0.8)  # CMC, axial, MCP, IP: the thumb closes around the bottle's back
THUMB_PRE = (1.8, 0.6, 0.0, 0.0)  # rotated under the palm but straight, so it passes behind the bottle
INDEX_SEEDS = ((0.8, 0.0, 0.0, 1.3), (0.5, 0.0, 0.8, 0.8), (1.0, 0.0, 0.2, 1.0), (0.2, 0.0, 1.2, 0.5))


@dataclass
class SprayBottleExpert(StagedExpert):
    """Side power grasp (middle, ring, thumb, palm), index hooked in front of the trigger, squeeze at the goal.

    Attributes:
        hand_yaw: the hand's turn about the bottle axis at the approach (rad); see the module notes.
        index_gap: the index pad hovers this far in front of the lever face while carrying (m).
        squeeze: added to the index's MCP, side, PIP, DIP targets for the squeeze (rad); at the carry pose each
            flexion joint moves the pad along the push (3-6 cm/rad), so 0.3 rad drives it well past the lever's
            0.3 rad threshold and the torque cap decides the force.
        squeeze_speed: finger target speed while squeezing (rad/step).
        lift_height: straight lift after closing (m).
    """

    hand_yaw: float = math.radians(-20.0)
    index_gap: float = 0.004
    squeeze: tuple[float, float, float, float] = (0.3, 0.0, 0.3, 0.3)
    squeeze_speed: float = 0.015
    lift_height: float = 0.08
    _grasp_in_tool: np.ndarray | None = field(default=None, repr=False)
    _index_hover: np.ndarray | None = field(default=None, repr=False)

    def grasp_geometry(self, env: DexToolTask) -> SideGrasp:
        """The side grasp for this bottle: the index pad level with the trigger's pad point."""
        index_pad_height = finger_model("index").pad(np.zeros(4))[0][1]  # palm y of the open index pad
        height = env.spec.functional_point[2] - index_pad_height
        return SideGrasp(yaw=self.hand_yaw, axis_x=0.0, axis_z=-0.065, height=height)

    def plan(self, env: DexToolTask) -> list[Waypoint]:
        self._grasp_in_tool = None
        self._index_hover = None
        frame = upright_frame(env.tool.pose())
        geometry = self.grasp_geometry(env)
        grasp = frame @ geometry.palm_in_tool()
        lift = grasp.copy()
        lift[2, 3] += self.lift_height
        pre_thumb = hand_targets(thumb=THUMB_PRE)
        closed = hand_targets(middle=WRAP, ring=WRAP, thumb=THUMB_WRAP)
        return [
            *transit_waypoints(env, grasp, frame @ geometry.pregrasp_in_tool(), pre_thumb),
            Waypoint(grasp, closed, steps=30, hold=6, name="close"),
            Waypoint(lift, closed, steps=30, speed=0.006, tolerance=0.002, name="lift"),
            StageWaypoint(self._carry_target, closed, steps=150, speed=0.01, rot_speed=0.04, tolerance=0.003,
                          hold=5, name="carry", on_start=self._start_carry),
            StageWaypoint(None, closed, steps=60, finger_speed=self.squeeze_speed, name="squeeze",
                          on_start=self._start_squeeze),
        ]

    def _carry_target(self, env: DexToolTask) -> np.ndarray:
        assert self._grasp_in_tool is not None
        return carry_to_goal(env, self._grasp_in_tool)

    def _start_carry(self, env: DexToolTask, wp: StageWaypoint) -> None:
        # Measured with the bottle hanging in the hand, after the lift has loaded the grasp with its weight.
        self._grasp_in_tool = measured_grasp(env)
        point, push = functional_point_in_palm(env, env.spec.rest)
        index = finger_model("index")
        # The pad faces along the push, its centre backed off the lever face by its radius plus the gap.
        solution = index.solve(point - (index.pad_radius + self.index_gap) * push, push, INDEX_SEEDS)
        self._index_hover = solution.q
        wp.fingers = with_finger(wp.fingers, "index", solution.q)

    def _start_squeeze(self, env: DexToolTask, wp: StageWaypoint) -> None:
        assert self._index_hover is not None
        index = finger_model("index")
        target = np.clip(self._index_hover + np.asarray(self.squeeze), index.lower, index.upper)
        wp.fingers = with_finger(env.robot.prev_target[6:], "index", target)
