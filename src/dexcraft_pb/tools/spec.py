"""What every articulated tool shares: the parameter base class, the task-facing ``ToolSpec`` and helpers.

Conventions (all tools):
- The tool frame is the URDF base-link frame. +z is up when the tool stands in its usual pose, +x is the
  tool's "front" (where the nozzle, spout, jaws or stapler head point), y completes a right-handed frame.
- The origin sits at mid height of the tool as it stands (on the body's axis; at the pivot for the pliers),
  so a tool resting in ``rest_rpy`` has its frame ``rest_half_height`` above the table (world z = 0 is the
  table-top surface).
- Exactly one functional joint per tool: ``q = 0`` is the mechanical zero (trigger/lid/pump/button released;
  jaws/stapler arm closed). The return spring drives the joint to ``rest``, which is always one end of the
  range; ``threshold`` is on the far side, and the joint's far end stops on real geometry (a physical stop)
  just past the URDF limit (the lighter's lid: at about pi), because PyBullet joint limits yield under a
  sustained push on a light link.
- Units: metres, kilograms, radians, newtons (prismatic springs) and newton-metres (revolute springs).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
from scipy.spatial.transform import Rotation

from dexcraft_pb.sim.pose import Pose
from dexcraft_pb.sim.urdf import RGBA, Contact, Joint, Robot, Vec3

Direction = Literal[">=", "<="]
JointType = Literal["revolute", "prismatic"]

# Tool surface contact (reference/pybullet_grasping.md, recommended set): Bullet multiplies the two bodies'
# lateral friction, so 1.0 here gives an effective 1.0 against the LEAP pads; the anchor cuts slip 3-10x.
TOOL_LATERAL_FRICTION = 1.0
TOOL_SPINNING_FRICTION = 0.005
TOOL_ROLLING_FRICTION = 0.0
TOOL_CONTACT = Contact(
    lateral_friction=TOOL_LATERAL_FRICTION,
    spinning_friction=TOOL_SPINNING_FRICTION,
    rolling_friction=TOOL_ROLLING_FRICTION,
    friction_anchor=True,
)

# Colours are data, not behaviour; one place keeps the six tools visually consistent.
BODY_RGBA: RGBA = (0.85, 0.85, 0.88, 1.0)
PART_RGBA: RGBA = (0.15, 0.35, 0.85, 1.0)  # the moving part, so it stands out in renders
DARK_RGBA: RGBA = (0.12, 0.12, 0.12, 1.0)
METAL_RGBA: RGBA = (0.6, 0.62, 0.66, 1.0)


@dataclass(frozen=True)
class Spring:
    """The return spring, emulated by a weak implicit ``POSITION_CONTROL`` motor toward ``target``.

    PyBullet has no URDF joint springs. An explicit torque spring made a free bottle chatter and walk
    (reference pitfall 8), so the spring is the joint motor itself: it pulls toward ``target`` with at most
    ``max_force`` (N·m for revolute, N for prismatic). Because the motor saturates almost at once, it acts
    like a pre-loaded, nearly constant-force spring. ``max_joint_velocity`` (rad/s or m/s) is applied with
    ``changeDynamics``; PyBullet applies it to every degree of freedom of the body, base included.
    """

    target: float
    max_force: float
    position_gain: float = 0.1
    velocity_gain: float = 1.0
    max_joint_velocity: float = 3.0


@dataclass(frozen=True)
class ToolSpec:
    """Task-facing facts about one tool variant (everything an env, an expert or a test needs).

    Attributes:
        name: tool name, one of ``TOOL_NAMES``.
        joint_name / joint_type / moving_link: the functional joint and its child link (URDF names).
        lower, upper: the URDF joint limits (rad or m).
        rest: where the spring holds the joint (``lower`` or ``upper``).
        threshold, direction: success is ``q >= threshold`` or ``q <= threshold``.
        spring: the return-spring motor settings.
        rest_half_height: height of the tool frame above the table when resting in ``rest_rpy`` (m).
        rest_rpy: fixed-axis roll-pitch-yaw of the tool resting on the table (the stapler lies on its side).
        functional_point: where a finger presses, in the tool frame with the joint at ``rest`` (m).
        press_direction: unit push direction at that point, in the tool frame, joint at ``rest``.
        functional_point_local / press_direction_local: the same in the moving link's frame.
        lever_arm: distance of the functional point from the joint axis (m); 1.0 for prismatic joints.
        mass: nominal total mass (kg); mass_range: the documented plausible range for variants (kg).
        params: the parameter record that built this tool.
    """

    name: str
    joint_name: str
    joint_type: JointType
    moving_link: str
    lower: float
    upper: float
    rest: float
    threshold: float
    direction: Direction
    spring: Spring
    rest_half_height: float
    rest_rpy: Vec3
    functional_point: Vec3
    press_direction: Vec3
    functional_point_local: Vec3
    press_direction_local: Vec3
    lever_arm: float
    mass: float
    mass_range: tuple[float, float]
    params: ToolParams

    def is_triggered(self, q: float) -> bool:
        """Whether joint position ``q`` is past the success threshold."""
        return q >= self.threshold if self.direction == ">=" else q <= self.threshold

    @property
    def pressed_end(self) -> float:
        """The joint limit on the threshold side (the far end from rest)."""
        return self.upper if self.direction == ">=" else self.lower

    def rest_pose(self, xy: tuple[float, float] = (-0.1, 0.0), yaw: float = 0.0) -> Pose:
        """The tool resting on the table at ``xy`` (m), turned by ``yaw`` (rad) about world z."""
        rot = _rpy_to_matrix((0.0, 0.0, yaw)) @ _rpy_to_matrix(self.rest_rpy)
        quat = _matrix_to_quat_xyzw(rot)
        return Pose((float(xy[0]), float(xy[1]), self.rest_half_height), quat)


class ToolParams(ABC):
    """Base of the six frozen parameter dataclasses; a variant is ``dataclasses.replace(params, ...)``."""

    name: ClassVar[str]

    @abstractmethod
    def build(self) -> Robot:
        """The tool as a primitive-shape ``Robot`` (base link first, then the moving link)."""

    @abstractmethod
    def spec(self) -> ToolSpec:
        """The task-facing record for this variant."""


def _rpy_to_matrix(rpy: Vec3) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _matrix_to_quat_xyzw(rot: np.ndarray) -> tuple[float, float, float, float]:
    quat = Rotation.from_matrix(rot).as_quat()
    # Rounding keeps exact zeros exact (and drops -0.0), so specs compare equal across platforms.
    x, y, z, w = (round(float(v), 12) + 0.0 for v in quat)
    return (x, y, z, w)


def joint_motion(joint: Joint, q: float) -> np.ndarray:
    """4x4 child frame in the parent frame at joint position ``q`` (the origin, then the joint motion)."""
    origin = np.eye(4)
    origin[:3, :3] = _rpy_to_matrix(joint.rpy)
    origin[:3, 3] = joint.xyz
    axis = np.asarray(joint.axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    motion = np.eye(4)
    if joint.type == "prismatic":
        motion[:3, 3] = axis * q
    elif joint.type in ("revolute", "continuous"):
        k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
        motion[:3, :3] = np.eye(3) + math.sin(q) * k + (1.0 - math.cos(q)) * (k @ k)
    return origin @ motion


def local_to_tool(joint: Joint, q: float, point: Vec3, direction: Vec3) -> tuple[Vec3, Vec3]:
    """A moving-link point and direction expressed in the tool frame at joint position ``q``."""
    transform = joint_motion(joint, q)
    p = transform[:3, :3] @ np.asarray(point) + transform[:3, 3]
    d = transform[:3, :3] @ np.asarray(direction)
    return _vec(p), _vec(d)


def lever_arm(joint: Joint, point: Vec3) -> float:
    """Distance from the joint axis (through the child-frame origin) to ``point`` in the child frame."""
    if joint.type == "prismatic":
        return 1.0
    axis = np.asarray(joint.axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    p = np.asarray(point, dtype=float)
    return float(np.linalg.norm(p - axis * float(p @ axis)))


def _vec(values: np.ndarray) -> Vec3:
    return (
        round(float(values[0]), 12) + 0.0,
        round(float(values[1]), 12) + 0.0,
        round(float(values[2]), 12) + 0.0,
    )


def make_spec(
    params: ToolParams,
    robot: Robot,
    *,
    joint_name: str,
    rest: float,
    threshold: float,
    direction: Direction,
    spring_force: float,
    max_joint_velocity: float,
    rest_half_height: float,
    rest_rpy: Vec3,
    functional_point_local: Vec3,
    press_direction_local: Vec3,
    mass_range: tuple[float, float],
) -> ToolSpec:
    """Assemble a ``ToolSpec`` from the built robot, deriving limits, masses and tool-frame points from it."""
    joint = robot.joint(joint_name)
    if joint.type not in ("revolute", "prismatic"):
        raise ValueError(f"functional joint {joint_name!r} must be revolute or prismatic, not {joint.type}")
    point, direction_vec = local_to_tool(joint, rest, functional_point_local, press_direction_local)
    return ToolSpec(
        name=params.name,
        joint_name=joint_name,
        joint_type=joint.type,  # type: ignore[arg-type]
        moving_link=joint.child,
        lower=joint.lower,
        upper=joint.upper,
        rest=rest,
        threshold=threshold,
        direction=direction,
        spring=Spring(target=rest, max_force=spring_force, max_joint_velocity=max_joint_velocity),
        rest_half_height=rest_half_height,
        rest_rpy=rest_rpy,
        functional_point=point,
        press_direction=direction_vec,
        functional_point_local=functional_point_local,
        press_direction_local=press_direction_local,
        lever_arm=lever_arm(joint, functional_point_local),
        mass=round(sum(link.mass for link in robot.links), 9),
        mass_range=mass_range,
        params=params,
    )


def cylinder_inertia(mass: float, radius: float, length: float) -> Vec3:
    """Diagonal inertia of a solid cylinder whose axis is z (kg·m^2)."""
    side = mass * (3.0 * radius**2 + length**2) / 12.0
    return (side, side, mass * radius**2 / 2.0)
