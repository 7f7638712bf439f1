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

The module also holds what the pen expert shares: a numpy model of the LEAP fingers (tip-frame forward
kinematics and a point IK), the 16-target builder and a waypoint whose finger targets follow the scene.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from dexcraft_pb.experts.base import ScriptedExpert, Waypoint, carry_to_goal, measured_grasp
from dexcraft_pb.robots.joint_orders import LEAP_JOINT_ORDER
from dexcraft_pb.robots.leap_model import leap_joint_specs
from dexcraft_pb.tasks.base import DexToolTask

# ----------------------------------------------------------------------------- LEAP finger model
# URDF joints of each finger from the palm out (MCP flexion, MCP side, PIP, DIP; thumb CMC, axial, MCP, IP).
CHAINS: dict[str, tuple[str, ...]] = {
    "index": ("1", "0", "2", "3"), "middle": ("5", "4", "6", "7"), "ring": ("9", "8", "10", "11"),
    "thumb": ("12", "13", "14", "15"),
}
# Where each finger's four joints sit in the 16 hand targets (paper order).
FINGER_SLOTS: dict[str, list[int]] = {f: [LEAP_JOINT_ORDER.index(n) for n in names] for f, names in CHAINS.items()}
_SPECS = {s.name: s for s in leap_joint_specs()}
_LOWER = np.array([_SPECS[n].lower for n in LEAP_JOINT_ORDER])
_UPPER = np.array([_SPECS[n].upper for n in LEAP_JOINT_ORDER])
# Pad capsule points in the tip link frame (leap_model: capsule along -y of the tip frame, pad side -x).
PAD_CENTRE: dict[str, np.ndarray] = {
    "index": np.array([-0.001, -0.035, 0.015]), "middle": np.array([-0.001, -0.035, 0.015]),
    "ring": np.array([-0.001, -0.035, 0.015]), "thumb": np.array([-0.001, -0.045, -0.0145]),
}
PAD_TIP: dict[str, np.ndarray] = {  # centre of the capsule's distal end cap
    "index": np.array([-0.001, -0.041, 0.015]), "middle": np.array([-0.001, -0.041, 0.015]),
    "ring": np.array([-0.001, -0.041, 0.015]), "thumb": np.array([-0.001, -0.053, -0.0145]),
}
PAD_RADIUS = 0.0095


def _origin(xyz: Sequence[float], rpy: Sequence[float]) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    m[:3, 3] = xyz
    return m


def _turn_about_neg_z(q: float) -> np.ndarray:
    c, s = np.cos(q), np.sin(q)
    m = np.eye(4)
    m[:2, :2] = [[c, s], [-s, c]]
    return m


_ORIGINS = {name: _origin(s.xyz, s.rpy) for name, s in _SPECS.items()}


def tip_frame(finger: str, q16: np.ndarray) -> np.ndarray:
    """4x4 pose of a finger's tip link in the ``palm_lower`` frame for hand joints ``q16`` (paper order)."""
    m = np.eye(4)
    for name in CHAINS[finger]:
        # Every LEAP joint turns about -z of its child frame (leap_model).
        m = m @ _ORIGINS[name] @ _turn_about_neg_z(q16[LEAP_JOINT_ORDER.index(name)])
    return m


def point_ik(finger: str, target_palm: np.ndarray, q16: np.ndarray, local: np.ndarray,
             rest: np.ndarray | None = None, iters: int = 80, reg: float = 0.003) -> np.ndarray:
    """Hand targets (16) that put tip-frame point ``local`` of ``finger`` at ``target_palm`` (palm frame).

    Damped least squares from ``q16``, inside the joint limits; only that finger's joints change. Three
    position equations for four joints leave one free direction, which a weak pull towards ``rest`` (that
    finger's 4 joints) fixes, so the finger keeps a natural curl.
    """
    q = np.asarray(q16, dtype=float).copy()
    slots = FINGER_SLOTS[finger]
    rest = q[slots].copy() if rest is None else np.asarray(rest, dtype=float)
    for _ in range(iters):
        m = tip_frame(finger, q)
        p = m[:3, :3] @ local + m[:3, 3]
        err = np.asarray(target_palm) - p
        if np.linalg.norm(err) < 2e-4:
            break
        jac = np.zeros((3, 4))
        for k, i in enumerate(slots):
            dq = q.copy()
            dq[i] += 1e-5
            md = tip_frame(finger, dq)
            jac[:, k] = ((md[:3, :3] @ local + md[:3, 3]) - p) / 1e-5
        a = np.vstack([jac, reg * np.eye(4)])
        b = np.concatenate([err, reg * (rest - q[slots])])
        step = np.linalg.lstsq(a, b, rcond=None)[0]
        q[slots] = np.clip(q[slots] + np.clip(step, -0.2, 0.2), _LOWER[slots], _UPPER[slots])
    return q


def hand_targets(thumb: Sequence[float], index: Sequence[float], middle: Sequence[float],
                 ring: Sequence[float] = (0.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    """The 16 LEAP targets (paper order) from per-finger joint tuples (chain order, as in ``CHAINS``)."""
    q = np.zeros(16)
    for finger, values in (("thumb", thumb), ("index", index), ("middle", middle), ("ring", ring)):
        q[FINGER_SLOTS[finger]] = values
    return q


@dataclass
class FingerWaypoint(Waypoint):
    """A waypoint whose finger targets are recomputed from the scene every step (``finger_fn(env)``)."""

    finger_fn: Callable[[DexToolTask], np.ndarray] | None = None


class FingerTargetExpert(ScriptedExpert):
    """``ScriptedExpert`` that also accepts ``FingerWaypoint``: finger targets that follow the measured scene.

    The stepping rule is ``ScriptedExpert.act``'s; only the finger targets are evaluated per step when the
    waypoint carries a ``finger_fn``.
    """

    def finger_targets(self, wp: Waypoint) -> np.ndarray | None:
        if isinstance(wp, FingerWaypoint) and wp.finger_fn is not None:
            return wp.finger_fn(self.env)
        return wp.fingers


# ----------------------------------------------------------------------------- lighter grasp
# Lighter frame in the palm frame at the grasp: tool x (towards the lid's free edge) along palm y, tool y
# (thickness) along palm -x, tool z up; the pinch centre 0.132 m below the palm origin.
TOOL_IN_PALM = np.array([[0.0, -1.0, 0.0, -0.0375], [1.0, 0.0, 0.0, -0.035], [0.0, 0.0, 1.0, -0.132],
                         [0.0, 0.0, 0.0, 1.0]])
# Finger joint tuples found offline by pad IK against the lighter's collision shapes with the table present
# (thumb and middle touching the case 3 mm below its top, every other link >= 5 mm clear). Squeeze targets lie
# 12 mm inside the case along each pad normal, so the torque cap sets the grip; open ones 30 mm outside.
INDEX_CARRY = (1.378, -0.033, 0.583, 0.275)  # pad 16 mm in front of the lip, 12 mm below it
INDEX_REST = np.array([1.3, 0.1, 0.6, 0.3])  # posture the index IK leans towards
Q_OPEN = hand_targets((1.837, 0.113, -0.393, 0.653), INDEX_CARRY, (1.202, -0.037, -0.104, 0.915))
Q_CONTACT = hand_targets((1.837, 0.104, -0.109, 0.786), INDEX_CARRY, (1.391, -0.038, 0.0, 0.961))
Q_SQUEEZE = hand_targets((1.837, 0.1, 0.005, 0.839), INDEX_CARRY, (1.467, -0.038, 0.042, 0.98))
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


def raised(pose: np.ndarray, dz: float) -> np.ndarray:
    """``pose`` moved up by ``dz`` along world z."""
    out = pose.copy()
    out[2, 3] += dz
    return out


class LighterExpert(FingerTargetExpert):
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
            tip = tip_frame("index", q)
            current = tip[:3, :3] @ PAD_TIP["index"] + tip[:3, 3]
            delta = goal - current
            dist = float(np.linalg.norm(delta))
            target = goal if dist <= max_step else current + delta * (max_step / dist)
            return point_ik("index", target, q, PAD_TIP["index"], rest=INDEX_REST)

        return fn

    def plan(self, env: DexToolTask) -> list[Waypoint]:
        grasp = env.tool.pose().matrix() @ grasp_in_tool()
        self._carry: np.ndarray | None = None

        def carry(e: DexToolTask) -> np.ndarray:
            # Measured once, when the carry starts: how the lighter really sits in the hand after the lift.
            if self._carry is None:
                self._carry = measured_grasp(e)
            return carry_to_goal(e, self._carry)

        def settle(e: DexToolTask) -> np.ndarray:
            # The TCP target moved by the tool's measured pose error (tool -> goal), every step: this takes out
            # what the carry left (arm sag, slip in the pinch). Built on the TCP *target*, not its measured pose,
            # so arm sag cannot make the target creep.
            return e.goal.matrix() @ np.linalg.inv(e.tool.pose().matrix()) @ e.robot.tcp_target

        p = env.spec.params
        # Pad-tip centre in the lid frame: just clear of the case front, a little under the lip's bottom. The
        # pad (9.5 mm radius) is wider than the 4 mm lip, so it meets the lip's outer bottom edge.
        push_point = np.array([p.length + PAD_RADIUS + PAD_CLEARANCE, 0.0, p.seam - LIP_PUSH])
        back_point = push_point + np.array([RETRY_BACK, 0.0, -RETRY_BACK])
        # A push that stalls (the finger's upper link jammed on the lid front, which then holds the lid by
        # friction) is backed off and tried again; a push that opens the lid ends the episode there.
        push = [FingerWaypoint(None, None, steps=60, finger_speed=0.05, name="lift_lid",
                               finger_fn=self._index_to_lip(push_point, PUSH_STEP))]
        for k in range(PUSH_RETRIES):
            push += [
                FingerWaypoint(None, None, steps=15, finger_speed=0.05, name=f"back_off{k + 1}",
                               finger_fn=self._index_to_lip(back_point, PUSH_STEP, follow_lid=False)),
                FingerWaypoint(None, None, steps=40, finger_speed=0.05, name=f"lift_lid{k + 2}",
                               finger_fn=self._index_to_lip(push_point, PUSH_STEP)),
            ]
        return [
            Waypoint(None, Q_OPEN, steps=15, name="preshape"),
            Waypoint(raised(grasp, APPROACH_HEIGHT), Q_OPEN, steps=60, speed=0.015, rot_speed=0.08, name="above"),
            Waypoint(grasp, Q_OPEN, steps=40, speed=0.008, name="descend", hold=3),
            Waypoint(None, Q_CONTACT, steps=20, finger_speed=0.05, name="close"),
            Waypoint(None, Q_SQUEEZE, steps=20, finger_speed=0.03, name="squeeze", hold=5),
            Waypoint(raised(grasp, LIFT_HEIGHT), None, steps=40, speed=0.006, name="lift", hold=5),
            Waypoint(carry, None, steps=80, speed=0.008, rot_speed=0.04, name="carry", hold=10),
            Waypoint(settle, None, steps=SETTLE_STEPS, speed=SETTLE_SPEED, rot_speed=SETTLE_ROT, name="settle"),
            *push,
            Waypoint(None, None, steps=30, name="hold"),
        ]
