"""Spray-bottle expert: a side power grasp with the index on the trigger, carried to the goal, then a squeeze.

Grasp
    The hand comes at the standing bottle from its right-hand side (tool -y) with the palm vertical, the fingers
    horizontal and the index on top, i.e. ``palm_lower`` y along the bottle axis. Middle and ring wrap the front
    and far side of the bottle, the thumb closes around its back and the palm bears on the near side: a power
    grasp held by friction only. Three choices make it work:

    - **Index on top.** The top finger sits at the trigger's height (the palm origin is placed so the index pad
      is level with the lever's pad point), and its flexion plane is horizontal, the plane the lever swings in:
      flexing MCP, PIP and DIP pulls the pad straight back along the press direction, the way a person squeezes
      a spray trigger (the benchmark's teleop squeezes with the same three index joints).
    - **Hand turned 20° from "fingers along the nozzle".** Closing spins the bottle by about -12° about its
      axis and settles its axis at palm (-0.033, -0.068) (measured, steady across seeds; reference pitfall 6).
      Started at -20°, the lever ends about 32° around from the finger direction, where the index reaches the
      lever face with a natural curl (MCP 0.8, PIP straight, DIP 1.3 rad) and its pad square to the push (IK
      residual below 0.1 mm, pad normal within 6° of the push on seeds 0-19).
      The turn also keeps the hand's yaw at tool yaw - 20° ∈ [-50°, 10°]: with more yaw the back of the hand
      (where the arm attaches) would face away from the robot and the arm runs out of reach near x = 0.
    - **Thumb pre-rotated before the approach.** Rotated at the CMC joint while the hand is still away, the
      thumb passes behind the bottle; swept in beside the bottle, its tip caught the back of the sprayer head
      and left the bottle tilted 12-16° in the hand.

    The side approach also suits the goal: its pitch turns about world y, which stays near the palm normal, so the
    hand only rolls in its own plane while carrying and the arm stays in a comfortable posture.

Stage plan (every motion is a bounded 22-D delta action through ``env.step``)
    1. ``clear``: lift the hand straight up to 0.32 m (above the tallest tool) so nothing sweeps the bottle.
    2. ``turn``: roll the palm vertical and turn it to the grasp yaw, up high, above the pre-grasp point.
    3. ``descend``: down to the pre-grasp, 6 cm out along the back of the hand, thumb pre-rotated.
    4. ``approach``: slide in along the palm normal until the palm almost touches the bottle.
    5. ``close``: middle, ring and thumb to targets beyond contact; the 0.95 N·m torque cap sets the grip.
    6. ``lift``: 8 cm straight up.
    7. ``carry``: the grasp is measured (TCP in the tool frame) and the TCP is driven to ``goal @ grasp``, so the
       bottle lands on the goal whatever the seed's spawn and goal poses; meanwhile the index is shaped by IK
       (on the measured bottle pose) to hover 4 mm in front of the lever face.
    8. ``squeeze``: the index flexes at all three joints, slowly (the 20 g lever is speed-limited, and a fast
       finger would drive into it), pulling the trigger past 0.3 rad; the episode ends on success.

    The plan is the side grasp's (``experts.side_grasp``, shared with the dispenser expert); this module holds
    the spray bottle's fingers, palm height and squeeze.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from dexcraft_pb.experts.base import functional_point_in_palm
from dexcraft_pb.experts.side_grasp import WRAP, HandShape, SideGraspExpert
from dexcraft_pb.robots.leap_fingers import leap_finger
from dexcraft_pb.tasks.base import DexToolTask

# Finger targets lie beyond contact, so the torque cap (0.95 N·m), not the target, sets the grip force.
THUMB_WRAP = (1.8, 0.6, 0.8, 0.8)  # CMC, axial, MCP, IP: the thumb closes around the bottle's back
THUMB_PRE = (1.8, 0.6, 0.0, 0.0)  # rotated under the palm but straight, so it passes behind the bottle
INDEX_SEEDS = ((0.8, 0.0, 0.0, 1.3), (0.5, 0.0, 0.8, 0.8), (1.0, 0.0, 0.2, 1.0), (0.2, 0.0, 1.2, 0.5))


@dataclass
class SprayBottleExpert(SideGraspExpert):
    """Side power grasp (middle, ring, thumb, palm), index hooked in front of the trigger, squeeze at the goal.

    Attributes (besides ``SideGraspExpert``'s ``hand_yaw``, -20°, see the module notes, and ``lift_height``):
        index_gap: the index pad hovers this far in front of the lever face while carrying (m).
        squeeze: added to the index's MCP, side, PIP, DIP targets for the squeeze (rad); at the carry pose each
            flexion joint moves the pad along the push (3-6 cm/rad), so 0.3 rad drives it well past the lever's
            0.3 rad threshold and the torque cap decides the force.
        actuate_speed: finger target speed while squeezing (rad/step).
    """

    pregrasp: ClassVar[HandShape] = {"thumb": THUMB_PRE}
    grip: ClassVar[HandShape] = {"middle": WRAP, "ring": WRAP, "thumb": THUMB_WRAP}
    actuator = "index"
    actuate_stage = "squeeze"

    index_gap: float = 0.004
    squeeze: tuple[float, float, float, float] = (0.3, 0.0, 0.3, 0.3)
    actuate_speed: float = 0.015

    def palm_height(self, env: DexToolTask) -> float:
        """The index pad level with the trigger's pad point."""
        index_pad_height = leap_finger("index").pad(np.zeros(4))[0][1]  # palm y of the open index pad
        return env.spec.functional_point[2] - index_pad_height

    def hover_pose(self, env: DexToolTask) -> np.ndarray:
        point, push = functional_point_in_palm(env, env.spec.rest)
        index = leap_finger("index")
        # The pad faces along the push, its centre backed off the lever face by its radius plus the gap.
        return index.solve_pad(point - (index.pad_radius + self.index_gap) * push, push, INDEX_SEEDS).q

    def actuate_pose(self, env: DexToolTask, hover: np.ndarray) -> np.ndarray:
        index = leap_finger("index")
        return np.clip(hover + np.asarray(self.squeeze), index.lower, index.upper)
