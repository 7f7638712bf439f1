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
    1. ``preshape``: thumb and middle open 30 mm, the index forward and low (pre-placed below the lip line).
    2. ``above`` / ``descend``: to 8 cm above the grasp pose, then straight down to it (yaw follows the lighter).
    3. ``close`` / ``squeeze``: thumb and middle to their contact pose, then to targets 12 mm inside the case.
    4. ``lift``: 10 cm straight up.
    5. ``carry``: the grasp is measured (TCP in the tool frame) and the TCP is driven to ``goal @ grasp``, so the
       lighter lands on the goal whatever the seed's spawn and goal poses.
    6. ``ready`` / ``under`` / ``lift_lid``: the index pad is placed by IK on the *measured* lid pose: first in
       front of the lip and below it, then under the lip's outer edge, then pushed 3 mm up into it, the target
       following the lid as it turns so the push stays under the lip (closed loop on the lid pose, as a person
       watching the lid would do). The episode ends when the lid passes 0.5 rad.

Known limit (see the report): the lid's lip overhangs the case by 4 mm, less than the 9.5 mm radius of a LEAP
fingertip pad, so a pad cannot get under it; the push mostly lands on the lid front and the lid barely moves.

The module also holds what the pen expert shares: a numpy model of the LEAP fingers (tip-frame forward
kinematics and a point IK), the 16-target builder and a waypoint whose finger targets follow the scene.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from dexcraft_pb.experts.base import ScriptedExpert, Waypoint, carry_to_goal, finger_delta, measured_grasp, tcp_delta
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

    ``experts.base.ScriptedExpert.act`` takes fixed finger targets only; this is the same stepping rule with the
    finger targets evaluated per step when the waypoint carries a ``finger_fn``.
    """

    def act(self, obs: dict[str, np.ndarray] | None = None, info: dict[str, Any] | None = None) -> np.ndarray:
        robot = self.env.robot
        action = np.zeros(22)
        wp = self.current
        if wp is None:
            return action
        target = wp.tcp(self.env) if callable(wp.tcp) else wp.tcp
        fingers = wp.fingers
        if isinstance(wp, FingerWaypoint) and wp.finger_fn is not None:
            fingers = wp.finger_fn(self.env)
        reached = True
        if target is not None:
            action[:6] = tcp_delta(robot.tcp_target, target, wp.speed, wp.rot_speed)
            err = np.linalg.norm(target[:3, 3] - robot.tcp_target[:3, 3])
            rot = Rotation.from_matrix(target[:3, :3] @ robot.tcp_target[:3, :3].T).magnitude()
            reached = bool(err <= max(wp.tolerance, 1e-4) and rot <= 0.02)
        if fingers is not None:
            action[6:] = finger_delta(robot.prev_target[6:], fingers, wp.finger_speed)
            reached = reached and bool(np.all(np.abs(fingers - robot.prev_target[6:]) < 1e-3))
        self._steps_in += 1
        self._held += int(reached)
        if self._steps_in >= wp.steps or self._held > wp.hold:
            self._index += 1
            self._steps_in = self._held = 0
        return action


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
APPROACH_HEIGHT = 0.08  # m above the grasp pose before descending
LIFT_HEIGHT = 0.10  # m


def grasp_in_tool() -> np.ndarray:
    """The nominal TCP pose in the lighter frame at the grasp."""
    return np.linalg.inv(TOOL_IN_PALM)


def raised(pose: np.ndarray, dz: float) -> np.ndarray:
    """``pose`` moved up by ``dz`` along world z."""
    out = pose.copy()
    out[2, 3] += dz
    return out


class LighterExpert(FingerTargetExpert):
    """Thumb-middle pinch, carry to the goal, index pushes the lid's lip up (see the module docstring)."""

    def _index_at_lip(self, dx: float, dz: float) -> Callable[[DexToolTask], np.ndarray]:
        """Index targets putting its pad tip at (dx, dz) from the lip's outer bottom edge, in the lid frame."""

        def fn(env: DexToolTask) -> np.ndarray:
            palm_inv = np.linalg.inv(env.robot.tcp_pose().matrix())
            lid = palm_inv @ env.tool.link_pose(env.spec.moving_link).matrix()
            p = env.spec.params
            point = np.array([p.length + p.lip + dx, 0.0, p.seam + dz])
            target = lid[:3, :3] @ point + lid[:3, 3]
            return point_ik("index", target, env.robot.prev_target[6:], PAD_TIP["index"], rest=INDEX_REST)

        return fn

    def plan(self, env: DexToolTask) -> list[Waypoint]:
        grasp = env.tool.pose().matrix() @ grasp_in_tool()
        self._carry: np.ndarray | None = None

        def carry(e: DexToolTask) -> np.ndarray:
            # Measured once, when the carry starts: how the lighter really sits in the hand after the lift.
            if self._carry is None:
                self._carry = measured_grasp(e)
            return carry_to_goal(e, self._carry)

        return [
            Waypoint(None, Q_OPEN, steps=15, name="preshape"),
            Waypoint(raised(grasp, APPROACH_HEIGHT), Q_OPEN, steps=60, speed=0.015, rot_speed=0.08, name="above"),
            Waypoint(grasp, Q_OPEN, steps=40, speed=0.008, name="descend", hold=3),
            Waypoint(None, Q_CONTACT, steps=20, finger_speed=0.05, name="close"),
            Waypoint(None, Q_SQUEEZE, steps=20, finger_speed=0.03, name="squeeze", hold=5),
            Waypoint(raised(grasp, LIFT_HEIGHT), None, steps=40, speed=0.006, name="lift", hold=5),
            Waypoint(carry, None, steps=80, speed=0.008, rot_speed=0.04, name="carry", hold=10),
            FingerWaypoint(None, None, steps=25, finger_speed=0.04, name="ready",
                           finger_fn=self._index_at_lip(0.016, -0.012)),
            FingerWaypoint(None, None, steps=30, finger_speed=0.04, name="under",
                           finger_fn=self._index_at_lip(-0.0015, -0.014)),
            FingerWaypoint(None, None, steps=80, finger_speed=0.02, name="lift_lid",
                           finger_fn=self._index_at_lip(-0.0015, -0.0065)),
            Waypoint(None, None, steps=30, name="hold"),
        ]
