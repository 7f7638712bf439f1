"""Flip-top (Zippo-type) lighter: a case with a chimney, and a hollow lid hinged at the rear top edge.

Sizes follow reference/robot_assets.md §5.2: case cross-section 38 × 13 mm, 55-57 mm tall, lid about 21 mm of
the height, hinge on one narrow side, axis along the 13 mm thickness, about 60 g in total (Zippo "Regular").

Frame: +x toward the lid's free (front) edge, y along the thickness, origin at mid height (0.029 above the
table when standing). Joint ``lid_joint``: revolute about -y through the case's rear top edge; ``q > 0`` lifts
the front of the lid. Range [0, 2.4] rad (the benchmark's PartNet-Mobility lid: [0, 2.41]); success
``q >= 0.5`` (the benchmark's threshold). The lid overhangs the case front by a 4 mm lip: its underside is the
functional point a thumb pushes up. The benchmark's lighter has no spring; a weak one (0.02 N·m, about 6x the
lid's gravity torque) is used here so the lid stays shut while the lighter is carried and every tool has the
same contract. Physical stop: at about pi the lid's rear wall meets the case's rear face (natural geometry,
beyond the 2.4 limit). The lid is a 1.5 mm shell so the chimney fits inside it with clearance; nothing touches
over the range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from dexcraft_pb.sim.urdf import Box, Cylinder, Joint, Link, Robot, Shape
from dexcraft_pb.tools.spec import (
    DARK_RGBA,
    METAL_RGBA,
    PART_RGBA,
    TOOL_CONTACT,
    ToolParams,
    ToolSpec,
    make_spec,
)


@dataclass(frozen=True)
class LighterParams(ToolParams):
    """Lighter dimensions (m), masses (kg), joint range (rad) and spring (N·m)."""

    name: ClassVar[str] = "lighter"

    length: float = 0.038  # x
    thickness: float = 0.013  # y
    case_height: float = 0.036
    lid_height: float = 0.021
    seam: float = 0.001  # gap between case top and lid, so the two never touch at the hinge line
    lip: float = 0.004  # lid overhang at the front: the thumb's push surface
    lip_height: float = 0.004
    wall: float = 0.0015
    chimney_size: tuple[float, float, float] = (0.014, 0.008, 0.014)
    chimney_x: float = 0.025  # chimney centre, measured from the hinge (rear face)
    case_mass: float = 0.045
    lid_mass: float = 0.015
    upper: float = 2.4
    threshold: float = 0.5
    spring_force: float = 0.02
    max_joint_velocity: float = 3.0

    @property
    def height(self) -> float:
        return self.case_height + self.seam + self.lid_height

    def build(self) -> Robot:
        z0 = self.height / 2.0
        top = self.case_height - z0  # case top in the tool frame
        cx, cy, cz = self.chimney_size
        chimney_centre_x = -self.length / 2 + self.chimney_x
        case = Link(
            "case",
            self.case_mass,
            (
                Shape(
                    Box((self.length, self.thickness, self.case_height)),
                    xyz=(0.0, 0.0, top - self.case_height / 2),
                ),
                Shape(Box((cx, cy, cz)), xyz=(chimney_centre_x, 0.0, top + cz / 2), rgba=METAL_RGBA),
                # The flint wheel is drawn only: a real wheel sits between the chimney walls.
                Shape(
                    Cylinder(0.0035, 0.005),
                    xyz=(chimney_centre_x - cx / 2 - 0.0035, 0.0, top + 0.006),
                    rpy=(math.pi / 2, 0.0, 0.0),
                    collide=False,
                    rgba=DARK_RGBA,
                ),
            ),
            rgba=METAL_RGBA,
            contact=TOOL_CONTACT,
        )
        lid = Link("lid", self.lid_mass, self._lid_shapes(), rgba=PART_RGBA, contact=TOOL_CONTACT)
        joint = Joint(
            "lid_joint",
            "revolute",
            "case",
            "lid",
            xyz=(-self.length / 2, 0.0, top),
            axis=(0.0, -1.0, 0.0),
            lower=0.0,
            upper=self.upper,
            effort=1.0,
            velocity=self.max_joint_velocity,
        )
        return Robot(self.name, [case, lid], [joint])

    def _lid_shapes(self) -> tuple[Shape, ...]:
        """A shell in the hinge frame: x from the rear face forward, z up from the hinge line."""
        w, s = self.wall, self.seam
        full = self.length + self.lip
        inner_h = self.lid_height - w
        half_t = self.thickness / 2
        return (
            Shape(Box((full, self.thickness, w)), xyz=(full / 2, 0.0, s + self.lid_height - w / 2)),  # top
            Shape(Box((w, self.thickness, inner_h)), xyz=(w / 2, 0.0, s + inner_h / 2)),  # rear wall
            Shape(
                Box((w, self.thickness, inner_h - self.lip_height)),
                xyz=(full - w / 2, 0.0, s + self.lip_height + (inner_h - self.lip_height) / 2),
            ),  # front wall, above the lip
            Shape(
                Box((self.lip, self.thickness, self.lip_height)),
                xyz=(self.length + self.lip / 2, 0.0, s + self.lip_height / 2),
            ),
            Shape(Box((full, w, inner_h)), xyz=(full / 2, half_t - w / 2, s + inner_h / 2)),  # side walls
            Shape(Box((full, w, inner_h)), xyz=(full / 2, -half_t + w / 2, s + inner_h / 2)),
            # The hinge barrel is drawn only: it would overlap the case edge it turns on.
            Shape(
                Cylinder(0.0015, self.thickness * 0.6),
                rpy=(math.pi / 2, 0.0, 0.0),
                collide=False,
                rgba=DARK_RGBA,
            ),
        )

    def spec(self) -> ToolSpec:
        robot = self.build()
        lip_underside = (self.length + self.lip / 2, 0.0, self.seam)
        return make_spec(
            self,
            robot,
            joint_name="lid_joint",
            rest=0.0,
            threshold=self.threshold,
            direction=">=",
            spring_force=self.spring_force,
            max_joint_velocity=self.max_joint_velocity,
            rest_half_height=self.height / 2,
            rest_rpy=(0.0, 0.0, 0.0),
            functional_point_local=lip_underside,
            press_direction_local=(0.0, 0.0, 1.0),
            mass_range=(0.04, 0.08),
        )
