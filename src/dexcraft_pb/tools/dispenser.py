"""Pump (lotion) dispenser: a bottle, a collar, and a pump head with a spout that is pressed down.

Sizes follow reference/robot_assets.md §5.2 (bottle Ø 0.06-0.07, 0.15-0.20 tall, head 0.025-0.035 wide with a
0.025-0.04 spout, total 0.20-0.25). Real lotion pumps travel 8-12 mm; the stroke here is 20 mm so that the
paper benchmark's threshold (0.015 m, set on a scaled PartNet-Mobility pump) is reachable with margin.

Frame: bottle axis = z, spout toward +x, origin at mid height (0.104 above the table when standing). Joint
``pump_joint``: prismatic along -z; ``q > 0`` presses the head down. Range [0, 0.02] m; success
``q >= 0.015``. Spring: 2 N (a lotion pump's return force is a few newtons; a LEAP fingertip pushes 6-9 N,
reference/pybullet_grasping.md §2). Physical stop: the head's underside lands on the collar 0.5 mm past the
limit. The pump stem is drawn but not collided (the head slides over it). Mass 0.2 kg, centre of mass set low
(liquid).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from dexcraft_pb.sim.urdf import Box, Cylinder, Joint, Link, Robot, Shape
from dexcraft_pb.tools.spec import (
    BODY_RGBA,
    DARK_RGBA,
    PART_RGBA,
    TOOL_CONTACT,
    ToolParams,
    ToolSpec,
    cylinder_inertia,
    make_spec,
)


@dataclass(frozen=True)
class DispenserParams(ToolParams):
    """Dispenser dimensions (m), masses (kg), stroke (m) and spring (N)."""

    name: ClassVar[str] = "dispenser"

    bottle_radius: float = 0.032
    bottle_height: float = 0.14
    shoulder_radius: float = 0.022
    shoulder_height: float = 0.012
    collar_radius: float = 0.015
    collar_height: float = 0.016
    stem_radius: float = 0.004
    head_radius: float = 0.014
    head_height: float = 0.02
    spout_length: float = 0.035  # beyond the head's edge
    spout_size: float = 0.008  # square cross-section
    body_mass: float = 0.19
    head_mass: float = 0.01
    body_com_height: float = 0.06
    stroke: float = 0.02
    stop_margin: float = 0.0005
    threshold: float = 0.015
    spring_force: float = 2.0
    max_joint_velocity: float = 3.0

    @property
    def head_bottom(self) -> float:
        """Height of the head's underside above the table at rest."""
        return self.bottle_height + self.shoulder_height + self.collar_height + self.stroke + self.stop_margin

    @property
    def height(self) -> float:
        return self.head_bottom + self.head_height

    def build(self) -> Robot:
        z0 = self.height / 2.0
        collar_top = self.bottle_height + self.shoulder_height + self.collar_height
        body = Link(
            "body",
            self.body_mass,
            (
                Shape(
                    Cylinder(self.bottle_radius, self.bottle_height),
                    xyz=(0.0, 0.0, self.bottle_height / 2 - z0),
                ),
                Shape(
                    Cylinder(self.shoulder_radius, self.shoulder_height),
                    xyz=(0.0, 0.0, self.bottle_height + self.shoulder_height / 2 - z0),
                ),
                Shape(
                    Cylinder(self.collar_radius, self.collar_height),
                    xyz=(0.0, 0.0, collar_top - self.collar_height / 2 - z0),
                    rgba=DARK_RGBA,
                ),
                # The stem is drawn only: the head slides down over it.
                Shape(
                    Cylinder(self.stem_radius, self.head_bottom - collar_top + self.head_height / 2),
                    xyz=(0.0, 0.0, (collar_top + self.head_bottom + self.head_height / 2) / 2 - z0),
                    collide=False,
                    rgba=DARK_RGBA,
                ),
            ),
            com=(0.0, 0.0, self.body_com_height - z0),
            inertia_diag=cylinder_inertia(self.body_mass, self.bottle_radius, self.bottle_height),
            rgba=BODY_RGBA,
            contact=TOOL_CONTACT,
        )
        spout_x = self.head_radius + self.spout_length / 2 - 0.004  # overlaps the head by 4 mm
        head = Link(
            "head",
            self.head_mass,
            (
                Shape(Cylinder(self.head_radius, self.head_height), xyz=(0.0, 0.0, self.head_height / 2)),
                Shape(
                    Box((self.spout_length + 0.004, self.spout_size, self.spout_size)),
                    xyz=(spout_x, 0.0, self.head_height - self.spout_size / 2 - 0.002),
                ),
                Shape(
                    Cylinder(0.002, 0.006),
                    xyz=(self.head_radius + self.spout_length - 0.003, 0.0, self.head_height - 0.006 - 0.004),
                    collide=False,  # the outlet under the spout tip, drawn only
                    rgba=DARK_RGBA,
                ),
            ),
            rgba=PART_RGBA,
            contact=TOOL_CONTACT,
        )
        joint = Joint(
            "pump_joint",
            "prismatic",
            "body",
            "head",
            xyz=(0.0, 0.0, self.head_bottom - z0),
            axis=(0.0, 0.0, -1.0),
            lower=0.0,
            upper=self.stroke,
            effort=20.0,
            velocity=self.max_joint_velocity,
        )
        return Robot(self.name, [body, head], [joint])

    def spec(self) -> ToolSpec:
        robot = self.build()
        return make_spec(
            self,
            robot,
            joint_name="pump_joint",
            rest=0.0,
            threshold=self.threshold,
            direction=">=",
            spring_force=self.spring_force,
            max_joint_velocity=self.max_joint_velocity,
            rest_half_height=self.height / 2,
            rest_rpy=(0.0, 0.0, 0.0),
            functional_point_local=(0.0, 0.0, self.head_height),
            press_direction_local=(0.0, 0.0, -1.0),
            mass_range=(0.15, 0.30),
        )
