"""Dispenser expert: a side power grasp on the bottle, carried to the goal, the pump pressed down by the thumb.

Grasp
    The same side grasp as the spray bottle (``experts.side_grasp``): palm vertical on the bottle's right-hand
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

    The plan is the side grasp's (``experts.side_grasp``); this module holds the dispenser's fingers, palm
    height and thumb press.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from dexcraft_pb.experts.base import functional_point_in_palm
from dexcraft_pb.experts.side_grasp import WRAP, HandShape, SideGraspExpert
from dexcraft_pb.robots.leap_fingers import leap_finger
from dexcraft_pb.tasks.base import DexToolTask

# Thumb (CMC, axial, MCP, IP) with the pad flat on the head, from the IK scan; the first IK seed.
THUMB_OVER_HEAD = (0.03, 0.73, 0.47, 0.99)
THUMB_SEEDS = (THUMB_OVER_HEAD, (0.5, 0.0, 0.8, 0.8), (0.2, 0.0, 1.0, 1.0))


@dataclass
class DispenserExpert(SideGraspExpert):
    """Side power grasp (index, middle, ring, palm); the thumb presses the pump head at the goal.

    Attributes (besides ``SideGraspExpert``'s ``hand_yaw``, -20° as for the spray bottle, which here also turns
    the spout away from the thumb, and ``lift_height``):
        thumb_reach: the head's top sits this far above the palm origin (m), where the thumb reaches over it.
        thumb_gap: the thumb pad hovers this far above the head while carrying (m).
        overshoot: the press target lies this far beyond the fully pressed head (m), so the torque cap, not the
            target, sets the force.
        actuate_speed: finger target speed while pressing (rad/step).
    """

    # The thumb straight and up during the approach: it passes behind the bottle, clear of the head and the spout.
    pregrasp: ClassVar[HandShape] = {}
    grip: ClassVar[HandShape] = {"index": WRAP, "middle": WRAP, "ring": WRAP}
    actuator = "thumb"
    actuate_stage = "press"

    thumb_reach: float = 0.065
    thumb_gap: float = 0.005
    overshoot: float = 0.008
    actuate_speed: float = 0.03

    def palm_height(self, env: DexToolTask) -> float:
        """The head's top ``thumb_reach`` above the palm origin."""
        return env.spec.functional_point[2] - self.thumb_reach

    def _head_target(self, env: DexToolTask, depth: float) -> tuple[np.ndarray, np.ndarray]:
        """Thumb pad centre ``depth`` along the push from touching the resting head, and the push direction."""
        point, push = functional_point_in_palm(env, env.spec.rest)
        return point + (depth - leap_finger("thumb").pad_radius) * push, push

    def hover_pose(self, env: DexToolTask) -> np.ndarray:
        centre, push = self._head_target(env, -self.thumb_gap)
        return leap_finger("thumb").solve_pad(centre, push, THUMB_SEEDS).q

    def actuate_pose(self, env: DexToolTask, hover: np.ndarray) -> np.ndarray:
        stroke = abs(env.spec.pressed_end - env.spec.rest)
        centre, push = self._head_target(env, stroke + self.overshoot)
        # Stay near the hover pose: the press is the same thumb shape pushed down, not a new reach.
        return leap_finger("thumb").solve_pad(centre, push, (hover,), normal_weight=0.2, stay_weight=0.05).q
