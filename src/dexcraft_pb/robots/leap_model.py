"""Parameter tables of the right LEAP hand and the builder that turns them into a URDF description.

Kinematics (joint origins, axes, limits), link names, masses and collision boxes follow the public LEAP hand
URDF (reference/robot_assets.md §1). Collisions are primitive boxes; each fingertip gets a capsule contact pad
on its flexion side (-x of the fingertip frame), about the size of the real silicone pad. Joint names are
"0".."15" as in the official URDF; the root link is ``palm_lower`` (fingers along +x, palm side -z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dexcraft_pb.sim.urdf import Box, Capsule, Contact, Joint, Link, Robot, Shape, Vec3

HALF_PI = math.pi / 2

HAND_CONTACT = Contact(lateral_friction=1.0, spinning_friction=0.005, rolling_friction=0.0, friction_anchor=True)

LEAP_RGBA = (0.15, 0.15, 0.15, 1.0)
PAD_RGBA = (0.95, 0.95, 0.95, 1.0)


@dataclass(frozen=True)
class LeapJointSpec:
    name: str
    parent: str
    child: str
    xyz: Vec3
    rpy: Vec3
    lower: float
    upper: float


@dataclass(frozen=True)
class LeapHandParams:
    """Everything that defines the generated LEAP hand; change a field to make a variant.

    Attributes:
        effort: joint torque limit, N·m (the real Dynamixel limit used by LEAP).
        velocity: joint speed limit, rad/s.
        pad_radius: fingertip contact-pad capsule radius, m.
        pad_length: fingertip pad cylinder length (without caps), m.
        joint_damping: URDF joint damping.
    """

    effort: float = 0.95
    velocity: float = 8.48
    pad_radius: float = 0.0095
    pad_length: float = 0.016
    joint_damping: float = 0.01


def _finger_joints(names: tuple[str, str, str, str], suffix: str, mcp_xyz: Vec3,
                   dip_xyz: Vec3) -> list[LeapJointSpec]:
    """One finger's MCP-flex, MCP-side, PIP and DIP joints (all axes (0, 0, -1) in the child frame)."""
    mcp, side, pip, dip = names
    mcp_link, pip_link, dip_link, tip_link = (f"mcp_joint{suffix}", f"pip{suffix}", f"dip{suffix}",
                                              f"fingertip{suffix}")
    return [
        LeapJointSpec(mcp, "palm_lower", mcp_link, mcp_xyz, (HALF_PI, HALF_PI, 0.0), -0.314, 2.23),
        LeapJointSpec(side, mcp_link, pip_link, (-0.0122, 0.0381, 0.0145), (-HALF_PI, 0.0, HALF_PI),
                      -1.047, 1.047),
        LeapJointSpec(pip, pip_link, dip_link, (0.015, 0.0143, -0.013), (HALF_PI, -HALF_PI, 0.0), -0.506, 1.885),
        LeapJointSpec(dip, dip_link, tip_link, dip_xyz, (0.0, 0.0, 0.0), -0.366, 2.042),
    ]


def leap_joint_specs() -> list[LeapJointSpec]:
    """The 16 LEAP joints, declared finger by finger (index, middle, ring, thumb)."""
    specs = _finger_joints(("1", "0", "2", "3"), "", (-0.0070, 0.0230, -0.0187), (0.0, -0.0361, 0.0002))
    specs += _finger_joints(("5", "4", "6", "7"), "_2", (-0.0071, -0.0224, -0.0187), (0.0, -0.0361, 0.0002))
    specs += _finger_joints(("9", "8", "10", "11"), "_3", (-0.00709, -0.0678, -0.0187), (0.0, -0.03609, 0.0002))
    specs += [
        LeapJointSpec("12", "palm_lower", "thumb_temp_base", (-0.0693, -0.0012, -0.0216), (0.0, HALF_PI, 0.0),
                      -0.349, 2.094),
        LeapJointSpec("13", "thumb_temp_base", "thumb_pip", (0.0, 0.0143, -0.013), (HALF_PI, -HALF_PI, 0.0),
                      -0.47, 2.443),
        LeapJointSpec("14", "thumb_pip", "thumb_dip", (0.0, 0.0145, -0.017), (-HALF_PI, 0.0, 0.0), -1.20, 1.90),
        LeapJointSpec("15", "thumb_dip", "thumb_fingertip", (0.0, 0.0466, 0.0002), (0.0, 0.0, math.pi),
                      -1.34, 1.88),
    ]
    return specs


def _boxes(*entries: tuple[Vec3, Vec3] | tuple[Vec3, Vec3, Vec3]) -> tuple[Shape, ...]:
    shapes = []
    for entry in entries:
        centre, size = entry[0], entry[1]
        rpy = entry[2] if len(entry) == 3 else (0.0, 0.0, 0.0)
        shapes.append(Shape(Box(size), xyz=centre, rpy=rpy))
    return tuple(shapes)


PALM_SHAPES = _boxes(
    ((-0.009, 0.008, -0.011), (0.022, 0.026, 0.034)),
    ((-0.009, -0.037, -0.011), (0.022, 0.026, 0.034)),
    ((-0.009, -0.082, -0.011), (0.022, 0.026, 0.034)),
    ((-0.066, -0.078, -0.0115), (0.058, 0.02, 0.046), (0.0, 0.0, -0.2967)),
    ((-0.03, -0.035, -0.003), (0.02, 0.12, 0.03)),
    ((-0.032, -0.035, -0.024), (0.01, 0.12, 0.02), (0.0, 0.785, 0.0)),
    ((-0.048, -0.033, -0.0115), (0.024, 0.116, 0.046)),
    ((-0.078, -0.053, -0.0115), (0.044, 0.052, 0.046)),
    ((-0.098, -0.009, -0.006), (0.004, 0.036, 0.034)),
    ((-0.078, -0.003, 0.01), (0.044, 0.056, 0.004)),
)
MCP_SHAPES = _boxes(
    ((0.0, 0.018, 0.0147), (0.02, 0.006, 0.034)),
    ((-0.027, 0.042, 0.015), (0.028, 0.04, 0.02)),
    ((-0.0262, 0.02, 0.0146), (0.034, 0.006, 0.02)),
    ((-0.0295, 0.035, 0.029), (0.02, 0.024, 0.008)),
    ((0.0, 0.005, 0.03), (0.014, 0.02, 0.004)),
    ((0.0, 0.005, -0.001), (0.014, 0.02, 0.004)),
)
PIP_SHAPES = _boxes(((0.0075, -0.0002, -0.011), (0.034, 0.026, 0.022)))
DIP_SHAPES = _boxes(
    ((0.0, -0.02, 0.015), (0.016, 0.006, 0.026)),
    ((0.0, -0.016, 0.015), (0.02, 0.004, 0.034)),
    ((0.0, -0.0045, 0.03), (0.014, 0.02, 0.004)),
    ((0.0, -0.0045, 0.0), (0.014, 0.02, 0.004)),
    ((0.0075, -0.035, 0.015), (0.034, 0.022, 0.026)),
)
FINGERTIP_SHAPES = _boxes(
    ((0.0, -0.017, 0.015), (0.02, 0.006, 0.03)),
    ((0.0, -0.006, 0.03), (0.014, 0.022, 0.004)),
    ((0.0, -0.006, -0.001), (0.014, 0.022, 0.004)),
)
THUMB_BASE_SHAPES = _boxes(((0.0075, -0.0002, -0.011), (0.034, 0.026, 0.022)))
THUMB_PIP_SHAPES = _boxes(
    ((0.0, 0.0, -0.0015), (0.018, 0.033, 0.004)),
    ((0.0, 0.015, -0.013), (0.014, 0.004, 0.02)),
    ((0.0, -0.015, -0.013), (0.014, 0.004, 0.02)),
)
THUMB_DIP_SHAPES = _boxes(
    ((0.0, 0.0105, -0.014), (0.02, 0.04, 0.024)),
    ((0.0, 0.031, -0.015), (0.02, 0.004, 0.032)),
    ((0.0, 0.042, 0.001), (0.014, 0.02, 0.004)),
    ((0.0, 0.042, -0.029), (0.014, 0.02, 0.004)),
    ((-0.0135, 0.0175, -0.011656), (0.01, 0.024, 0.018)),
)
THUMB_TIP_SHAPES = _boxes(
    ((0.0, -0.0085, -0.015), (0.02, 0.036, 0.024)),
    ((0.0, -0.029, -0.014), (0.02, 0.004, 0.03)),
    ((0.015, -0.0175, -0.0115), (0.008, 0.024, 0.018)),
)

MASSES = {
    "palm_lower": 0.237, "mcp_joint": 0.044, "pip": 0.032, "dip": 0.037, "fingertip": 0.016,
    "thumb_temp_base": 0.032, "thumb_pip": 0.003, "thumb_dip": 0.038, "thumb_fingertip": 0.049,
}  # fmt: skip

# Fixed tip frames (the 5-keypoint variant and fingertip targets): parent, xyz in the parent frame.
TIP_HEADS = {
    "index_tip_head": ("fingertip", (0.0, -0.048, 0.015)),
    "middle_tip_head": ("fingertip_2", (0.0, -0.048, 0.015)),
    "ring_tip_head": ("fingertip_3", (0.0, -0.048, 0.015)),
    "thumb_tip_head": ("thumb_fingertip", (0.0, -0.060, -0.015)),
}
TIP_HEAD_MASS = 0.001


def _pad(params: LeapHandParams, centre: Vec3) -> Shape:
    # Capsule along the finger (-y of the tip frame): rotate the URDF capsule's z axis onto y.
    return Shape(Capsule(params.pad_radius, params.pad_length), xyz=centre, rpy=(HALF_PI, 0.0, 0.0),
                 rgba=PAD_RGBA)


def leap_links(params: LeapHandParams) -> list[Link]:
    """All LEAP links (palm, 16 finger links, 4 tip frames) with masses, shapes and hand friction."""

    def link(name: str, base: str, shapes: tuple[Shape, ...]) -> Link:
        return Link(name, MASSES[base], shapes, rgba=LEAP_RGBA, contact=HAND_CONTACT)

    finger_pad = _pad(params, (-0.001, -0.033, 0.015))
    thumb_pad = _pad(params, (-0.001, -0.045, -0.0145))
    links = [link("palm_lower", "palm_lower", PALM_SHAPES)]
    for suffix in ("", "_2", "_3"):
        links += [
            link(f"mcp_joint{suffix}", "mcp_joint", MCP_SHAPES),
            link(f"pip{suffix}", "pip", PIP_SHAPES),
            link(f"dip{suffix}", "dip", DIP_SHAPES),
            link(f"fingertip{suffix}", "fingertip", (*FINGERTIP_SHAPES, finger_pad)),
        ]
    links += [
        link("thumb_temp_base", "thumb_temp_base", THUMB_BASE_SHAPES),
        link("thumb_pip", "thumb_pip", THUMB_PIP_SHAPES),
        link("thumb_dip", "thumb_dip", THUMB_DIP_SHAPES),
        link("thumb_fingertip", "thumb_fingertip", (*THUMB_TIP_SHAPES, thumb_pad)),
    ]
    # Tip frames carry a tiny explicit inertial: a link without one would default to 1 kg in PyBullet.
    links += [Link(name, TIP_HEAD_MASS, (), com=(0.0, 0.0, 0.0), inertia_diag=(1e-8, 1e-8, 1e-8))
              for name in TIP_HEADS]
    return links


def leap_joints(params: LeapHandParams) -> list[Joint]:
    joints = [
        Joint(s.name, "revolute", s.parent, s.child, s.xyz, s.rpy, (0.0, 0.0, -1.0), s.lower, s.upper,
              params.effort, params.velocity, damping=params.joint_damping)
        for s in leap_joint_specs()
    ]
    joints += [Joint(f"{name}_joint", "fixed", parent, name, xyz) for name, (parent, xyz) in TIP_HEADS.items()]
    return joints


def build_leap_hand(params: LeapHandParams | None = None) -> Robot:
    """The standalone right LEAP hand, rooted at ``palm_lower``."""
    params = params or LeapHandParams()
    return Robot("leap_hand_right", leap_links(params), leap_joints(params))


def leap_joint_limits() -> dict[str, tuple[float, float]]:
    """URDF joint name -> (lower, upper), rad."""
    return {s.name: (s.lower, s.upper) for s in leap_joint_specs()}
