"""A small URDF writer: robots and tools are parameter tables turned into URDF text by this module.

Only primitive shapes (box, cylinder, sphere, capsule) are written: they are fast in PyBullet, exact in
pytorch-kinematics, and need no mesh files. Units are metres, kilograms and radians; ``rpy`` is the URDF
fixed-axis roll-pitch-yaw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from xml.sax.saxutils import escape

Vec3 = tuple[float, float, float]
RGBA = tuple[float, float, float, float]

ZERO3: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Box:
    size: Vec3  # full extents (x, y, z), metres


@dataclass(frozen=True)
class Cylinder:
    radius: float
    length: float  # along the shape's local z


@dataclass(frozen=True)
class Sphere:
    radius: float


@dataclass(frozen=True)
class Capsule:
    radius: float
    length: float  # cylinder part along local z, without the two end caps


Geometry = Box | Cylinder | Sphere | Capsule


@dataclass(frozen=True)
class Shape:
    """One collision (and, by default, visual) primitive placed in its link frame."""

    geometry: Geometry
    xyz: Vec3 = ZERO3
    rpy: Vec3 = ZERO3
    rgba: RGBA | None = None  # None: the link's colour
    collide: bool = True
    visible: bool = True


@dataclass(frozen=True)
class Contact:
    """URDF ``<contact>`` parameters that PyBullet reads (lateral friction is multiplied between bodies)."""

    lateral_friction: float = 1.0
    spinning_friction: float = 0.005
    rolling_friction: float = 0.0
    friction_anchor: bool = True


@dataclass(frozen=True)
class Link:
    name: str
    mass: float
    shapes: tuple[Shape, ...] = ()
    com: Vec3 | None = None  # None: the centre of the shapes' bounding box
    inertia_diag: Vec3 | None = None  # None: solid box of the shapes' bounding box
    rgba: RGBA = (0.7, 0.7, 0.7, 1.0)
    contact: Contact | None = None


@dataclass(frozen=True)
class Joint:
    name: str
    type: str  # revolute | prismatic | fixed | continuous
    parent: str
    child: str
    xyz: Vec3 = ZERO3
    rpy: Vec3 = ZERO3
    axis: Vec3 = (0.0, 0.0, 1.0)
    lower: float = 0.0
    upper: float = 0.0
    effort: float = 1.0
    velocity: float = 1.0
    damping: float = 0.0
    friction: float = 0.0


@dataclass
class Robot:
    name: str
    links: list[Link] = field(default_factory=list)
    joints: list[Joint] = field(default_factory=list)

    def link(self, name: str) -> Link:
        for link in self.links:
            if link.name == name:
                return link
        raise KeyError(name)

    def joint(self, name: str) -> Joint:
        for joint in self.joints:
            if joint.name == name:
                return joint
        raise KeyError(name)


def _fmt(values: tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def _rpy_matrix(rpy: Vec3) -> list[list[float]]:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]


def _local_half_extents(geometry: Geometry) -> Vec3:
    if isinstance(geometry, Box):
        return (geometry.size[0] / 2, geometry.size[1] / 2, geometry.size[2] / 2)
    if isinstance(geometry, Cylinder):
        return (geometry.radius, geometry.radius, geometry.length / 2)
    if isinstance(geometry, Sphere):
        return (geometry.radius,) * 3
    return (geometry.radius, geometry.radius, geometry.length / 2 + geometry.radius)


def shapes_aabb(shapes: tuple[Shape, ...]) -> tuple[Vec3, Vec3]:
    """Axis-aligned bounds of the shapes in the link frame (conservative for rotated shapes)."""
    lo = [math.inf] * 3
    hi = [-math.inf] * 3
    for shape in shapes:
        half = _local_half_extents(shape.geometry)
        rot = _rpy_matrix(shape.rpy)
        for axis in range(3):
            reach = sum(abs(rot[axis][k]) * half[k] for k in range(3))
            lo[axis] = min(lo[axis], shape.xyz[axis] - reach)
            hi[axis] = max(hi[axis], shape.xyz[axis] + reach)
    return (lo[0], lo[1], lo[2]), (hi[0], hi[1], hi[2])


def _inertial(link: Link) -> tuple[Vec3, Vec3]:
    if link.shapes:
        lo, hi = shapes_aabb(link.shapes)
        centre = tuple((a + b) / 2 for a, b in zip(lo, hi, strict=True))
        size = tuple(max(b - a, 1e-3) for a, b in zip(lo, hi, strict=True))
    else:
        centre, size = ZERO3, (0.01, 0.01, 0.01)
    com = link.com if link.com is not None else centre
    if link.inertia_diag is not None:
        return com, link.inertia_diag
    sx, sy, sz = size
    m = link.mass
    return com, (m * (sy**2 + sz**2) / 12, m * (sx**2 + sz**2) / 12, m * (sx**2 + sy**2) / 12)


def _geometry_xml(geometry: Geometry) -> str:
    if isinstance(geometry, Box):
        return f'<box size="{_fmt(geometry.size)}"/>'
    if isinstance(geometry, Cylinder):
        return f'<cylinder radius="{geometry.radius:.9g}" length="{geometry.length:.9g}"/>'
    if isinstance(geometry, Sphere):
        return f'<sphere radius="{geometry.radius:.9g}"/>'
    return f'<capsule radius="{geometry.radius:.9g}" length="{geometry.length:.9g}"/>'


def _link_xml(link: Link) -> list[str]:
    com, inertia = _inertial(link)
    out = [f'  <link name="{escape(link.name)}">']
    if link.contact is not None:
        c = link.contact
        out += [
            "    <contact>",
            f'      <lateral_friction value="{c.lateral_friction:.9g}"/>',
            f'      <spinning_friction value="{c.spinning_friction:.9g}"/>',
            f'      <rolling_friction value="{c.rolling_friction:.9g}"/>',
        ]
        if c.friction_anchor:
            out.append("      <friction_anchor/>")
        out.append("    </contact>")
    out += [
        "    <inertial>",
        f'      <origin xyz="{_fmt(com)}" rpy="0 0 0"/>',
        f'      <mass value="{link.mass:.9g}"/>',
        f'      <inertia ixx="{inertia[0]:.9g}" ixy="0" ixz="0" iyy="{inertia[1]:.9g}" iyz="0" '
        f'izz="{inertia[2]:.9g}"/>',
        "    </inertial>",
    ]
    for shape in link.shapes:
        origin = f'<origin xyz="{_fmt(shape.xyz)}" rpy="{_fmt(shape.rpy)}"/>'
        if shape.visible:
            rgba = shape.rgba if shape.rgba is not None else link.rgba
            out += [
                "    <visual>",
                f"      {origin}",
                f"      <geometry>{_geometry_xml(shape.geometry)}</geometry>",
                # Materials are shared by name in a URDF, so each colour gets its own name.
                f'      <material name="rgba_{_fmt(rgba).replace(" ", "_")}"><color rgba="{_fmt(rgba)}"/></material>',
                "    </visual>",
            ]
        if shape.collide:
            out += [
                "    <collision>",
                f"      {origin}",
                f"      <geometry>{_geometry_xml(shape.geometry)}</geometry>",
                "    </collision>",
            ]
    out.append("  </link>")
    return out


def _joint_xml(joint: Joint) -> list[str]:
    out = [
        f'  <joint name="{escape(joint.name)}" type="{joint.type}">',
        f'    <parent link="{escape(joint.parent)}"/>',
        f'    <child link="{escape(joint.child)}"/>',
        f'    <origin xyz="{_fmt(joint.xyz)}" rpy="{_fmt(joint.rpy)}"/>',
    ]
    if joint.type != "fixed":
        out.append(f'    <axis xyz="{_fmt(joint.axis)}"/>')
        out.append(f'    <dynamics damping="{joint.damping:.9g}" friction="{joint.friction:.9g}"/>')
    if joint.type in ("revolute", "prismatic"):
        out.append(
            f'    <limit lower="{joint.lower:.9g}" upper="{joint.upper:.9g}" '
            f'effort="{joint.effort:.9g}" velocity="{joint.velocity:.9g}"/>'
        )
    out.append("  </joint>")
    return out


def robot_to_urdf(robot: Robot, header: str = "") -> str:
    """URDF text for ``robot``; links and joints are written in the order given."""
    lines = ['<?xml version="1.0"?>']
    if header:
        lines.append(f"<!-- {escape(header)} -->")
    lines.append(f'<robot name="{escape(robot.name)}">')
    for link in robot.links:
        lines += _link_xml(link)
    for joint in robot.joints:
        lines += _joint_xml(joint)
    lines.append("</robot>")
    return "\n".join(lines) + "\n"
