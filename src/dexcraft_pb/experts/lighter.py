"""Lighter expert: a thumb-middle pinch across the case, carried to the goal, then the index lifts the lid.

Grasp
    The hand comes from above, palm down, turned so that its finger axis (``palm_lower`` x) runs across the
    lighter's 13 mm thickness and the lid's front faces the index side (tool x = palm y). Thumb and middle pads
    pinch the two broad faces of the *case*, opposite each other at the lighter's mid length and 3 mm below the
    case top, 0.132 m below the palm, where LEAP's thumb and finger pads oppose (reference/pybullet_grasping.md
    §3). The pinch holds by friction only (about 8 N per pad at the 0.95 N·m torque cap). Pads on the case only:
    a pad on the lid's side would hold the lid shut by friction.

    Why not "index and middle hold, the thumb flips": with this 38 x 13 mm lighter the thumb is the only LEAP
    digit that can oppose index and middle, so it cannot leave its face to reach the lid without the lighter
    falling out; and two finger pads need about 32 mm between centres, so index and middle can share the 38 mm
    face only at its two ends, leaving no finger free. The free finger is the index: it sits in front of the
    case, below the lip, while the lighter is carried.

Stage plan (every motion is a bounded 22-D delta action through ``env.step``)
    1. ``preshape``: thumb and middle open 30 mm, the index forward and low, 16 mm in front of the lip.
    2. ``above`` / ``descend``: to 5 cm above the grasp pose, then straight down to it (yaw follows the lighter).
    3. ``close`` / ``squeeze``: thumb and middle to their contact pose, then to targets 12 mm inside the case.
    4. ``lift``: 10 cm straight up.
    5. ``carry``: the grasp is measured (TCP in the tool frame) and the TCP is driven to ``goal @ grasp``, so the
       lighter lands on the goal whatever the seed's spawn and goal poses.
    6. ``settle``: the TCP target is moved, slowly, by the tool's measured pose error until the lighter sits on
       the goal (what arm sag and slip in the pinch left after the carry; typically 5-8°, mostly roll).
    7. ``lift_lid``: the index pad tip goes in a straight line (1.5 mm per step) to a point 0.5 mm in front of
       the case front and 4 mm under the lip's bottom, in the *measured* lid frame, so the target turns with
       the lid as it opens and the finger keeps lifting the lip (closed loop on the lid pose, as a person
       watching the lid would do). The episode ends when the lid passes 0.5 rad (tool still on the goal).
    8. ``back_off`` / ``lift_lid2..3``: a push that stalls is backed off 10 mm out and down and tried again.

How the push works, and why it is slow: the lip overhangs the case by 4 mm, less than the 9.5 mm radius of a
LEAP pad, so the pad cannot get under it; it meets the lip's outer bottom edge at about 50° from vertical and
lifts it from there (0.4-7 N on a clean push). The fingertip link is 30 mm wide across the finger, so its upper
part also touches the lid front: pressed there while the finger does not rise, it holds the lid shut by
friction and turns the lighter in the two-pad pinch, which resists little about the pinch line. Hence no
separate "approach, then lift" stages (an approach under the lip pressed the lid front first: the lighter
turned 8-15°, up to 30°, in the pinch and the lid jammed on 1-4 % of seeds), but one diagonal move that rises
while it closes in, a slow pad tip (3 mm per step stalled 4 of 18 hard seeds, 1.5 mm 1) and a retry. The
failures left (4 of seeds 0-99, 8 of 100-199) are nearly all the reference post, a static collider 10 cm in
front of and above the goal, in the hand's or the wrist's way at the grasp or at the goal.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dexcraft_pb.experts.base import ScriptedExpert, Waypoint
from dexcraft_pb.experts.motions import CarryTarget, approach_from_above, hold, lift, pad_pinch
from dexcraft_pb.robots.leap_fingers import hand_targets, leap_finger
from dexcraft_pb.tasks.base import DexToolTask

# Lighter frame in the palm frame at the grasp: tool x (towards the lid's free edge) along palm y, tool y
# (thickness) along palm -x, tool z up; the pinch centre 0.132 m below the palm origin.
TOOL_IN_PALM = np.array([[0.0, -1.0, 0.0, -0.0375], [1.0, 0.0, 0.0, -0.035], [0.0, 0.0, 1.0, -0.132],
                         [0.0, 0.0, 0.0, 1.0]])
# Finger joint tuples found offline by pad IK against the lighter's collision shapes with the table present
# (thumb and middle touching the case 3 mm below its top, every other link >= 5 mm clear). Squeeze targets lie
# 12 mm inside the case along each pad normal, so the torque cap sets the grip; open ones 30 mm outside.
INDEX_CARRY = (1.378, -0.033, 0.583, 0.275)  # pad 16 mm in front of the lip, 12 mm below it
INDEX_REST = np.array([1.3, 0.1, 0.6, 0.3])  # posture the index IK leans towards
Q_OPEN = hand_targets(thumb=(1.837, 0.113, -0.393, 0.653), index=INDEX_CARRY,
                      middle=(1.202, -0.037, -0.104, 0.915))
Q_CONTACT = hand_targets(thumb=(1.837, 0.104, -0.109, 0.786), index=INDEX_CARRY,
                         middle=(1.391, -0.038, 0.0, 0.961))
Q_SQUEEZE = hand_targets(thumb=(1.837, 0.1, 0.005, 0.839), index=INDEX_CARRY,
                         middle=(1.467, -0.038, 0.042, 0.98))
# m above the grasp pose before descending: the fingertips clear the lid by ~7 mm; the hand meets the reference
# post (a static collider 10 cm above the goal) on the way down on 3 of seeds 0-99, against 8 from 8 cm.
APPROACH_HEIGHT = 0.05
LIFT_HEIGHT = 0.10  # m
SETTLE_STEPS = 60  # at most; the stage ends as soon as the lighter sits on the goal
SETTLE_SPEED, SETTLE_ROT = 0.002, 0.01  # m, rad per step: slow, a fast turn makes the lighter slip in the pinch
# The lid push: the index pad tip goes, in a straight line, to a point in the lid frame PAD_CLEARANCE in front of
# the case front and LIP_PUSH below the lip's bottom, where the pad overlaps the lip's outer bottom edge by
# ~2 mm; the point turns with the lid, so the finger keeps lifting the lip until the lid is past the threshold.
PAD_CLEARANCE = 0.0005
LIP_PUSH = 0.004
PUSH_STEP = 0.0015  # m per step of the commanded pad tip (0.03 m/s)
PUSH_RETRIES = 2
RETRY_BACK = 0.01  # m out from the case front and down, before another push


def grasp_in_tool() -> np.ndarray:
    """The nominal TCP pose in the lighter frame at the grasp."""
    return np.linalg.inv(TOOL_IN_PALM)


class LighterExpert(ScriptedExpert):
    """Thumb-middle pinch, carry to the goal, index lifts the lid's lip (see the module docstring)."""

    def _index_to_lip(self, point: np.ndarray, max_step: float, follow_lid: bool = True
                      ) -> Callable[[DexToolTask], np.ndarray]:
        """Index targets moving its pad tip in a straight line (palm frame) towards ``point`` (hinge frame, m).

        The hinge frame has its origin on the hinge line, x towards the lip, z up from the case top. With
        ``follow_lid`` it is the *measured* lid frame, so once the lid starts to turn the target turns with it
        and the push stays on the lip; otherwise it is the closed lid's frame on the measured case (to back off
        from a lid that stuck half open). Both follow how the lighter really sits in the hand. Each step the
        commanded tip moves at most ``max_step``: a joint-space move between two far IK solutions would sweep
        the finger through the lid.
        """

        def fn(env: DexToolTask) -> np.ndarray:
            palm_inv = np.linalg.inv(env.robot.tcp_pose().matrix())
            if follow_lid:
                hinge = env.tool.link_pose(env.spec.moving_link).matrix()
            else:
                p = env.spec.params
                hinge = env.tool.pose().matrix()
                hinge[:3, 3] += hinge[:3, :3] @ np.array([-p.length / 2, 0.0, p.case_height - p.height / 2])
            frame = palm_inv @ hinge
            goal = frame[:3, :3] @ point + frame[:3, 3]
            q = env.robot.prev_target[6:]
            index = leap_finger("index")
            tip = index.hand_tip_frame(q)
            current = tip[:3, :3] @ index.pad_tip_local + tip[:3, 3]
            delta = goal - current
            dist = float(np.linalg.norm(delta))
            target = goal if dist <= max_step else current + delta * (max_step / dist)
            return index.point_ik(target, q, index.pad_tip_local, rest=INDEX_REST)

        return fn

    def plan(self, env: DexToolTask) -> list[Waypoint]:
        grasp = env.tool.pose().matrix() @ grasp_in_tool()

        def settle(e: DexToolTask) -> np.ndarray:
            # The TCP target moved by the tool's measured pose error (tool -> goal), every step: this takes out
            # what the carry left (arm sag, slip in the pinch). Built on the TCP *target*, not its measured pose,
            # so arm sag cannot make the target creep.
            return e.goal.matrix() @ np.linalg.inv(e.tool.pose().matrix()) @ e.robot.tcp_target

        p = env.spec.params
        # Pad-tip centre in the lid frame: just clear of the case front, a little under the lip's bottom. The
        # pad (9.5 mm radius) is wider than the 4 mm lip, so it meets the lip's outer bottom edge.
        push_point = np.array([p.length + leap_finger("index").pad_radius + PAD_CLEARANCE, 0.0, p.seam - LIP_PUSH])
        back_point = push_point + np.array([RETRY_BACK, 0.0, -RETRY_BACK])
        # A push that stalls (the finger's upper link jammed on the lid front, which then holds the lid by
        # friction) is backed off and tried again; a push that opens the lid ends the episode there.
        push = [Waypoint(None, self._index_to_lip(push_point, PUSH_STEP), steps=60, finger_speed=0.05,
                         name="lift_lid")]
        for k in range(PUSH_RETRIES):
            push += [
                Waypoint(None, self._index_to_lip(back_point, PUSH_STEP, follow_lid=False), steps=15,
                         finger_speed=0.05, name=f"back_off{k + 1}"),
                Waypoint(None, self._index_to_lip(push_point, PUSH_STEP), steps=40, finger_speed=0.05,
                         name=f"lift_lid{k + 2}"),
            ]
        return [
            Waypoint(None, Q_OPEN, steps=15, name="preshape"),
            *approach_from_above(grasp, Q_OPEN, APPROACH_HEIGHT, above_steps=60, descend_steps=40, hold=3),
            *pad_pinch(Q_CONTACT, Q_SQUEEZE),
            lift(grasp, LIFT_HEIGHT, steps=40, speed=0.006, hold=5),
            # The grasp is measured once, when the carry starts: how the lighter really sits in the hand.
            Waypoint(CarryTarget(), None, steps=80, speed=0.008, rot_speed=0.04, name="carry", hold=10),
            Waypoint(settle, None, steps=SETTLE_STEPS, speed=SETTLE_SPEED, rot_speed=SETTLE_ROT, name="settle"),
            *push,
            hold(),
        ]
