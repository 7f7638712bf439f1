"""Parameter tables of the right Shadow hand (Dexonomy's 22-joint model) and its URDF builder.

Kinematics follow Dexonomy's MuJoCo model (reference/robot_assets.md §3.1): joint names FFJ4..THJ1 without a
prefix, MuJoCo body positions as joint origins and MuJoCo axes in the child frame. The URDF root ``root`` is
Dexonomy's hand-root frame, 0.034 m below ``palm`` (fingers along +z, first finger at +x, palm side -y), so
a Dexonomy qpos (root pose + 22 joints) applies to this model unchanged.

Collisions are primitives: MuJoCo's capsules, cylinders, spheres and palm boxes, with capsule distal
phalanges. Link masses are estimates (the source model's are not in the reference tables): about 0.6 kg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dexcraft_pb.robots.leap_model import HAND_CONTACT
from dexcraft_pb.sim.urdf import Box, Capsule, Cylinder, Joint, Link, Robot, Shape, Sphere, Vec3

HALF_PI = math.pi / 2
SHADOW_RGBA = (0.2, 0.2, 0.22, 1.0)
ROOT_TO_PALM_Z = 0.034

J3_RANGE = (-0.261799, 1.5708)
J12_RANGE = (0.0, 1.5708)
J4_RANGE = (-0.349066, 0.349066)


@dataclass(frozen=True)
class ShadowJointSpec:
    name: str
    parent: str
    child: str
    xyz: Vec3
    rpy: Vec3
    axis: Vec3
    lower: float
    upper: float


@dataclass(frozen=True)
class ShadowHandParams:
    """Attributes:
    effort: joint torque limit, N·m.
    velocity: joint speed limit, rad/s.
    joint_damping: URDF joint damping.
    """

    effort: float = 2.0
    velocity: float = 4.0
    joint_damping: float = 0.01


def _finger(prefix: str, knuckle_xyz: Vec3, j4_axis: Vec3, parent: str = "palm") -> list[ShadowJointSpec]:
    f = prefix.lower()
    return [
        ShadowJointSpec(f"{prefix}J4", parent, f"{f}knuckle", knuckle_xyz, (0, 0, 0), j4_axis, *J4_RANGE),
        ShadowJointSpec(f"{prefix}J3", f"{f}knuckle", f"{f}proximal", (0, 0, 0), (0, 0, 0), (1, 0, 0), *J3_RANGE),
        ShadowJointSpec(f"{prefix}J2", f"{f}proximal", f"{f}middle", (0, 0, 0.045), (0, 0, 0), (1, 0, 0),
                        *J12_RANGE),
        ShadowJointSpec(f"{prefix}J1", f"{f}middle", f"{f}distal", (0, 0, 0.025), (0, 0, 0), (1, 0, 0),
                        *J12_RANGE),
    ]


def shadow_joint_specs() -> list[ShadowJointSpec]:
    """The 22 joints, declared in Dexonomy's order."""
    specs = _finger("FF", (0.033, 0.0, 0.095), (0.0, -1.0, 0.0))
    specs += _finger("MF", (0.011, 0.0, 0.099), (0.0, -1.0, 0.0))
    specs += _finger("RF", (-0.011, 0.0, 0.095), (0.0, 1.0, 0.0))
    specs.append(ShadowJointSpec("LFJ5", "palm", "lfmetacarpal", (-0.033, 0.0, 0.02071), (0, 0, 0),
                                 (0.573576, 0.0, 0.819152), 0.0, 0.785398))
    specs += _finger("LF", (0.0, 0.0, 0.06579), (0.0, 1.0, 0.0), parent="lfmetacarpal")
    specs += [
        ShadowJointSpec("THJ5", "palm", "thbase", (0.034, -0.00858, 0.029), (0.0, math.pi / 4, 0.0),
                        (0.0, 0.0, -1.0), -1.0472, 1.0472),
        ShadowJointSpec("THJ4", "thbase", "thproximal", (0, 0, 0), (0, 0, 0), (1, 0, 0), 0.0, 1.22173),
        ShadowJointSpec("THJ3", "thproximal", "thhub", (0, 0, 0.038), (0, 0, 0), (1, 0, 0), -0.20944, 0.20944),
        ShadowJointSpec("THJ2", "thhub", "thmiddle", (0, 0, 0), (0, 0, 0), (0, -1, 0), -0.698132, 0.698132),
        ShadowJointSpec("THJ1", "thmiddle", "thdistal", (0, 0, 0.032), (0.0, 0.0, -HALF_PI), (1, 0, 0),
                        -0.261799, 1.5708),
    ]
    return specs


def _capsule_z(radius: float, half_length: float, z: float) -> Shape:
    return Shape(Capsule(radius, 2 * half_length), xyz=(0.0, 0.0, z))


PALM_BOXES: tuple[tuple[Vec3, Vec3], ...] = (  # (half-size, centre) in the palm frame
    ((0.031, 0.0035, 0.049), (0.011, 0.0085, 0.038)),
    ((0.018, 0.0085, 0.049), (-0.002, -0.0035, 0.038)),
    ((0.013, 0.0085, 0.005), (0.029, -0.0035, 0.082)),
    ((0.013, 0.007, 0.009), (0.0265, -0.001, 0.07)),
    ((0.0105, 0.0135, 0.012), (0.0315, -0.0085, 0.001)),
    ((0.011, 0.0025, 0.015), (0.0125, -0.015, 0.004)),
    ((0.009, 0.012, 0.002), (0.011, 0.0, 0.089)),
    ((0.01, 0.012, 0.02), (-0.03, 0.0, 0.009)),
)

FINGER_SHAPES = {
    "knuckle": (Shape(Cylinder(0.009, 0.018), rpy=(0.0, HALF_PI, 0.0)),),
    "proximal": (_capsule_z(0.009, 0.020, 0.025),),
    "middle": (_capsule_z(0.009, 0.0125, 0.0125),),
    "distal": (_capsule_z(0.00705, 0.012, 0.012),),
}
THUMB_SHAPES = {
    "thbase": (Shape(Sphere(0.013)),),
    "thproximal": (_capsule_z(0.0105, 0.009, 0.02),),
    "thhub": (Shape(Sphere(0.011)),),
    "thmiddle": (_capsule_z(0.009, 0.009, 0.012), Shape(Sphere(0.01), xyz=(0.0, 0.0, 0.03))),
    "thdistal": (_capsule_z(0.00918, 0.013, 0.013),),
}
MASSES = {"palm": 0.30, "knuckle": 0.008, "proximal": 0.030, "middle": 0.017, "distal": 0.012,
          "lfmetacarpal": 0.030, "thbase": 0.010, "thproximal": 0.040, "thhub": 0.005, "thmiddle": 0.020,
          "thdistal": 0.016}
TIP_MASS = 0.001
TIPS = {"fftip": ("ffdistal", 0.026), "mftip": ("mfdistal", 0.026), "rftip": ("rfdistal", 0.026),
        "lftip": ("lfdistal", 0.026), "thtip": ("thdistal", 0.0275)}


def shadow_links() -> list[Link]:
    def link(name: str, mass: float, shapes: tuple[Shape, ...]) -> Link:
        return Link(name, mass, shapes, rgba=SHADOW_RGBA, contact=HAND_CONTACT)

    # The root carries no shapes and an explicit inertial at its origin, so that PyBullet's base frame (the
    # centre of mass) is the root frame itself and the mocap constraint can target it directly.
    links = [Link("root", 0.01, (), com=(0.0, 0.0, 0.0), inertia_diag=(1e-6, 1e-6, 1e-6))]
    palm_shapes = tuple(Shape(Box((2 * h[0], 2 * h[1], 2 * h[2])), xyz=c) for h, c in PALM_BOXES)
    links.append(link("palm", MASSES["palm"], palm_shapes))
    for f in ("ff", "mf", "rf", "lf"):
        if f == "lf":
            links.append(link("lfmetacarpal", MASSES["lfmetacarpal"],
                              (Shape(Box((0.022, 0.024, 0.05)), xyz=(0.002, 0.0, 0.033)),)))
        for part in ("knuckle", "proximal", "middle", "distal"):
            links.append(link(f"{f}{part}", MASSES[part], FINGER_SHAPES[part]))
    for name, shapes in THUMB_SHAPES.items():
        links.append(link(name, MASSES[name], shapes))
    links += [Link(name, TIP_MASS, (), com=(0.0, 0.0, 0.0), inertia_diag=(1e-8, 1e-8, 1e-8)) for name in TIPS]
    return links


def build_shadow_hand(params: ShadowHandParams | None = None) -> Robot:
    """The floating right Shadow hand rooted at Dexonomy's hand-root frame."""
    params = params or ShadowHandParams()
    joints = [Joint("root_to_palm", "fixed", "root", "palm", (0.0, 0.0, ROOT_TO_PALM_Z))]
    joints += [
        Joint(s.name, "revolute", s.parent, s.child, s.xyz, s.rpy, s.axis, s.lower, s.upper, params.effort,
              params.velocity, damping=params.joint_damping)
        for s in shadow_joint_specs()
    ]
    joints += [Joint(f"{name}_joint", "fixed", parent, name, (0.0, 0.0, z)) for name, (parent, z) in TIPS.items()]
    return Robot("shadow_hand_right", shadow_links(), joints)


def shadow_joint_limits() -> dict[str, tuple[float, float]]:
    return {s.name: (s.lower, s.upper) for s in shadow_joint_specs()}
