"""Desktop stapler: a base plate with a rear hinge post, and a top arm (with its magazine) hinged at the rear.

Sizes follow reference/robot_assets.md §5.2: 0.15-0.20 long, 0.035-0.045 wide, 0.05-0.07 tall, working stroke
0.1-0.2 rad. A plastic desktop stapler weighs 0.15-0.25 kg; 0.2 kg here, 0.06 kg of it in the arm so the
spring can hold the arm up against its own weight (gravity torque about 0.05 N·m when upright).

Frame: length along x with the stapling head at +x and the hinge at the rear (-x), width along y, origin at
the base plate's centre in x and y and at mid height of the upright stapler. The task lays the stapler on its
side (``rest_rpy`` = (pi/2, 0, 0), as in the paper: "placed lying on the table for easier grasping"), where
the tool frame is 0.02 m (half the base width) above the table. Joint ``arm_joint``: revolute about -y at the
rear hinge; ``q = 0`` is pressed shut (arm 1 mm above the base), ``q > 0`` raises the front. Range [0, 0.2]
rad; the spring holds the arm open at the upper limit, 0.2 rad (a 33 mm gap at the front). Success
``q <= 0.05`` (the benchmark's closing threshold; a 9 mm gap at the front). Spring 0.1 N·m: a finger on the
arm top 0.13 m from the hinge needs about 0.8 N with the stapler on its side. Physical stop: the arm's front
meets the base at about -0.006 rad, just past the lower limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from dexcraft_pb.sim.urdf import Box, Cylinder, Joint, Link, Robot, Shape
from dexcraft_pb.tools.spec import (
    BODY_RGBA,
    DARK_RGBA,
    METAL_RGBA,
    PART_RGBA,
    TOOL_CONTACT,
    ToolParams,
    ToolSpec,
    make_spec,
)


@dataclass(frozen=True)
class StaplerParams(ToolParams):
    """Stapler dimensions (m), masses (kg), joint range (rad) and spring (N·m)."""

    name: ClassVar[str] = "stapler"

    length: float = 0.17
    base_width: float = 0.040
    plate_height: float = 0.012
    post_length: float = 0.018
    post_width: float = 0.040  # as wide as the base, so the stapler lies flat on its side
    hinge_x: float = 0.010  # hinge axis from the rear end of the plate
    arm_start: float = 0.010  # arm geometry begins this far in front of the hinge axis
    arm_length: float = 0.148
    arm_width: float = 0.040  # likewise: base, post and arm sides share one plane
    arm_below: float = 0.017  # arm's underside below the hinge axis
    arm_above: float = 0.005  # arm's top above the hinge axis
    closed_gap: float = 0.001  # arm underside above the plate at q = 0
    press_point: float = 0.13  # functional point, distance from the hinge along the arm
    base_mass: float = 0.14
    arm_mass: float = 0.06
    open_angle: float = 0.2
    threshold: float = 0.05
    spring_force: float = 0.1
    max_joint_velocity: float = 3.0

    @property
    def hinge_height(self) -> float:
        """Hinge axis above the table when the stapler stands upright."""
        return self.plate_height + self.closed_gap + self.arm_below

    @property
    def height(self) -> float:
        """Upright height at rest: the arm's top front corner with the arm open."""
        reach = self.arm_start + self.arm_length
        return (
            self.hinge_height + reach * math.sin(self.open_angle) + self.arm_above * math.cos(self.open_angle)
        )

    def build(self) -> Robot:
        z0 = self.height / 2.0
        rear = -self.length / 2
        post_top = self.hinge_height - 0.004  # below the axis so the arm's rear swings clear of it
        base = Link(
            "base",
            self.base_mass,
            (
                Shape(
                    Box((self.length, self.base_width, self.plate_height)),
                    xyz=(0.0, 0.0, self.plate_height / 2 - z0),
                ),
                Shape(
                    Box((self.post_length, self.post_width, post_top - self.plate_height)),
                    xyz=(rear + self.post_length / 2, 0.0, (self.plate_height + post_top) / 2 - z0),
                ),
                # Drawn only: the anvil plate (flush with the base top) and the hinge pin.
                Shape(
                    Box((0.03, 0.012, 0.0005)),
                    xyz=(self.length / 2 - 0.025, 0.0, self.plate_height - 0.0002 - z0),
                    collide=False,
                    rgba=METAL_RGBA,
                ),
                Shape(
                    Cylinder(0.003, self.post_width),
                    xyz=(rear + self.hinge_x, 0.0, self.hinge_height - z0),
                    rpy=(math.pi / 2, 0.0, 0.0),
                    collide=False,
                    rgba=METAL_RGBA,
                ),
            ),
            rgba=DARK_RGBA,
            contact=TOOL_CONTACT,
        )
        arm_h = self.arm_below + self.arm_above
        arm = Link(
            "arm",
            self.arm_mass,
            (
                Shape(
                    Box((self.arm_length, self.arm_width, arm_h)),
                    xyz=(self.arm_start + self.arm_length / 2, 0.0, (self.arm_above - self.arm_below) / 2),
                ),
                Shape(
                    Box((self.arm_length * 0.6, self.arm_width * 0.7, 0.001)),
                    xyz=(self.arm_start + self.arm_length * 0.55, 0.0, self.arm_above + 0.0004),
                    collide=False,
                    rgba=BODY_RGBA,
                ),
            ),
            rgba=PART_RGBA,
            contact=TOOL_CONTACT,
        )
        joint = Joint(
            "arm_joint",
            "revolute",
            "base",
            "arm",
            xyz=(rear + self.hinge_x, 0.0, self.hinge_height - z0),
            axis=(0.0, -1.0, 0.0),
            lower=0.0,
            upper=self.open_angle,
            effort=1.0,
            velocity=self.max_joint_velocity,
        )
        return Robot(self.name, [base, arm], [joint])

    def spec(self) -> ToolSpec:
        robot = self.build()
        return make_spec(
            self,
            robot,
            joint_name="arm_joint",
            rest=self.open_angle,
            threshold=self.threshold,
            direction="<=",
            spring_force=self.spring_force,
            max_joint_velocity=self.max_joint_velocity,
            rest_half_height=self.base_width / 2,
            rest_rpy=(math.pi / 2, 0.0, 0.0),
            functional_point_local=(self.press_point, 0.0, self.arm_above),
            press_direction_local=(0.0, 0.0, -1.0),
            mass_range=(0.12, 0.30),
        )
