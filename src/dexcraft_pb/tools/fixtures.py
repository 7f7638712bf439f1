"""Scene fixtures for the tools: the cloth, reference markers, the pliers block, the pen stand, goal ghosts.

Sizes come from the paper (appendix A.2): the pliers lie on a 0.04 x 0.04 x 0.03 m box and the pen stands in a
0.06 x 0.06 x 0.05 m stand. (The benchmark repo builds both twice as large, because it passes these numbers to
SAPIEN as half-sizes, and sinks the block 1.5 cm into the table; here they are full sizes and rest on z = 0.)

Reference objects sit at a fixed offset from the goal, in the goal (tool) frame, where the task needs them: in
front of the spray nozzle (the cloth), in front of the lighter and the dispenser spout, just below the pen
tip, between the plier jaws and between the stapler arm and base. The distances follow the benchmark's
``target_offset`` magnitudes (8-12 cm) where the target is beside the tool; the benchmark's axes belong to its
PartNet-Mobility models, so the directions are re-derived from each tool's own frame (front = +x).

Markers collide, except the two that sit inside a closing gap (pliers, stapler): a static collider there would
block the jaws or the arm before the closing threshold, so those two are drawn only (as the benchmark's
markers all are). Every fixture is built from primitives through ``sim/urdf.py`` and loaded through
``load_robot``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

from dexcraft_pb.sim.pose import Pose
from dexcraft_pb.sim.urdf import RGBA, Box, Cylinder, Geometry, Link, Robot, Shape, Vec3, shapes_aabb
from dexcraft_pb.tools.dispenser import DispenserParams
from dexcraft_pb.tools.lighter import LighterParams
from dexcraft_pb.tools.loader import base_frame_pose, joint_index, load_robot, reset_base_frame
from dexcraft_pb.tools.pen import PenParams
from dexcraft_pb.tools.pliers import PliersParams
from dexcraft_pb.tools.registry import resolve_spec
from dexcraft_pb.tools.spec import TOOL_CONTACT, ToolParams, ToolSpec, joint_motion
from dexcraft_pb.tools.spray_bottle import SprayBottleParams
from dexcraft_pb.tools.stapler import StaplerParams

GHOST_RGBA: RGBA = (0.2, 0.9, 0.3, 0.35)
MARKER_RGBA: RGBA = (0.95, 0.45, 0.1, 1.0)
CLOTH_RGBA: RGBA = (0.85, 0.8, 0.65, 1.0)
STAND_RGBA: RGBA = (1.0, 0.824, 0.537, 1.0)  # the benchmark's stand colour, #FFD289
BLOCK_RGBA: RGBA = (0.55, 0.4, 0.25, 1.0)

# A ghost's joint is held by a motor strong enough for any gravity load; nothing else can touch a ghost.
_GHOST_HOLD_FORCE = 50.0


@dataclass(frozen=True)
class Cloth:
    """A thin static cloth panel, standing in the y-z plane of its frame (size = x thickness, y, z)."""

    size: Vec3 = (0.003, 0.16, 0.16)
    collide: bool = True
    mass: float = 0.05  # loaded with a fixed base; the mass only keeps the inertial block meaningful
    fixed: bool = True
    name: str = "cloth"

    def build(self) -> Robot:
        shape = Shape(Box(self.size), collide=self.collide)
        return Robot(
            self.name, [Link(self.name, self.mass, (shape,), rgba=CLOTH_RGBA, contact=TOOL_CONTACT)], []
        )


@dataclass(frozen=True)
class ReferenceMarker:
    """A small static marker: one primitive, orientable within the marker frame."""

    name: str
    geometry: Geometry
    rpy: Vec3 = (0.0, 0.0, 0.0)
    collide: bool = True
    rgba: RGBA = MARKER_RGBA
    mass: float = 0.01
    fixed: bool = True

    @property
    def size(self) -> Vec3:
        lo, hi = shapes_aabb((Shape(self.geometry, rpy=self.rpy),))
        return (hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2])

    def build(self) -> Robot:
        # The shape always gets a collision geometry: a drawn-only marker is switched off by its collision filter
        # at load time (``load_fixture``) instead, so its AABB still frames it for the cameras' render windows.
        shape = Shape(self.geometry, rpy=self.rpy, collide=True)
        return Robot(
            self.name, [Link(self.name, self.mass, (shape,), rgba=self.rgba, contact=TOOL_CONTACT)], []
        )


@dataclass(frozen=True)
class PliersBlock:
    """The box the pliers lie on (paper: 0.04 x 0.04 x 0.03 m); a free body, as in the benchmark."""

    size: Vec3 = (0.04, 0.04, 0.03)
    mass: float = 0.1
    fixed: bool = False
    name: str = "pliers_block"

    def build(self) -> Robot:
        link = Link(self.name, self.mass, (Shape(Box(self.size)),), rgba=BLOCK_RGBA, contact=TOOL_CONTACT)
        return Robot(self.name, [link], [])


@dataclass(frozen=True)
class PenStand:
    """A square tube the pen stands in (paper: 0.06 x 0.06 x 0.05 m), open at both ends; a free body.

    ``inner`` is the square hole's side: 0.016 m leaves 2.5 mm around the 11 mm barrel, enough to lift the pen
    out without scraping while keeping it within 3 degrees of upright (its tip stands on the table).
    """

    outer: float = 0.06
    inner: float = 0.016
    height: float = 0.05
    mass: float = 0.08
    fixed: bool = False
    name: str = "pen_stand"

    @property
    def size(self) -> Vec3:
        return (self.outer, self.outer, self.height)

    def build(self) -> Robot:
        wall = (self.outer - self.inner) / 2
        offset = self.inner / 2 + wall / 2
        shapes = (
            Shape(Box((wall, self.outer, self.height)), xyz=(offset, 0.0, 0.0)),
            Shape(Box((wall, self.outer, self.height)), xyz=(-offset, 0.0, 0.0)),
            Shape(Box((self.inner, wall, self.height)), xyz=(0.0, offset, 0.0)),
            Shape(Box((self.inner, wall, self.height)), xyz=(0.0, -offset, 0.0)),
        )
        return Robot(
            self.name, [Link(self.name, self.mass, shapes, rgba=STAND_RGBA, contact=TOOL_CONTACT)], []
        )


FixtureParams = Cloth | ReferenceMarker | PliersBlock | PenStand


@dataclass(frozen=True)
class Placement:
    """A fixture and where it goes.

    ``offset`` is the fixture frame in the goal frame (references) or in the tool frame (supports);
    ``tool_lift`` is how much higher than ``ToolSpec.rest_half_height`` the tool rests on a support.
    """

    fixture: FixtureParams
    offset: Pose
    tool_lift: float = 0.0

    def world_pose(self, frame: Pose) -> Pose:
        """The fixture's world pose for a goal (or tool) frame ``frame``."""
        return frame * self.offset


def reference_for(tool: str | ToolParams | ToolSpec) -> Placement:
    """The reference object of a tool's task and its pose in the goal frame (the goal tool's base frame)."""
    spec = resolve_spec(tool)
    p = spec.params
    if isinstance(p, SprayBottleParams):
        # Cloth 8 cm in front of the nozzle tip, at nozzle height, facing the nozzle.
        nozzle_z = p.height / 2 - p.head_height / 2
        return Placement(Cloth(), Pose((p.head_front + p.nozzle_length + 0.08, 0.0, nozzle_z)))
    if isinstance(p, LighterParams):
        # A candle-like post 10 cm in front of and 10 cm above the lighter (the benchmark's [0.1, 0, 0.1]).
        return Placement(ReferenceMarker("lighter_marker", Cylinder(0.01, 0.04)), Pose((0.10, 0.0, 0.10)))
    if isinstance(p, DispenserParams):
        # A dish facing the spout, 8 cm in front of and 12 cm above the origin (3 cm beyond the spout tip).
        marker = ReferenceMarker("dispenser_marker", Cylinder(0.025, 0.004), rpy=(0.0, math.pi / 2, 0.0))
        return Placement(marker, Pose((0.08, 0.0, 0.12)))
    if isinstance(p, PenParams):
        # A paper-like disc 2 cm below the pen tip.
        marker = ReferenceMarker("pen_marker", Cylinder(0.02, 0.003))
        return Placement(marker, Pose((0.0, 0.0, -spec.rest_half_height - 0.02)))
    if isinstance(p, PliersParams):
        # A wire across the jaws, 3 cm from the pivot; drawn only so the jaws can close on it. It is 8 cm long so it
        # sticks out on both sides of the jaws, where the cameras see it (the goal is observed through it).
        marker = ReferenceMarker("pliers_marker", Cylinder(0.004, 0.08), collide=False)
        return Placement(marker, Pose((0.03, 0.0, 0.0)))
    if isinstance(p, StaplerParams):
        # A few sheets of paper on the base under the front of the arm; drawn only so the arm can close. They are
        # 8 cm wide so they stick out on both sides of the stapler, where the cameras see them.
        plate_top = p.plate_height - p.height / 2
        marker = ReferenceMarker("stapler_marker", Box((0.04, 0.08, 0.003)), collide=False)
        return Placement(marker, Pose((p.length / 2 - 0.03, 0.0, plate_top + 0.002)))
    raise ValueError(f"no reference object for tool {spec.name!r}")


def support_for(tool: str | ToolParams | ToolSpec) -> Placement | None:
    """The fixture a tool starts on or in (pliers: the block; pen: the stand), posed in the tool's rest frame.

    Use it with the tool's spawn pose: ``placement.world_pose(tool_pose)``, where ``tool_pose`` is the rest
    pose raised by ``placement.tool_lift``. Tools that start on the bare table return None.
    """
    spec = resolve_spec(tool)
    if isinstance(spec.params, PliersParams):
        block = PliersBlock()
        cx, cy = _rest_com_xy(spec)
        # The block sits under the pliers' centre of mass so they balance on it.
        offset = Pose((round(cx, 3), round(cy, 3), -spec.rest_half_height - block.size[2] / 2))
        return Placement(block, offset, tool_lift=block.size[2])
    if isinstance(spec.params, PenParams):
        stand = PenStand()
        return Placement(stand, Pose((0.0, 0.0, stand.height / 2 - spec.rest_half_height)))
    return None


def _rest_com_xy(spec: ToolSpec) -> tuple[float, float]:
    """Tool centre of mass at rest in its frame, from each link's COM (the shape centre unless set)."""
    robot = spec.params.build()
    joint = robot.joint(spec.joint_name)
    total, moment = 0.0, np.zeros(3)
    for link in robot.links:
        lo, hi = shapes_aabb(link.shapes)
        centre = np.asarray(
            link.com if link.com is not None else [(a + b) / 2 for a, b in zip(lo, hi, strict=True)]
        )
        if link.name == joint.child:
            transform = joint_motion(joint, spec.rest)
            centre = transform[:3, :3] @ centre + transform[:3, 3]
        total += link.mass
        moment += link.mass * centre
    com = moment / total
    return float(com[0]), float(com[1])


def load_fixture(
    client: BulletClient,
    fixture: FixtureParams,
    pose: Pose,
    cache_dir: str | os.PathLike[str] | None = None,
) -> int:
    """Load a fixture at ``pose`` (its frame) and return the body id."""
    body = load_robot(client, fixture.build(), pose, fixed_base=fixture.fixed, cache_dir=cache_dir)
    if isinstance(fixture, ReferenceMarker) and not fixture.collide:
        for link in range(-1, client.getNumJoints(body)):
            client.setCollisionFilterGroupMask(body, link, 0, 0)  # drawn only: touches nothing
    return body


def ghost_robot(robot: Robot, rgba: RGBA = GHOST_RGBA) -> Robot:
    """A visual-only copy of ``robot``: the same links and joints, no collision shapes at all, one colour."""
    links = [
        replace(
            link,
            shapes=tuple(replace(s, collide=False, rgba=rgba) for s in link.shapes if s.visible),
            rgba=rgba,
            contact=None,
        )
        for link in robot.links
    ]
    return Robot(f"{robot.name}_ghost", links, list(robot.joints))


@dataclass
class GhostHandle:
    """A loaded goal ghost: a fixed, collision-free copy of a tool whose joint is held where it is put."""

    client: BulletClient
    body_id: int
    spec: ToolSpec
    joint_index: int
    joint_target: float = 0.0

    def pose(self) -> Pose:
        return base_frame_pose(self.client, self.body_id)

    def joint_position(self) -> float:
        return float(self.client.getJointState(self.body_id, self.joint_index)[0])

    def place(self, pose: Pose, joint_position: float | None = None) -> None:
        """Move the ghost to ``pose`` with the joint at ``joint_position`` (default: rest) and hold it."""
        reset_base_frame(self.client, self.body_id, pose)
        self.joint_target = self.spec.rest if joint_position is None else joint_position
        self.client.resetJointState(self.body_id, self.joint_index, self.joint_target, 0.0)
        self.client.setJointMotorControl2(
            self.body_id,
            self.joint_index,
            pybullet.POSITION_CONTROL,
            targetPosition=self.joint_target,
            force=_GHOST_HOLD_FORCE,
        )


def load_ghost(
    client: BulletClient,
    tool: str | ToolParams | ToolSpec,
    pose: Pose,
    joint_position: float | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
) -> GhostHandle:
    """Load the translucent green goal ghost of a tool at ``pose`` (fixed base, no collision shapes)."""
    spec = resolve_spec(tool)
    robot = ghost_robot(spec.params.build())
    body = load_robot(client, robot, pose, fixed_base=True, cache_dir=cache_dir)
    for link in range(-1, client.getNumJoints(body)):
        # No shapes means no contacts already; the empty filter also keeps ray tests and queries off it.
        client.setCollisionFilterGroupMask(body, link, 0, 0)
    handle = GhostHandle(client, body, spec, joint_index(client, body, spec.joint_name))
    handle.place(pose, joint_position)
    return handle
