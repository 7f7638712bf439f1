"""Trigger spray bottle (about 500 mL): a bottle, a sprayer head with a nozzle, and a sprung trigger lever.

Sizes follow reference/robot_assets.md §5.2 (bottle Ø 0.065-0.075, 0.18-0.20 tall; lever 0.04-0.05 long,
0.015-0.02 wide, pivot under the nozzle) and the trigger of the measured grasp study
(reference/pybullet_grasping.md §2: pivot about 0.06 from the bottle axis, finger contact 0.025 below it, a
0.01 kg lever, limit 0.5 rad, spring 0.05-0.1 N·m pressed successfully by a 0.95 N·m index finger).

Frame: bottle axis = z, nozzle toward +x, origin at mid height (0.122 above the table when standing). Joint
``trigger_joint``: revolute about +y at the pivot under the head; ``q > 0`` swings the lever's lower end
toward the bottle (a squeeze). Range [0, 0.55] rad (PartNet-Mobility spray trigger: [0, 0.52]); success
``q >= 0.3`` (the paper's benchmark threshold). The spring (0.05 N·m, half the measured maximum an index
finger overcomes) holds ``q = 0``. Physical stop: a lug on the bottle shoulder that the lever's inner face
meets at 0.57 rad, so a hard squeeze cannot run the lever through the soft URDF limit. Mass 0.2 kg (half
full); the body's centre of mass is set low (liquid), not at the shape centre. The trigger link carries 20 g
(the lever and the pump piston it drives): with 10 g the lever was squeezed through the lug by an 18 N
fingertip press, with 20 g the lug holds up to about 18 N at the pad (0.5 N·m); a 36 N press still forces it
to about 0.74 rad.
"""

from __future__ import annotations

import math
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
class SprayBottleParams(ToolParams):
    """Spray bottle dimensions (m), masses (kg), joint range (rad) and spring (N·m)."""

    name: ClassVar[str] = "spray_bottle"

    bottle_radius: float = 0.033
    bottle_height: float = 0.18
    shoulder_radius: float = 0.024
    shoulder_height: float = 0.012
    neck_radius: float = 0.014
    neck_height: float = 0.016
    head_back: float = 0.025  # head extends this far behind the bottle axis
    head_front: float = 0.07  # ...and this far in front of it
    head_width: float = 0.032
    head_height: float = 0.036
    nozzle_radius: float = 0.006
    nozzle_length: float = 0.012
    pivot_x: float = 0.062  # trigger pivot, from the bottle axis
    pivot_drop: float = 0.002  # pivot below the head's underside, so the lever's top clears the head
    lever_gap: float = 0.003  # lever geometry starts this far below the pivot (clearance while rotating)
    lever_length: float = 0.040
    lever_width: float = 0.02
    lever_thickness: float = 0.008
    pad_depth: float = 0.028  # functional point below the pivot (the measured study used 0.025)
    body_mass: float = 0.18
    trigger_mass: float = 0.02  # lever + the pump piston it drives; see the module note
    body_com_height: float = 0.085  # above the table: a half-full bottle's liquid sits low
    upper: float = 0.55
    stop_margin: float = 0.02  # the lug stops the lever this far past ``upper``
    threshold: float = 0.3
    spring_force: float = 0.05
    max_joint_velocity: float = 3.0

    @property
    def height(self) -> float:
        return self.bottle_height + self.shoulder_height + self.neck_height + self.head_height

    @property
    def pivot_z(self) -> float:
        """Pivot height above the table."""
        return self.bottle_height + self.shoulder_height + self.neck_height - self.pivot_drop

    def build(self) -> Robot:
        z0 = self.height / 2.0  # table height of the tool frame
        neck_top = self.bottle_height + self.shoulder_height + self.neck_height
        head_cx = (self.head_front - self.head_back) / 2.0
        body_shapes = [
            Shape(
                Cylinder(self.bottle_radius, self.bottle_height), xyz=(0.0, 0.0, self.bottle_height / 2 - z0)
            ),
            Shape(
                Cylinder(self.shoulder_radius, self.shoulder_height),
                xyz=(0.0, 0.0, self.bottle_height + self.shoulder_height / 2 - z0),
            ),
            Shape(
                Cylinder(self.neck_radius, self.neck_height),
                xyz=(0.0, 0.0, neck_top - self.neck_height / 2 - z0),
                rgba=DARK_RGBA,
            ),
            Shape(
                Box((self.head_front + self.head_back, self.head_width, self.head_height)),
                xyz=(head_cx, 0.0, neck_top + self.head_height / 2 - z0),
                rgba=DARK_RGBA,
            ),
            Shape(
                Cylinder(self.nozzle_radius, self.nozzle_length),
                xyz=(self.head_front + self.nozzle_length / 2, 0.0, neck_top + self.head_height / 2 - z0),
                rpy=(0.0, math.pi / 2, 0.0),
                rgba=DARK_RGBA,
            ),
            self._stop_lug(z0),
        ]
        body = Link(
            "body",
            self.body_mass,
            tuple(body_shapes),
            com=(0.0, 0.0, self.body_com_height - z0),
            inertia_diag=cylinder_inertia(self.body_mass, self.bottle_radius, self.bottle_height),
            rgba=BODY_RGBA,
            contact=TOOL_CONTACT,
        )
        lever_cz = -(self.lever_gap + self.lever_length / 2)
        trigger = Link(
            "trigger",
            self.trigger_mass,
            (
                Shape(
                    Box((self.lever_thickness, self.lever_width, self.lever_length)), xyz=(0.0, 0.0, lever_cz)
                ),
                # The pin is drawn but does not collide: it would overlap the head at the pivot.
                Shape(
                    Cylinder(0.003, self.lever_width),
                    rpy=(math.pi / 2, 0.0, 0.0),
                    collide=False,
                    rgba=DARK_RGBA,
                ),
            ),
            rgba=PART_RGBA,
            contact=TOOL_CONTACT,
        )
        joint = Joint(
            "trigger_joint",
            "revolute",
            "body",
            "trigger",
            xyz=(self.pivot_x, 0.0, self.pivot_z - z0),
            axis=(0.0, 1.0, 0.0),
            lower=0.0,
            upper=self.upper,
            effort=1.0,
            velocity=self.max_joint_velocity,
        )
        return Robot(self.name, [body, trigger], [joint])

    def _stop_lug(self, z0: float) -> Shape:
        """A block on the shoulder whose face is the lever's inner face rotated to ``upper + stop_margin``."""
        angle = self.upper + self.stop_margin
        depth = 0.006
        span = 0.012  # the lower part of the lever is what meets the lug
        cx = -(self.lever_thickness / 2 + depth / 2)
        cz = -(self.lever_gap + self.lever_length - span / 2)
        # Rotation about +y by ``angle`` (the joint's motion) applied to the lug centre in the lever frame.
        x = cx * math.cos(angle) + cz * math.sin(angle)
        z = -cx * math.sin(angle) + cz * math.cos(angle)
        return Shape(
            Box((depth, self.lever_width, span)),
            xyz=(self.pivot_x + x, 0.0, self.pivot_z - z0 + z),
            rpy=(0.0, angle, 0.0),
            rgba=DARK_RGBA,
        )

    def spec(self) -> ToolSpec:
        robot = self.build()
        pad = (self.lever_thickness / 2, 0.0, -self.pad_depth)
        return make_spec(
            self,
            robot,
            joint_name="trigger_joint",
            rest=0.0,
            threshold=self.threshold,
            direction=">=",
            spring_force=self.spring_force,
            max_joint_velocity=self.max_joint_velocity,
            rest_half_height=self.height / 2,
            rest_rpy=(0.0, 0.0, 0.0),
            functional_point_local=pad,
            press_direction_local=(-1.0, 0.0, 0.0),
            mass_range=(0.15, 0.30),
        )
