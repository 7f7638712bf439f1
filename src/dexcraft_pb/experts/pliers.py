"""Pliers expert: a light thumb-index pinch across both handles, carried to the goal, then squeezed shut.

Grasp. The palm hovers 0.14 m above the pliers, facing down, with the hand's x axis (the direction the fingers
point when straight) along the pliers' +y: the thumb points straight down (CMC flexed 1.5 rad) with its pad on
the outer face of the fixed handle (-y), the index points straight down (MCP 1.5 rad) and its pad closes onto the
outer face of the moving handle (+y). This is the LEAP's natural precision pinch: thumb and index pads oppose
each other along the hand's x axis about 0.14 m below the palm. The middle and ring fingers stay straight, 0.12 m
above the tool, out of the way.

Why such a light pinch: the pinch pushes the handles together, so whatever squeezes them also closes the jaws.
The return spring is a constant-torque motor (0.08 N·m), so the pinch can only be as firm as the spring's push
back on the pads, ``0.08 / r`` at a distance ``r`` from the pivot, before the jaws start to close. The pinch is
therefore placed close to the pivot (``r`` = 0.04 m: 2 N per pad, about twice the friction the 0.18 kg tool
needs) and right above the tool's centre of mass, which is also where its block is, so gravity puts no twist on
the two-point pinch. The pads reach down beside the handles, just outside the 0.04 m block. While closing, the
expert watches the joint and stops tightening once the jaws have moved a little (the spring is then fully
loaded and the pinch carries exactly its force); through the carry it keeps the jaw angle between two bounds
with small finger corrections, as a person keeps a sprung tool open without thinking about it.
``SpringLimitedPinchExpert`` holds that regulation; the stapler expert uses it too (its arm spring limits its
pinch the same way).

Stage plan:
1. ``above``: TCP 8 cm above the grasp pose (computed from the measured tool pose, so the hand follows the
   seed's yaw), thumb and index pre-shaped to point down: the thumb pad 3 mm outside the fixed handle, the
   index pad about 1.5 cm outside the moving one.
2. ``descend``: straight down onto the grasp pose, slowly, so the pads slide in beside the handles.
3. ``close``: the pinch tightens a little per step until the jaw angle drops to ``q_hold``.
4. ``lift``: 10 cm straight up; the pliers leave the block.
5. ``carry``: to 8 cm above the goal, already in the goal orientation. The TCP target is goal @ (TCP in the
   tool frame), re-measured every step, so the held tool, not the hand, goes to the goal; the pitch (up to 60°
   jaws-up) becomes a roll about the hand's x axis, which the xArm mostly does with its last joint.
6. ``place``: straight down onto the goal.
7. ``actuate``: the pinch closes hard (targets well past contact) while the TCP keeps tracking the goal, until
   the jaws are shut.
While the tool is held, the TCP follows a trapezoidal velocity profile (bounded acceleration), and
``GoalTarget`` checks the path with the arm's IK first: if the arm could not follow it to the exact goal, or
only by whipping its wrist through the singularity, the goal is turned by 10-20° about the vertical, inside
the 30° tolerance (measured: 12 of seeds 0-99 need it).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from scipy.spatial.transform import Rotation

from dexcraft_pb.experts.base import ScriptedExpert, Waypoint, measured_grasp, tcp_delta
from dexcraft_pb.robots.controllers import apply_eef_delta
from dexcraft_pb.tasks.base import DexToolTask

# LEAP finger slots (paper order) used here.
INDEX_MCP, THUMB_CMC, INDEX_PIP, THUMB_MCP = 0, 3, 8, 11

# Pre-shape: thumb and index point straight down, the other fingers stay straight (out of the way).
PRESHAPE = np.zeros(16)
PRESHAPE[THUMB_CMC] = 1.5
PRESHAPE[INDEX_MCP] = 1.5
# One unit of pinch: thumb MCP and index PIP flex 1 rad each, moving the two pads toward each other.
PINCH_UNIT = np.zeros(16)
PINCH_UNIT[THUMB_MCP] = 1.0
PINCH_UNIT[INDEX_PIP] = 1.0

# Pinch geometry in the palm frame (forward kinematics of the pre-shape): the thumb pad's surface faces +x at
# x = -0.0715; the thumb and index pads sit at y = 0.008, about 0.142 below the palm.
THUMB_PAD_FACE_X = -0.0715
PINCH_Y = 0.008
PINCH_DEPTH = 0.142
PRELOAD_GAP = 0.003  # m, thumb pad clearance from its handle at the grasp pose
FIXED_HANDLE_OUTER_Y = -0.018  # m, outer face of the fixed handle in the tool frame (handle gap/2 + width)

PINCH_RADIUS = 0.04  # m from the pivot along the handles (above the centre of mass and the block)
APPROACH_HEIGHT = 0.08
LIFT_HEIGHT = 0.10


def grasp_in_tool(radius: float = PINCH_RADIUS) -> np.ndarray:
    """TCP pose (4×4) in the pliers frame for the pinch ``radius`` metres behind the pivot.

    Hand x = tool +y, hand z = tool +z (palm down over the flat pliers), so hand y = tool -x. The thumb pad is
    placed ``PRELOAD_GAP`` outside the fixed handle's outer face; the handles' mid-plane is ``PINCH_DEPTH``
    below the palm. (The thumb goes on the fixed half because that half does not move as the jaws close.)
    """
    out = np.eye(4)
    out[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # columns: hand x, y, z
    thumb_face = np.array([THUMB_PAD_FACE_X - PRELOAD_GAP, PINCH_Y, -PINCH_DEPTH])
    fixed_outer_face = np.array([-radius, FIXED_HANDLE_OUTER_Y, 0.0])
    out[:3, 3] = fixed_outer_face - out[:3, :3] @ thumb_face
    return out


def raised(pose: np.ndarray, height: float) -> np.ndarray:
    """``pose`` moved ``height`` metres up along world z."""
    out = pose.copy()
    out[2, 3] += height
    return out


# Yaw offsets (deg, about the vertical through the goal) tried in turn when the path to the exact goal is out of
# the arm's reach or passes by the wrist singularity; all are well inside the 30° success tolerance.
GOAL_YAW_OPTIONS = (0.0, 10.0, -10.0, 20.0, -20.0)
WRIST_MARGIN = np.radians(10.0)  # keep the xArm's wrist pitch (joint 5) this far from 0 along the path
MAX_JOINT_STEP = 0.15  # rad per control step: faster arm joints would shake the light pinch loose


def ik_rollout(env: DexToolTask, targets: list[np.ndarray], speed: float, rot_speed: float,
               max_steps: int = 150) -> tuple[bool, float, float]:
    """Follow straight TCP paths from the current target through ``targets`` with the controller's IK.

    A kinematic rollout on the arm model only (nothing in the simulation moves): the same bounded steps and the
    same IK, seeded from the current joint targets, that ``env.step`` will use. Returns (every step solved,
    smallest |wrist pitch| on the way (rad), largest arm-joint change in one step (rad)). Near the wrist
    singularity (joint 5 at 0, the flange in line with the forearm) the IK flips joints 4 and 6 by large angles
    in a few steps; those joint speeds would throw the tool out of a two-pad pinch.
    """
    robot = env.robot
    tcp, q = robot.tcp_target.copy(), robot.prev_target[:6].copy()
    wrist, jump = abs(float(q[4])), 0.0
    for target in targets:
        for _ in range(max_steps):
            delta = tcp_delta(tcp, target, speed, rot_speed)
            if np.linalg.norm(delta) < 1e-6:
                break
            tcp = apply_eef_delta(tcp, delta)
            new_q, ok = robot.ik.solve(tcp, q)
            if not ok:
                return False, wrist, jump
            jump = max(jump, float(np.abs(new_q - q).max()))
            wrist = min(wrist, abs(float(new_q[4])))
            q = new_q
    return True, wrist, jump


class GoalTarget:
    """TCP target that puts the tool, as it sits in the hand right now, at the goal.

    The grasp (TCP in the tool frame) is re-measured at every call, so slip in the hand is corrected. On the
    first call the goal may be turned about the vertical by one of ``GOAL_YAW_OPTIONS``: if the arm cannot follow
    the path to the exact goal with this grasp, or only by swinging its wrist through the singularity, the
    goal is replaced by the first turned one that it can reach smoothly (else the smoothest reachable one), as
    a person would set the tool down a little turned rather than wrench the wrist. One instance serves every
    stage that holds the tool at the goal; ``above`` is the same target ``clearance`` metres higher, where the
    tool is turned into its goal orientation before it is lowered (a straight path from the lift would swing a
    low goal's tool, and the fingers under it, through the table).
    """

    def __init__(self, speed: float, rot_speed: float, clearance: float = 0.08) -> None:
        self.speed = speed
        self.rot_speed = rot_speed
        self.clearance = clearance
        self.goal: np.ndarray | None = None

    def __call__(self, env: DexToolTask) -> np.ndarray:
        grasp = measured_grasp(env)
        if self.goal is None:
            self.goal = self._choose_goal(env, grasp)
        return self.goal @ grasp

    def above(self, env: DexToolTask) -> np.ndarray:
        return raised(self(env), self.clearance)

    def _choose_goal(self, env: DexToolTask, grasp: np.ndarray) -> np.ndarray:
        goal = env.goal.matrix()
        best, best_score = goal, -np.inf
        for yaw in GOAL_YAW_OPTIONS:
            turned = goal.copy()
            turned[:3, :3] = Rotation.from_euler("z", yaw, degrees=True).as_matrix() @ goal[:3, :3]
            path = [raised(turned @ grasp, self.clearance), turned @ grasp]
            ok, wrist, jump = ik_rollout(env, path, self.speed, self.rot_speed)
            if ok and wrist >= WRIST_MARGIN and jump <= MAX_JOINT_STEP:
                return turned
            score = wrist - jump if ok else -np.inf
            if score > best_score:
                best, best_score = turned, score
        return best


def clip_norm(vector: np.ndarray, limit: float) -> np.ndarray:
    norm = float(np.linalg.norm(vector))
    return vector * (limit / norm) if norm > limit else vector


def profiled_step(error: np.ndarray, previous: np.ndarray, max_step: float, max_change: float) -> np.ndarray:
    """One step of a trapezoidal velocity profile toward ``error`` (a translation or a rotation vector).

    The step is at most ``max_step``, changes by at most ``max_change`` from ``previous`` (bounded
    acceleration), never overshoots, and is small enough near the end to stop in time: ``sqrt(2 a d)``.
    """
    distance = float(np.linalg.norm(error))
    if distance < 1e-9:
        return np.zeros_like(error)
    speed = min(max_step, float(np.sqrt(2.0 * max_change * distance)))
    step = previous + clip_norm(error / distance * speed - previous, max_change)
    return clip_norm(step, distance)


class SpringLimitedPinchExpert(ScriptedExpert):
    """A stage machine whose grip is a pinch across the tool's sprung joint, kept as firm as the spring allows.

    Waypoints with ``fingers=None`` hand their finger targets to the regulator: the targets are
    ``open_fingers + squeeze * pinch_unit`` and the scalar ``squeeze`` moves by stage:
    - ``close``: tighten by ``close_rate`` per step until the joint has moved to ``q_hold`` (the spring is then
      fully loaded, so the pads press with exactly its force); the stage ends there;
    - ``lift`` / ``carry`` / ``place``: loosen by ``trim_rate`` if the joint passes ``q_low`` toward the threshold
      (the pinch is closing the tool), tighten if it springs back past ``q_high`` (the pinch is going slack);
    - ``actuate``: tighten by ``actuate_rate`` per step up to ``max_squeeze``: the pads then push with the finger
      motors' full force and the joint closes.
    The TCP of those waypoints moves on a trapezoidal velocity profile (``profiled_step``) instead of the
    constant-speed steps of the base class: a two-pad pinch resists little torque about its own axis, and the
    tool's inertia would twist it out of the pads if the hand started or stopped turning abruptly.
    Subclasses set the class attributes below and implement ``plan``.
    """

    open_fingers: ClassVar[np.ndarray]
    pinch_unit: ClassVar[np.ndarray]
    q_hold: ClassVar[float]
    q_low: ClassVar[float]
    q_high: ClassVar[float]
    close_rate: ClassVar[float] = 0.015
    trim_rate: ClassVar[float] = 0.005
    actuate_rate: ClassVar[float] = 0.05
    max_squeeze: ClassVar[float] = 0.9
    accel: ClassVar[float] = 0.0015  # m/step^2 (0.6 m/s^2) while holding the tool
    rot_accel: ClassVar[float] = 0.004  # rad/step^2 (1.6 rad/s^2)

    def reset(self) -> None:
        self.squeeze = 0.0
        self._velocity = np.zeros(3)  # last TCP step: translation (m) and rotation vector (rad)
        self._spin = np.zeros(3)
        super().reset()

    def act(self, obs: dict[str, np.ndarray] | None = None, info: dict[str, Any] | None = None) -> np.ndarray:
        wp = self.current
        action = super().act(obs, info)
        if wp is not None and wp.fingers is None:
            action[6:] = self._pinch_delta(wp.name)
            if wp.tcp is not None:
                target = wp.tcp(self.env) if callable(wp.tcp) else wp.tcp
                action[:6] = self._profiled_tcp_delta(target, wp.speed, wp.rot_speed)
            if wp.name == "close" and self.current is wp and self.env.tool.joint_position() <= self.q_hold:
                self._next_waypoint()
        self._velocity = action[:3].copy()
        self._spin = Rotation.from_euler("xyz", action[3:6]).as_rotvec()
        return action

    def _profiled_tcp_delta(self, target: np.ndarray, speed: float, rot_speed: float) -> np.ndarray:
        current = self.env.robot.tcp_target
        translation = profiled_step(target[:3, 3] - current[:3, 3], self._velocity, speed, self.accel)
        turn = Rotation.from_matrix(target[:3, :3] @ current[:3, :3].T).as_rotvec()
        spin = profiled_step(turn, self._spin, rot_speed, self.rot_accel)
        # The controller applies extrinsic roll-pitch-yaw about the TCP; convert the rotation vector exactly.
        return np.concatenate([translation, Rotation.from_rotvec(spin).as_euler("xyz")])

    def _next_waypoint(self) -> None:
        """End the current waypoint early (its end test is the tool's joint, not the TCP)."""
        self._index += 1
        self._steps_in = self._held = 0

    def _pinch_delta(self, stage: str) -> np.ndarray:
        q = self.env.tool.joint_position()
        if stage == "close" and q > self.q_hold:
            self.squeeze += self.close_rate
        elif stage in ("lift", "carry", "place"):
            if q < self.q_low:
                self.squeeze -= self.trim_rate
            elif q > self.q_high:
                self.squeeze += self.trim_rate
        elif stage == "actuate":
            self.squeeze += self.actuate_rate
        self.squeeze = min(self.squeeze, self.max_squeeze)
        target = self.open_fingers + self.squeeze * self.pinch_unit
        return np.clip(target - self.env.robot.prev_target[6:], -0.1, 0.1)


class PliersExpert(SpringLimitedPinchExpert):
    """Scripted pliers expert; see the module docstring for the grasp and the stage plan."""

    open_fingers = PRESHAPE
    pinch_unit = PINCH_UNIT
    q_hold = 0.24  # rad: stop tightening once the jaws have closed this far from 0.3
    q_low = 0.12  # rad: loosen if the jaws close past this while carrying (success threshold: 0.05)
    q_high = 0.28  # rad: tighten if the spring pushes the jaws back open

    def plan(self, env: DexToolTask) -> list[Waypoint]:
        grasp = env.tool.pose().matrix() @ grasp_in_tool()
        at_goal = GoalTarget(speed=0.01, rot_speed=0.05)
        return [
            Waypoint(raised(grasp, APPROACH_HEIGHT), PRESHAPE, steps=70, speed=0.015, rot_speed=0.08,
                     tolerance=0.002, name="above"),
            Waypoint(grasp, PRESHAPE, steps=30, speed=0.008, tolerance=0.001, name="descend", hold=2),
            Waypoint(grasp, None, steps=30, name="close", hold=30),
            Waypoint(raised(grasp, LIFT_HEIGHT), None, steps=30, speed=0.008, tolerance=0.002, name="lift"),
            Waypoint(at_goal.above, None, steps=90, speed=at_goal.speed, rot_speed=at_goal.rot_speed,
                     tolerance=0.003, name="carry"),
            Waypoint(at_goal, None, steps=40, speed=at_goal.speed, rot_speed=at_goal.rot_speed, tolerance=0.001,
                     name="place", hold=5),
            Waypoint(at_goal, None, steps=60, speed=0.004, rot_speed=0.02, name="actuate", hold=60),
        ]
