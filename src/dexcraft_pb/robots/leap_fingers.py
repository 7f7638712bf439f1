"""LEAP finger kinematics in numpy: each finger's joint chain and target slots, tip-frame FK, pad geometry and IK.

Everything comes from the description the simulator loads (``leap_model``) and the paper joint order
(``joint_orders``): a finger's chain is found by walking the URDF tree from the palm through that finger's links,
and its four slots in the 16 hand targets are looked up by joint name. Planning with it reads no simulator state
and moves nothing; the scripted experts use it to put pads and fingertips on tool features.

A finger's four joints, palm out, are MCP flexion, MCP side, PIP, DIP (thumb: CMC, axial, MCP, IP); every
"4-tuple" below is in that order. Every LEAP joint turns about -z of its child frame.

The forward kinematics is evaluated in two orders, which agree to about 1e-15 but not bit for bit:
``LeapFinger.tip_frame`` (the finger's four joints; each joint's origin and motion built as
``tools.spec.joint_motion`` builds any URDF joint's) serves the pad IK ``solve_pad``, and
``LeapFinger.hand_tip_frame`` (the 16 hand targets; origin, then turn, multiplied left to right) serves the point
IK ``point_ik``. Both IKs difference their FK numerically and seeded expert demonstrations replay bit for bit,
so the two orders are kept as they were measured with rather than merged.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache
from typing import Final, NamedTuple

import numpy as np
from scipy.optimize import least_squares

from dexcraft_pb.robots.arm_ik import origin_matrix
from dexcraft_pb.robots.joint_orders import LEAP_FINGER_LINKS, LEAP_JOINT_ORDER, LEAP_TCP_LINK
from dexcraft_pb.robots.leap_model import LeapJointSpec, build_leap_hand, leap_joint_specs
from dexcraft_pb.sim.urdf import Capsule
from dexcraft_pb.tools.spec import joint_motion

FINGERS: Final[tuple[str, ...]] = ("index", "middle", "ring", "thumb")


def _chain(finger: str) -> tuple[LeapJointSpec, ...]:
    """The finger's joints from the palm (the hand's root) out to its fingertip link."""
    links = set(LEAP_FINGER_LINKS[finger])
    specs = leap_joint_specs()
    chain: list[LeapJointSpec] = []
    link = LEAP_TCP_LINK
    while (step := next((s for s in specs if s.parent == link and s.child in links), None)) is not None:
        chain.append(step)
        link = step.child
    return tuple(chain)


# URDF joint names of each finger from the palm out (the 4-tuple order above).
FINGER_JOINTS: Final[dict[str, tuple[str, ...]]] = {f: tuple(s.name for s in _chain(f)) for f in FINGERS}
# The link each finger's chain ends in; its contact pad hangs on it.
TIP_LINKS: Final[dict[str, str]] = {f: _chain(f)[-1].child for f in FINGERS}
# Where each finger's four joints sit in the 16 hand targets (paper order).
FINGER_SLOTS: Final[dict[str, tuple[int, ...]]] = {
    f: tuple(LEAP_JOINT_ORDER.index(name) for name in names) for f, names in FINGER_JOINTS.items()
}


def _check_tables() -> None:
    # Four joints per finger, and the four fingers fill the 16 slots exactly once.
    assert all(len(names) == 4 for names in FINGER_JOINTS.values())
    assert sorted(i for slots in FINGER_SLOTS.values() for i in slots) == list(range(len(LEAP_JOINT_ORDER)))


_check_tables()


def hand_targets(**fingers: Sequence[float]) -> np.ndarray:
    """The 16 LEAP joint targets (paper order) from per-finger 4-tuples; fingers not named stay open (0)."""
    q = np.zeros(16)
    for finger, values in fingers.items():
        q[list(FINGER_SLOTS[finger])] = values
    return q


def with_finger(q16: np.ndarray, finger: str, q4: Sequence[float]) -> np.ndarray:
    """A copy of the 16 targets with one finger's four joints replaced."""
    out = np.array(q16, dtype=np.float64)
    out[list(FINGER_SLOTS[finger])] = q4
    return out


def _turn_about_neg_z(q: float) -> np.ndarray:
    c, s = np.cos(q), np.sin(q)
    m = np.eye(4)
    m[:2, :2] = [[c, s], [-s, c]]
    return m


class PadSolution(NamedTuple):
    q: np.ndarray  # the finger's four joints (rad)
    position_error: float  # pad centre distance from the target (m)
    normal_cos: float  # cosine between the pad normal and the wanted normal


class LeapFinger:
    """One LEAP finger: its joints and limits, its slots in the hand targets, its contact pad, FK and IK.

    Frames are ``palm_lower`` (the hand's root and TCP). The pad is the capsule on the fingertip link's flexion
    side; it lies along the tip frame's -y (towards the fingertip) and its outward normal is the tip frame's -x.

    Attributes:
        finger: "index", "middle", "ring" or "thumb".
        joints: the URDF joints of the chain, palm out.
        slots: their positions in the 16 hand targets (paper order).
        lower, upper: their limits (rad), chain order.
        pad_centre_local: the pad capsule's centre in the tip frame (m).
        pad_tip_local: the centre of the capsule's distal end cap in the tip frame (m).
        pad_radius: the capsule radius (m).
    """

    def __init__(self, finger: str) -> None:
        hand = build_leap_hand()
        joints = {j.name: j for j in hand.joints}
        self.finger = finger
        self.joints = [joints[name] for name in FINGER_JOINTS[finger]]
        self.slots = list(FINGER_SLOTS[finger])
        self.lower = np.array([j.lower for j in self.joints])
        self.upper = np.array([j.upper for j in self.joints])
        pad = next(s for s in hand.link(TIP_LINKS[finger]).shapes if isinstance(s.geometry, Capsule))
        assert isinstance(pad.geometry, Capsule)
        self.pad_centre_local = np.asarray(pad.xyz, dtype=np.float64)
        self.pad_tip_local = self.pad_centre_local + np.array([0.0, -pad.geometry.length / 2, 0.0])
        self.pad_radius = float(pad.geometry.radius)
        self._origins = [origin_matrix(j.xyz, j.rpy) for j in self.joints]

    # ------------------------------------------------------------------ forward kinematics
    def tip_frame(self, q4: Sequence[float]) -> np.ndarray:
        """4x4 fingertip frame in the palm frame for the finger's four joints."""
        frame = np.eye(4)
        for joint, q in zip(self.joints, q4, strict=True):
            frame = frame @ joint_motion(joint, float(q))
        return frame

    def hand_tip_frame(self, q16: np.ndarray) -> np.ndarray:
        """4x4 fingertip frame in the palm frame for the 16 hand joints ``q16`` (paper order).

        The same frame as ``tip_frame(q16[slots])`` to about 1e-15, in the other evaluation order (see the module
        docstring); ``point_ik`` uses this one.
        """
        m = np.eye(4)
        for origin, slot in zip(self._origins, self.slots, strict=True):
            m = m @ origin @ _turn_about_neg_z(q16[slot])
        return m

    def pad(self, q4: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """(pad centre, outward pad normal) in the palm frame."""
        frame = self.tip_frame(q4)
        return frame[:3, :3] @ self.pad_centre_local + frame[:3, 3], -frame[:3, 0]

    # ------------------------------------------------------------------ inverse kinematics
    def solve_pad(self, centre: np.ndarray, normal: np.ndarray, seeds: Sequence[Sequence[float]], *,
                  normal_weight: float = 0.5, side_weight: float = 0.02, stay_weight: float = 0.0) -> PadSolution:
        """Joints that put the pad centre at ``centre`` with its normal along ``normal`` (palm frame).

        The position residual is in centimetres, so with ``normal_weight`` 0.5 one millimetre of pad position
        weighs as much as about 0.2 rad (11°) of normal error. ``side_weight`` keeps the sideways (abduction)
        joint near zero when the rest is free; ``stay_weight`` keeps the answer near the first seed (a small
        press from a known pose, not a new pose). Each seed starts one local solve; the best one is returned.
        """
        anchor = np.asarray(seeds[0], dtype=np.float64)

        def residual(q4: np.ndarray) -> np.ndarray:
            p, n = self.pad(q4)
            return np.concatenate([(p - centre) * 100.0, (n - normal) * normal_weight, [q4[1] * side_weight],
                                   (q4 - anchor) * stay_weight])

        best = None
        for seed in seeds:
            start = np.clip(np.asarray(seed, dtype=np.float64), self.lower, self.upper)
            result = least_squares(residual, start, bounds=(self.lower, self.upper))
            if best is None or result.cost < best.cost:
                best = result
        assert best is not None
        p, n = self.pad(best.x)
        return PadSolution(best.x, float(np.linalg.norm(p - centre)), float(n @ normal))

    def point_ik(self, target_palm: np.ndarray, q16: np.ndarray, local: np.ndarray,
                 rest: np.ndarray | None = None, iters: int = 80, reg: float = 0.003) -> np.ndarray:
        """Hand targets (16) that put tip-frame point ``local`` at ``target_palm`` (palm frame).

        Damped least squares from ``q16``, inside the joint limits; only this finger's joints change. Three
        position equations for four joints leave one free direction, which a weak pull towards ``rest`` (this
        finger's 4 joints) fixes, so the finger keeps a natural curl.
        """
        q = np.asarray(q16, dtype=float).copy()
        slots = self.slots
        rest = q[slots].copy() if rest is None else np.asarray(rest, dtype=float)
        for _ in range(iters):
            m = self.hand_tip_frame(q)
            p = m[:3, :3] @ local + m[:3, 3]
            err = np.asarray(target_palm) - p
            if np.linalg.norm(err) < 2e-4:
                break
            jac = np.zeros((3, 4))
            for k, i in enumerate(slots):
                dq = q.copy()
                dq[i] += 1e-5
                md = self.hand_tip_frame(dq)
                jac[:, k] = ((md[:3, :3] @ local + md[:3, 3]) - p) / 1e-5
            a = np.vstack([jac, reg * np.eye(4)])
            b = np.concatenate([err, reg * (rest - q[slots])])
            step = np.linalg.lstsq(a, b, rcond=None)[0]
            q[slots] = np.clip(q[slots] + np.clip(step, -0.2, 0.2), self.lower, self.upper)
        return q


@cache
def leap_finger(finger: str) -> LeapFinger:
    """The model of one finger, built once per process (planning never changes it)."""
    return LeapFinger(finger)
