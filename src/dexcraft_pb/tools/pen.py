"""Click (retractable) pen: a barrel with a tip and a clip, and a push button on top.

Sizes follow reference/robot_assets.md §5.2: 0.135-0.145 long, barrel Ø 0.010-0.012, button Ø 0.006-0.008
protruding 0.01-0.015, button travel 0.004-0.008. A metal-clip pen weighs 10-20 g; 18 g here.

Frame: pen axis = z with the button up, the clip on +x, origin at mid length (0.071 above the table when the
pen stands on its tip, as it does in its stand). Joint ``button_joint``: prismatic along -z; ``q > 0`` presses
the button. Range [0, 0.007] m; success ``q >= 0.005`` (the paper benchmark's threshold). The bistable click
mechanism is not modelled: the button returns on release. Spring: 1 N (a real click pen needs 2-4 N; the
benchmark's pen spring is about 0.1 N; 1 N keeps the button up while the pen is carried and leaves a LEAP
fingertip a wide margin). Physical stop: the button's underside lands on the barrel top 0.5 mm past the limit.
Masses: 18 g in total; the button link carries 8 g because in a real click pen the button drives the (metal)
refill and its spring. This also matters numerically: a 2 g button pinched between a 16-50 g fingertip and the
barrel was pushed through the stop at 10 N, 5 g let a 50 g thumb tip sink it 1.5 mm into the stop at 15 N, and
8 g holds a 20 N press within 0.6 mm of the stop (measured with a force-capped contact probe).
"""

from __future__ import annotations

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
class PenParams(ToolParams):
    """Pen dimensions (m), masses (kg), button travel (m) and spring (N)."""

    name: ClassVar[str] = "pen"

    barrel_radius: float = 0.0055
    barrel_length: float = 0.116
    tip_radius: float = 0.0025
    tip_length: float = 0.010
    clip_length: float = 0.040
    clip_width: float = 0.004
    clip_thickness: float = 0.0015
    button_radius: float = 0.0035
    button_length: float = 0.008
    barrel_mass: float = 0.010
    button_mass: float = 0.008  # button + the refill it drives; see the module note
    travel: float = 0.007
    stop_margin: float = 0.0005
    threshold: float = 0.005
    spring_force: float = 1.0
    max_joint_velocity: float = 3.0

    @property
    def barrel_top(self) -> float:
        """Height of the barrel's top above the table when the pen stands on its tip."""
        return self.tip_length + self.barrel_length

    @property
    def height(self) -> float:
        return self.barrel_top + self.travel + self.stop_margin + self.button_length

    def build(self) -> Robot:
        z0 = self.height / 2.0
        barrel = Link(
            "barrel",
            self.barrel_mass,
            (
                Shape(
                    Cylinder(self.tip_radius, self.tip_length),
                    xyz=(0.0, 0.0, self.tip_length / 2 - z0),
                    rgba=METAL_RGBA,
                ),
                Shape(
                    Cylinder(self.barrel_radius, self.barrel_length),
                    xyz=(0.0, 0.0, self.tip_length + self.barrel_length / 2 - z0),
                ),
                Shape(
                    Box((self.clip_thickness, self.clip_width, self.clip_length)),
                    xyz=(
                        self.barrel_radius + self.clip_thickness / 2,
                        0.0,
                        self.barrel_top - 0.004 - self.clip_length / 2 - z0,
                    ),
                    rgba=METAL_RGBA,
                ),
            ),
            # On the axis: the light clip would pull the shape-box centre 1.5 mm sideways and tip the pen.
            com=(0.0, 0.0, (self.tip_length + self.barrel_top) / 2 - z0),
            rgba=BODY_RGBA,
            contact=TOOL_CONTACT,
        )
        gap = self.travel + self.stop_margin
        button = Link(
            "button",
            self.button_mass,
            (
                Shape(
                    Cylinder(self.button_radius, self.button_length), xyz=(0.0, 0.0, self.button_length / 2)
                ),
                # The plunger is drawn only: it runs inside the barrel.
                Shape(
                    Cylinder(0.0022, gap + 0.004),
                    xyz=(0.0, 0.0, -(gap + 0.004) / 2),
                    collide=False,
                    rgba=DARK_RGBA,
                ),
            ),
            rgba=PART_RGBA,
            contact=TOOL_CONTACT,
        )
        joint = Joint(
            "button_joint",
            "prismatic",
            "barrel",
            "button",
            xyz=(0.0, 0.0, self.barrel_top + gap - z0),
            axis=(0.0, 0.0, -1.0),
            lower=0.0,
            upper=self.travel,
            effort=10.0,
            velocity=self.max_joint_velocity,
        )
        return Robot(self.name, [barrel, button], [joint])

    def spec(self) -> ToolSpec:
        robot = self.build()
        return make_spec(
            self,
            robot,
            joint_name="button_joint",
            rest=0.0,
            threshold=self.threshold,
            direction=">=",
            spring_force=self.spring_force,
            max_joint_velocity=self.max_joint_velocity,
            rest_half_height=self.height / 2,
            rest_rpy=(0.0, 0.0, 0.0),
            functional_point_local=(0.0, 0.0, self.button_length),
            press_direction_local=(0.0, 0.0, -1.0),
            mass_range=(0.008, 0.025),
        )
