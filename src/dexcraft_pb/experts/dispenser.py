"""Dispenser expert: a side power grasp on the bottle, carried to the goal, the pump pressed down by the thumb.

Grasp
    The same side grasp as the spray bottle (``experts.spray_bottle``): palm vertical on the bottle's right-hand
    side (tool -y), fingers horizontal, index on top, the hand turned 20° about the bottle axis. Here all three
    fingers wrap the bottle (index round the shoulder, middle and ring round the body) against the palm, and
    the thumb stays out of the grasp, free for the pump:

    - **Thumb on the pump.** Unrotated, the LEAP thumb points up along the bottle axis (palm +y); curling its MCP
      and IP joints bends it forward over the top with the pad facing down. An IK scan over the palm height
      reaches "pad flat on the head" (within 0.2 mm, pad normal within 15°) while the head's top is 5.5-7.5 cm
      above the palm origin; at 6.5 cm the fingers land on the shoulder and the upper body. Pressing a pump
      with the thumb while the fingers hold the bottle is how a hand-held pump is used; the index, the top
      finger here, flexes in the horizontal plane and cannot push the head down.
    - **A three-finger wrap without the thumb** holds the 0.2 kg bottle by friction through the 60° goal tilts
      (the wrapped fingertips pull it into the palm), and the thumb's 2 N press on the head is taken by the
      same grip.
    - **Thumb kept straight and up during the approach**, so it passes behind the bottle, clear of the head
      and the spout.

Stage plan (every motion is a bounded 22-D delta action through ``env.step``)
    1.-4. ``clear``, ``turn``, ``descend``, ``approach``: as the spray-bottle expert (up, turn high, down beside
       the bottle, slide in along the palm normal).
    5. ``close``: index, middle and ring to targets beyond contact (the torque cap sets the grip).
    6. ``lift``: 8 cm straight up.
    7. ``carry``: the grasp is measured and the TCP driven to ``goal @ grasp``; meanwhile the thumb is shaped
       by IK on the measured head pose to hover 5 mm above the head, pad down.
    8. ``press``: the thumb's IK target moves below the fully pressed head (stroke plus 8 mm), kept near the
       hover pose, so the thumb pushes the head down along the pump axis and the torque cap sets the force;
       the episode ends once the pump is past its threshold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dexcraft_pb.experts.base import Waypoint, carry_to_goal, measured_grasp
from dexcraft_pb.experts.spray_bottle import (
    WRAP,
    SideGrasp,
    StagedExpert,
    StageWaypoint,
    finger_model,
    functional_point_in_palm,
    hand_targets,
    transit_waypoints,
    upright_frame,
    with_finger,
)
from dexcraft_pb.tasks.base import DexToolTask

# Thumb (CMC, axial, MCP, IP) with the pad flat on the head, from the IK scan; the first IK seed.
THUMB_OVER_HEAD = (0.03, 0.73, 0.47, 0.99)
THUMB_SEEDS = (THUMB_OVER_HEAD, (0.5, 0.0, 0.8, 0.8), (0.2, 0.0, 1.0, 1.0))


@dataclass
class DispenserExpert(StagedExpert):
    """Side power grasp (index, middle, ring, palm); the thumb presses the pump head at the goal.

    Attributes:
        hand_yaw: the hand's turn about the bottle axis at the approach (rad); as for the spray bottle it keeps
            the hand's yaw within the arm's comfortable range, and it turns the spout away from the thumb.
        thumb_reach: the head's top sits this far above the palm origin (m), where the thumb reaches over it.
        thumb_gap: the thumb pad hovers this far above the head while carrying (m).
        overshoot: the press target lies this far beyond the fully pressed head (m), so the torque cap, not the
            target, sets the force.
        press_speed: finger target speed while pressing (rad/step).
        lift_height: straight lift after closing (m).
    """

    hand_yaw: float = math.radians(-20.0)
    thumb_reach: float = 0.065
    thumb_gap: float = 0.005
    overshoot: float = 0.008
    press_speed: float = 0.03
    lift_height: float = 0.08
    _grasp_in_tool: np.ndarray | None = field(default=None, repr=False)
    _thumb_hover: np.ndarray | None = field(default=None, repr=False)

    def grasp_geometry(self, env: DexToolTask) -> SideGrasp:
        """The side grasp for this dispenser: the head's top ``thumb_reach`` above the palm origin."""
        height = env.spec.functional_point[2] - self.thumb_reach
        return SideGrasp(yaw=self.hand_yaw, axis_x=0.0, axis_z=-0.065, height=height)

    def plan(self, env: DexToolTask) -> list[Waypoint]:
        self._grasp_in_tool = None
        self._thumb_hover = None
        frame = upright_frame(env.tool.pose())
        geometry = self.grasp_geometry(env)
        grasp = frame @ geometry.palm_in_tool()
        lift = grasp.copy()
        lift[2, 3] += self.lift_height
        closed = hand_targets(index=WRAP, middle=WRAP, ring=WRAP)
        return [
            *transit_waypoints(env, grasp, frame @ geometry.pregrasp_in_tool(), np.zeros(16)),
            Waypoint(grasp, closed, steps=30, hold=6, name="close"),
            Waypoint(lift, closed, steps=30, speed=0.006, tolerance=0.002, name="lift"),
            StageWaypoint(self._carry_target, closed, steps=150, speed=0.01, rot_speed=0.04, tolerance=0.003,
                          hold=5, name="carry", on_start=self._start_carry),
            StageWaypoint(None, closed, steps=60, finger_speed=self.press_speed, name="press",
                          on_start=self._start_press),
        ]

    def _carry_target(self, env: DexToolTask) -> np.ndarray:
        assert self._grasp_in_tool is not None
        return carry_to_goal(env, self._grasp_in_tool)

    def _head_target(self, env: DexToolTask, depth: float) -> tuple[np.ndarray, np.ndarray]:
        """Thumb pad centre ``depth`` along the push from touching the resting head, and the push direction."""
        point, push = functional_point_in_palm(env, env.spec.rest)
        return point + (depth - finger_model("thumb").pad_radius) * push, push

    def _start_carry(self, env: DexToolTask, wp: StageWaypoint) -> None:
        # Measured with the bottle hanging in the hand, after the lift has loaded the grasp with its weight.
        self._grasp_in_tool = measured_grasp(env)
        centre, push = self._head_target(env, -self.thumb_gap)
        solution = finger_model("thumb").solve(centre, push, THUMB_SEEDS)
        self._thumb_hover = solution.q
        wp.fingers = with_finger(wp.fingers, "thumb", solution.q)

    def _start_press(self, env: DexToolTask, wp: StageWaypoint) -> None:
        assert self._thumb_hover is not None
        stroke = abs(env.spec.pressed_end - env.spec.rest)
        centre, push = self._head_target(env, stroke + self.overshoot)
        # Stay near the hover pose: the press is the same thumb shape pushed down, not a new reach.
        solution = finger_model("thumb").solve(centre, push, (self._thumb_hover,), normal_weight=0.2,
                                               stay_weight=0.05)
        wp.fingers = with_finger(env.robot.prev_target[6:], "thumb", solution.q)
