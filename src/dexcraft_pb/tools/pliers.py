"""Combination pliers (about 6.5 in): two crossing halves, each a jaw and the opposite handle, on one pivot.

Sizes follow reference/robot_assets.md §5.2: 0.152-0.203 overall, jaw 0.03-0.04 (here 0.042 from the pivot),
handles 0.015-0.02 wide and about 0.01 thick; a 6.5 in pair weighs about 0.18 kg. The halves cross as on real
pliers (one half's jaw is on +y, its handle on -y) and overlap only in the pivot disc, where they are stacked
in two layers 1 mm apart so they never touch there.

Frame: the pliers lie flat in the xy plane, jaws toward +x, origin at the pivot at mid thickness (0.006 above
the table when lying flat; the task sets them on a 0.04 x 0.04 x 0.03 m block, see tools/fixtures.py). Joint
``pivot_joint``: revolute about -z; ``q = 0`` is closed (jaw faces 1 mm apart), ``q > 0`` opens the moving
half's jaw toward -y and its handle toward +y. Range [0, 0.3] rad; the spring holds the pliers open at the
upper limit, 0.3 rad (jaw tips 13 mm apart, handle ends about 6 cm apart: a span a hand can squeeze). Success
``q <= 0.05`` (the benchmark's closing threshold, 3 mm tip gap). Spring 0.08 N·m: about 1 N on the handle 82
mm from the pivot, and twice the worst gravity torque of the moving half (0.037 N·m with the pliers on edge),
so they stay open however they are held. Physical stop: the jaw tips meet at about -0.024 rad, just past the
lower limit.
"""

from __future__ import annotations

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
class PliersParams(ToolParams):
    """Pliers dimensions (m), masses (kg), joint range (rad) and spring (N·m)."""

    name: ClassVar[str] = "pliers"

    thickness: float = 0.010  # jaws and pivot
    handle_thickness: float = 0.012
    layer_gap: float = 0.001  # between the two halves' pivot discs
    pivot_radius: float = 0.011
    jaw_start: float = 0.0125  # jaws and handles begin this far from the pivot, clear of the other disc
    jaw_length: float = 0.042  # pivot to tip
    jaw_width: float = 0.009
    jaw_gap: float = 0.001  # between the jaw faces at q = 0
    handle_length: float = 0.125  # pivot to handle end
    handle_width: float = 0.014
    handle_gap: float = 0.008  # between the handles at q = 0
    grip_point: float = 0.08  # functional point, distance along the handle from the pivot
    half_mass: float = 0.09
    open_angle: float = 0.3
    threshold: float = 0.05
    spring_force: float = 0.08
    max_joint_velocity: float = 3.0

    def _half(
        self, side: float, layer: float, grip_rgba: tuple[float, float, float, float]
    ) -> tuple[Shape, ...]:
        """One half at q = 0: jaw on ``side`` (+1/-1 in y), handle on the other side, disc in ``layer``."""
        t, g = self.thickness, self.layer_gap
        layer_t = t / 2 - g / 2
        layer_z = layer * (g / 2 + layer_t / 2)
        neck = self.jaw_start + 0.001
        jaw_y = side * (self.jaw_gap / 2 + self.jaw_width / 2)
        handle_y = -side * (self.handle_gap / 2 + self.handle_width / 2)
        jaw_len = self.jaw_length - self.jaw_start
        handle_len = self.handle_length - self.jaw_start
        return (
            Shape(Cylinder(self.pivot_radius, layer_t), xyz=(0.0, 0.0, layer_z), rgba=METAL_RGBA),
            # Necks join the disc to the jaw and handle inside this half's own layer only.
            Shape(Box((neck, self.jaw_width, layer_t)), xyz=(neck / 2, jaw_y, layer_z), rgba=METAL_RGBA),
            Shape(
                Box((neck, self.handle_width, layer_t)), xyz=(-neck / 2, handle_y, layer_z), rgba=METAL_RGBA
            ),
            Shape(
                Box((jaw_len, self.jaw_width, t)),
                xyz=(self.jaw_start + jaw_len / 2, jaw_y, 0.0),
                rgba=METAL_RGBA,
            ),
            Shape(
                Box((handle_len, self.handle_width, self.handle_thickness)),
                xyz=(-(self.jaw_start + handle_len / 2), handle_y, 0.0),
                rgba=grip_rgba,
            ),
        )

    def build(self) -> Robot:
        fixed = Link("fixed_half", self.half_mass, self._half(+1.0, -1.0, DARK_RGBA), contact=TOOL_CONTACT)
        moving = Link("moving_half", self.half_mass, self._half(-1.0, +1.0, PART_RGBA), contact=TOOL_CONTACT)
        joint = Joint(
            "pivot_joint",
            "revolute",
            "fixed_half",
            "moving_half",
            axis=(0.0, 0.0, -1.0),
            lower=0.0,
            upper=self.open_angle,
            effort=1.0,
            velocity=self.max_joint_velocity,
        )
        return Robot(self.name, [fixed, moving], [joint])

    def spec(self) -> ToolSpec:
        robot = self.build()
        outer_face = self.handle_gap / 2 + self.handle_width
        return make_spec(
            self,
            robot,
            joint_name="pivot_joint",
            rest=self.open_angle,
            threshold=self.threshold,
            direction="<=",
            spring_force=self.spring_force,
            max_joint_velocity=self.max_joint_velocity,
            rest_half_height=self.handle_thickness / 2,
            rest_rpy=(0.0, 0.0, 0.0),
            functional_point_local=(-self.grip_point, outer_face, 0.0),
            press_direction_local=(0.0, -1.0, 0.0),
            mass_range=(0.12, 0.25),
        )
