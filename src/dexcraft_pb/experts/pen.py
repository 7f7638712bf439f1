"""Pen expert: a side pinch of the barrel, the pen lifted out of its stand and carried, then the index clicks.

Grasp
    The palm is vertical, beside the standing pen, with ``palm_lower`` y along the pen axis (button up, index
    on top) and the fingers horizontal. The thumb pad presses one side of the barrel, middle and ring pads the
    other side 24 mm above and below it (the middle on the clip when the grasp angle is 0 or 180°), 0.132 m in
    front of the palm where LEAP's thumb and finger pads oppose. Three pads on a line along the axis hold the
    17 g pen by friction against twisting about the pinch line, which a two-pad pinch does not resist (the pen
    turned out of a thumb-middle pinch on lifting in early trials). The index stays above the button, free.

    The thumb cannot click here: it is the only LEAP digit that opposes the fingers, so it must stay on the
    barrel, and the index is the one finger that reaches the button end. It clicks by adduction (MCP side
    joint), which moves its pad straight along the pen axis, so the click pushes the pen into the pinch
    without twisting it.

    The grasp angle about the pen axis is chosen per seed among eight (pads on the clip's face, or >= 60° from
    it: nearer, the clip's edge pries the pen out of the pinch): a plan simulates the local arm IK along the
    whole path and counts IK failures and passes of the hand box through the goal's reference disc, and the
    angle and transit with the fewest win (the disc hangs above the table near the stand and the goal).

Stage plan (every motion is a bounded 22-D delta action through ``env.step``)
    1. ``raise`` / ``orient``: up to 0.30 m, turn the palm vertical at the approach point (7 cm behind the
       grasp pose along the back of the hand), so nothing sweeps the pen or the disc while turning.
    2. ``descend`` / ``approach``: down to the approach point, then in along the palm normal.
    3. ``close`` / ``squeeze``: thumb, middle and ring to contact, then to targets 12 mm inside the barrel.
    4. ``lift``: 7 cm up, out of the 5 cm stand.
    5. ``via*``: the planned transit, either straight up to the pre-goal height or first 10 cm aside.
    6. ``pre`` / ``place``: the grasp is measured (TCP in the tool frame) and the TCP goes to the goal pose
       shifted 4 cm back along the pen axis, then onto the goal; the grasp is measured again before ``place``
       (the pen may have turned a little in the pinch on the way).
    7. ``hover`` / ``press``: the index pad is placed by IK on the *measured* pen pose 8 mm above the button,
       then driven 8 mm below the button's rest top, past the 5 mm threshold; the episode ends on success.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from dexcraft_pb.experts.base import ScriptedExpert, Waypoint
from dexcraft_pb.experts.motions import CarryTarget, hold, lift, pad_pinch, raised
from dexcraft_pb.robots.leap_fingers import hand_targets, leap_finger
from dexcraft_pb.tasks.base import DexToolTask

# Pen frame in the palm frame at angle 0: pen x (the clip side) along palm x, pen axis along palm y, the
# barrel's pinch point 0.132 m in front of the palm.
TOOL_IN_PALM = np.array([[1.0, 0.0, 0.0, -0.0375], [0.0, 0.0, 1.0, -0.074], [0.0, -1.0, 0.0, -0.132],
                         [0.0, 0.0, 0.0, 1.0]])
# Finger joint tuples found offline by pad IK against the pen, stand and table shapes (thumb at pen z 0.023,
# middle at 0.047 on the clip, ring at 0.0 just above the stand). Squeeze targets lie 12 mm inside the barrel
# along each pad normal, so the 0.95 N·m cap sets the grip; open ones 30 mm outside. The index waits raised.
INDEX_UP = (1.284, -0.45, 0.61, 0.544)
INDEX_REST = np.array([1.284, -0.193, 0.61, 0.544])  # posture the index IK leans towards
Q_OPEN = hand_targets(thumb=(1.912, 0.362, -0.282, 0.472), index=INDEX_UP, middle=(1.162, -0.15, -0.091, 0.995),
                      ring=(1.167, -0.151, -0.094, 1.015))
Q_CONTACT = hand_targets(thumb=(1.912, 0.328, 0.003, 0.609), index=INDEX_UP, middle=(1.358, -0.154, 0.016, 1.041),
                         ring=(1.364, -0.155, 0.013, 1.06))
Q_SQUEEZE = hand_targets(thumb=(1.912, 0.315, 0.117, 0.664), index=INDEX_UP, middle=(1.436, -0.155, 0.059, 1.059),
                         ring=(1.443, -0.156, 0.056, 1.078))
# The index tip-frame point the click IK puts on the pen axis over the button: on the pad's flexion side
# (tip frame -x), 2 mm nearer the fingertip than the pad capsule's centre.
INDEX_CLICK_POINT = np.array([-0.001, -0.035, 0.015])
GRASP_ANGLES_DEG = (0.0, 60.0, 90.0, 120.0, 180.0, 240.0, 270.0, 300.0)
# Box around the hand and the held pen in the palm frame (m), and the disc's radius plus a margin.
HAND_BOX = (np.array([-0.13, -0.15, -0.17]), np.array([0.15, 0.07, 0.08]))
DISC_MARGIN = 0.025
LIFT = 0.07  # m, out of the 5 cm stand
PRE_GOAL = 0.04  # m back along the pen axis before the final approach
APPROACH_BACK = 0.07  # m behind the grasp pose along the back of the hand
SAFE_HEIGHT = 0.30  # m, TCP height for turning the hand
ASIDE = 0.10  # m, sideways slide of a transit that avoids the disc
ARM_BASE_XY = np.array([-0.615, 0.0])
BUTTON_HOVER = 0.008  # m above the button top
BUTTON_PRESS = -0.008  # m below the button's rest top (threshold 5 mm, travel 7 mm)


def along_axis(d: float) -> np.ndarray:
    """A shift of ``d`` along a frame's own z axis (the pen axis)."""
    out = np.eye(4)
    out[2, 3] = d
    return out


def turned(angle: float) -> np.ndarray:
    """``TOOL_IN_PALM`` with the pen turned by ``angle`` (rad) about its own axis."""
    turn = np.eye(4)
    turn[:2, :2] = [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]
    return TOOL_IN_PALM @ turn


def grasp_in_tool(angle: float = 0.0) -> np.ndarray:
    """The nominal TCP pose in the pen frame for a grasp turned by ``angle`` (rad) about the pen axis."""
    return np.linalg.inv(turned(angle))


class PenExpert(ScriptedExpert):
    """Side pinch, lift out of the stand, carry, index click (see the module docstring)."""

    # ------------------------------------------------------------------ fingers on the scene
    def _index_on_button(self, along: float) -> Callable[[DexToolTask], np.ndarray]:
        """Index targets putting its pad ``along`` m above the button's rest top, on the pen axis."""

        def fn(env: DexToolTask) -> np.ndarray:
            tool = np.linalg.inv(env.robot.tcp_pose().matrix()) @ env.tool.pose().matrix()
            top = env.spec.functional_point[2]
            index = leap_finger("index")
            # The pad centre sits one pad radius above the contact, so the pad's side meets the button top.
            target = tool[:3, :3] @ np.array([0.0, 0.0, top + along + index.pad_radius]) + tool[:3, 3]
            return index.point_ik(target, env.robot.prev_target[6:], INDEX_CLICK_POINT, rest=INDEX_REST)

        return fn

    # ------------------------------------------------------------------ planning
    def _disc_hit(self, pose: np.ndarray) -> bool:
        """Whether the reference disc lies inside the box around the hand and the held pen at TCP ``pose``."""
        d = np.linalg.inv(pose) @ np.append(self._disc, 1.0)
        lo, hi = HAND_BOX
        return bool(np.all(d[:3] > lo - DISC_MARGIN) and np.all(d[:3] < hi + DISC_MARGIN))

    def _path_cost(self, poses: list[np.ndarray], q0: np.ndarray) -> tuple[float, np.ndarray]:
        """10 per IK failure and 1 per disc hit along straight segments through ``poses``, from arm joints ``q0``.

        The arm IK is solved step by step from the previous solution, as the controller does, so a pose the arm
        reaches only on another IK branch counts as a failure.
        """
        cost, q = 0.0, np.asarray(q0, dtype=float).copy()
        for a_pose, b_pose in itertools.pairwise(poses):
            rel = Rotation.from_matrix(b_pose[:3, :3] @ a_pose[:3, :3].T).as_rotvec()
            dist = float(np.linalg.norm(b_pose[:3, 3] - a_pose[:3, 3]))
            n = max(1, int(np.ceil(max(dist / 0.02, np.linalg.norm(rel) / 0.1))))
            for k in range(1, n + 1):
                t = k / n
                pose = np.eye(4)
                pose[:3, :3] = Rotation.from_rotvec(rel * t).as_matrix() @ a_pose[:3, :3]
                pose[:3, 3] = a_pose[:3, 3] + t * (b_pose[:3, 3] - a_pose[:3, 3])
                q_new, ok = self.env.robot.ik.solve(pose, q)
                if ok:
                    q = q_new
                else:
                    cost += 10.0
                if self._disc_hit(pose):
                    cost += 1.0
        return cost, q

    @staticmethod
    def _transits(lift: np.ndarray, pre: np.ndarray) -> list[list[np.ndarray]]:
        """Candidate via points from the lifted pose to the pre-goal: straight up, or 10 cm aside then up."""
        options = []
        directions = [None, *[np.array([np.cos(a), np.sin(a)]) for a in np.radians(np.arange(0, 360, 45))]]
        for d in directions:
            via = lift.copy()
            if d is not None:
                via[:2, 3] += ASIDE * d
            up = via.copy()
            up[2, 3] = max(via[2, 3], pre[2, 3])
            options.append(([via] if d is not None else []) + [up])
        return options

    def _approach(self, grasp: np.ndarray) -> list[np.ndarray]:
        """Via points before the grasp pose: up high, above the approach point, down to it."""
        back = grasp.copy()
        back[:3, 3] += grasp[:3, 2] * APPROACH_BACK
        high = back.copy()
        high[2, 3] = max(high[2, 3], SAFE_HEIGHT)
        up = self.env.robot.tcp_target.copy()
        up[2, 3] = max(up[2, 3], SAFE_HEIGHT)
        return [up, high, back]

    def _choose(self, env: DexToolTask) -> tuple[float, list[np.ndarray]]:
        """The grasp angle (rad) and transit via points with the lowest planned cost."""
        tool = env.tool.pose().matrix()
        best: tuple[float, float, list[np.ndarray]] | None = None
        for angle in np.radians(GRASP_ANGLES_DEG):
            g = grasp_in_tool(angle)
            grasp = tool @ g
            cost, q = self._path_cost([env.robot.tcp_target.copy(), *self._approach(grasp), grasp],
                                      env.robot.prev_target[:6])
            if best is not None and cost >= best[0]:
                continue
            lifted = raised(grasp, LIFT)
            pre = env.goal.matrix() @ along_axis(PRE_GOAL) @ g
            goal = env.goal.matrix() @ g
            transit: tuple[float, list[np.ndarray]] | None = None
            for vias in self._transits(lifted, pre):
                c, _ = self._path_cost([grasp, lifted, *vias, pre, goal], q)
                if transit is None or c < transit[0]:
                    transit = (c, vias)
                if c == 0.0:
                    break
            assert transit is not None
            # Among equals, prefer the grasp closer to the arm: more of the workspace stays reachable.
            total = cost + transit[0] + 0.2 * float(np.linalg.norm(grasp[:2, 3] - ARM_BASE_XY))
            if best is None or total < best[0]:
                best = (total, float(angle), transit[1])
        assert best is not None
        return best[1], best[2]

    # ------------------------------------------------------------------ plan
    def plan(self, env: DexToolTask) -> list[Waypoint]:
        self._disc = np.asarray(env.reference.world_pose(env.goal).p)
        self.grasp_angle, vias = self._choose(env)
        grasp = env.tool.pose().matrix() @ grasp_in_tool(self.grasp_angle)
        up, high, back = self._approach(grasp)
        transit = [Waypoint(v, None, steps=50, speed=0.008, rot_speed=0.04, name=f"via{k}")
                   for k, v in enumerate(vias)]
        return [
            Waypoint(up, Q_OPEN, steps=25, speed=0.015, name="raise"),
            Waypoint(high, Q_OPEN, steps=60, speed=0.015, rot_speed=0.06, name="orient"),
            Waypoint(back, Q_OPEN, steps=40, speed=0.012, name="descend"),
            Waypoint(grasp, Q_OPEN, steps=40, speed=0.006, name="approach", hold=3),
            *pad_pinch(Q_CONTACT, Q_SQUEEZE),
            lift(grasp, LIFT, steps=30, speed=0.005, hold=3),
            *transit,
            # The grasp is measured when the transit to the goal ends (how the pen really sits in the hand), and
            # again before the last 4 cm: the pen may have turned a little in the pinch on the way.
            Waypoint(CarryTarget(along_axis(PRE_GOAL)), None, steps=60, speed=0.008, rot_speed=0.04, name="pre"),
            Waypoint(CarryTarget(), None, steps=30, speed=0.006, rot_speed=0.04, name="place", hold=5),
            Waypoint(None, self._index_on_button(BUTTON_HOVER), steps=25, finger_speed=0.05, name="hover"),
            Waypoint(None, self._index_on_button(BUTTON_PRESS), steps=40, finger_speed=0.02, name="press"),
            hold(),
        ]
