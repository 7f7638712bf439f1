"""Parameter tables of the UFACTORY xArm6 and the xArm6 + LEAP assembly.

Joint origins, axes, limits, efforts and link masses are the xArm6 URDF values (reference/robot_assets.md
§2.1); collisions are primitives sized from the link bounding boxes (§2.3), so no mesh is needed.

Hand mount: a 15 mm adapter plate on the flange, and ``palm_lower`` fixed to it with rpy (π, 0, 0) — the back
of the palm on the plate, the palm facing out along the flange z axis, the fingers along the flange x axis,
and the palm's centre on the flange axis. This is how a LEAP hand bolts to an arm through its rear plate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from dexcraft_pb.robots.leap_model import LeapHandParams, leap_joints, leap_links
from dexcraft_pb.sim.urdf import Box, Capsule, Cylinder, Joint, Link, Robot, Shape, Sphere, Vec3

HALF_PI = math.pi / 2
TWO_PI = 2 * math.pi
ARM_RGBA = (0.92, 0.92, 0.92, 1.0)

# name: (parent, child, xyz, rpy, lower, upper, effort N·m, velocity rad/s); every axis is the child z.
XARM6_JOINTS: dict[str, tuple[str, str, Vec3, Vec3, float, float, float, float]] = {
    "joint1": ("link_base", "link1", (0.0, 0.0, 0.267), (0.0, 0.0, 0.0), -TWO_PI, TWO_PI, 50.0, 3.14),
    "joint2": ("link1", "link2", (0.0, 0.0, 0.0), (-HALF_PI, 0.0, 0.0), -2.059, 2.0944, 50.0, 3.14),
    "joint3": ("link2", "link3", (0.0535, -0.2845, 0.0), (0.0, 0.0, 0.0), -3.927, 0.19198, 32.0, 3.14),
    "joint4": ("link3", "link4", (0.0775, 0.3425, 0.0), (-HALF_PI, 0.0, 0.0), -TWO_PI, TWO_PI, 32.0, 3.14),
    "joint5": ("link4", "link5", (0.0, 0.0, 0.0), (HALF_PI, 0.0, 0.0), -1.69297, math.pi, 32.0, 3.14),
    "joint6": ("link5", "link6", (0.076, 0.097, 0.0), (-HALF_PI, 0.0, 0.0), -TWO_PI, TWO_PI, 20.0, 3.14),
}

XARM6_MASSES = {"link_base": 2.7, "link1": 2.16, "link2": 1.71, "link3": 1.384, "link4": 1.115,
                "link5": 1.275, "link6": 0.1096}

_LINK2_LENGTH = math.hypot(0.0535, 0.2845)
XARM6_SHAPES: dict[str, tuple[Shape, ...]] = {
    "link_base": (Shape(Cylinder(0.063, 0.155), xyz=(0.0, 0.0, 0.0775)),),
    "link1": (Shape(Cylinder(0.048, 0.16), xyz=(0.0, 0.0, -0.032)),),
    "link2": (
        Shape(Capsule(0.045, _LINK2_LENGTH), xyz=(0.02675, -0.14225, 0.0),
              rpy=(HALF_PI, 0.0, math.atan2(0.0535, 0.2845))),
        Shape(Cylinder(0.048, 0.12), xyz=(0.0, 0.0, 0.03)),
        Shape(Cylinder(0.045, 0.12), xyz=(0.0535, -0.2845, 0.03)),
    ),
    "link3": (
        Shape(Sphere(0.042)),
        Shape(Box((0.085, 0.21, 0.07)), xyz=(0.0775, 0.064, 0.0)),
    ),
    "link4": (Shape(Cylinder(0.0425, 0.2105), xyz=(0.0, 0.0, -0.0678)),),
    "link5": (
        Shape(Cylinder(0.0375, 0.075)),
        Shape(Cylinder(0.0375, 0.07), xyz=(0.076, 0.035, 0.0), rpy=(HALF_PI, 0.0, 0.0)),
    ),
    "link6": (Shape(Cylinder(0.0375, 0.028), xyz=(0.0, 0.0, -0.014)),),
}


@dataclass(frozen=True)
class XArm6LeapParams:
    """The arm + hand assembly; change a field to make a variant.

    Attributes:
        plate_thickness: adapter plate between flange and palm back, m.
        plate_radius: adapter plate radius, m.
        plate_mass: kg.
        arm_joint_damping: URDF damping of the arm joints.
        hand: the LEAP hand parameters.
    """

    plate_thickness: float = 0.015
    plate_radius: float = 0.04
    plate_mass: float = 0.08
    arm_joint_damping: float = 0.1
    hand: LeapHandParams = field(default_factory=LeapHandParams)

    def palm_mount(self) -> tuple[Vec3, Vec3]:
        """``palm_lower`` origin (xyz, rpy) in the plate frame (plate frame = flange frame shifted +z).

        The palm's bounding box centre is at (-0.049, -0.035) and its back at z = +0.012 in ``palm_lower``;
        rpy (π, 0, 0) maps it onto the flange axis with the back on the plate's outer face.
        """
        return (0.049, -0.035, self.plate_thickness + 0.012), (math.pi, 0.0, 0.0)


def xarm6_links(params: XArm6LeapParams) -> list[Link]:
    return [Link(name, XARM6_MASSES[name], XARM6_SHAPES[name], rgba=ARM_RGBA) for name in XARM6_MASSES]


def xarm6_joints(params: XArm6LeapParams) -> list[Joint]:
    return [
        Joint(name, "revolute", parent, child, xyz, rpy, (0.0, 0.0, 1.0), lower, upper, effort, velocity,
              damping=params.arm_joint_damping)
        for name, (parent, child, xyz, rpy, lower, upper, effort, velocity) in XARM6_JOINTS.items()
    ]


def build_xarm6_leap(params: XArm6LeapParams | None = None) -> Robot:
    """xArm6 with the LEAP hand on its flange; the root is ``link_base`` and the TCP is ``palm_lower``."""
    params = params or XArm6LeapParams()
    plate = Link("leap_mount", params.plate_mass,
                 (Shape(Cylinder(params.plate_radius, params.plate_thickness),
                        xyz=(0.0, 0.0, params.plate_thickness / 2)),),
                 rgba=(0.3, 0.3, 0.35, 1.0))
    palm_xyz, palm_rpy = params.palm_mount()
    links = [*xarm6_links(params), plate, *leap_links(params.hand)]
    joints = [
        *xarm6_joints(params),
        Joint("flange_to_mount", "fixed", "link6", "leap_mount"),
        Joint("mount_to_palm", "fixed", "leap_mount", "palm_lower", palm_xyz, palm_rpy),
        *leap_joints(params.hand),
    ]
    return Robot("xarm6_leap", links, joints)


def xarm6_joint_limits() -> dict[str, tuple[float, float]]:
    return {name: (spec[4], spec[5]) for name, spec in XARM6_JOINTS.items()}
