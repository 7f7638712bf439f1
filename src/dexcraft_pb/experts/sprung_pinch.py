"""A pinch across a tool's sprung joint, kept as firm as the spring allows; shared by the pliers and stapler experts.

The pinch pushes on the tool's moving part, so whatever squeezes it also works the tool. The return spring is a
constant-torque motor, so the pinch can only be as firm as the spring's push back on the pads (its torque over
the pads' distance from the joint) before the tool starts to close. While closing, the expert watches the joint
and stops tightening once it has moved a little (the spring is then fully loaded and the pinch carries exactly
its force); through the carry it keeps the joint between two bounds with small finger corrections, as a person
keeps a sprung tool open without thinking about it, and only squeezes hard at the goal.

Stage plan (``SpringLimitedPinchExpert.plan``):
1. ``above``: TCP 8 cm above the grasp pose (computed from the measured tool pose, so the hand follows the
   seed's yaw), the fingers pre-shaped beside the faces the pads will press.
2. ``descend``: straight down onto the grasp pose, slowly, so the pads slide in beside the tool.
3. ``close``: the pinch tightens a little per step until the joint has moved to ``q_hold``.
4. ``lift``: 10 cm straight up.
5. ``carry``: to 8 cm above the goal, already in the goal orientation. The TCP target is goal @ (TCP in the
   tool frame), re-measured every step, so the held tool, not the hand, goes to the goal.
6. ``place``: straight down onto the goal.
7. ``actuate``: the pinch closes hard (targets well past contact) while the TCP keeps tracking the goal, until
   the tool is shut.
While the tool is held, the TCP follows a trapezoidal velocity profile (bounded acceleration), and
``GoalTarget`` checks the path with the arm's IK first: if the arm could not follow it to the exact goal, or
only by whipping its wrist through the singularity, the goal is turned by 10-20° about the vertical, inside
the 30° tolerance.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from scipy.spatial.transform import Rotation

from dexcraft_pb.experts.base import ScriptedExpert, Waypoint, measured_grasp, tcp_delta
from dexcraft_pb.experts.motions import approach_from_above, lift, raised
from dexcraft_pb.robots.controllers import apply_eef_delta
from dexcraft_pb.tasks.base import DexToolTask

APPROACH_HEIGHT = 0.08  # m above the grasp pose before descending
LIFT_HEIGHT = 0.10  # m, straight up after closing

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
    Subclasses set the class attributes below and implement ``tcp_in_tool``; the stage plan is the module's.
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
    # Stage budgets and speeds of the plan.
    close_steps: ClassVar[int] = 30  # the close ends on the joint (``q_hold``) or after this many steps
    lift_steps: ClassVar[int] = 30
    lift_speed: ClassVar[float] = 0.008  # m/step
    carry_steps: ClassVar[int] = 90
    goal_speed: ClassVar[float] = 0.01  # m/step, carrying and placing
    goal_rot_speed: ClassVar[float] = 0.05  # rad/step

    def tcp_in_tool(self) -> np.ndarray:
        """The TCP pose (4×4) in the tool frame at the grasp."""
        raise NotImplementedError

    def plan(self, env: DexToolTask) -> list[Waypoint]:
        grasp = env.tool.pose().matrix() @ self.tcp_in_tool()
        at_goal = GoalTarget(speed=self.goal_speed, rot_speed=self.goal_rot_speed)
        return [
            *approach_from_above(grasp, self.open_fingers, APPROACH_HEIGHT, above_steps=70, descend_steps=30,
                                 above_tolerance=0.002, descend_tolerance=0.001, hold=2),
            # hold = steps: the close never ends on "reached"; the regulator ends it once the joint is at q_hold.
            Waypoint(grasp, None, steps=self.close_steps, name="close", hold=self.close_steps),
            lift(grasp, LIFT_HEIGHT, steps=self.lift_steps, speed=self.lift_speed, tolerance=0.002),
            Waypoint(at_goal.above, None, steps=self.carry_steps, speed=at_goal.speed, rot_speed=at_goal.rot_speed,
                     tolerance=0.003, name="carry"),
            Waypoint(at_goal, None, steps=40, speed=at_goal.speed, rot_speed=at_goal.rot_speed, tolerance=0.001,
                     name="place", hold=5),
            Waypoint(at_goal, None, steps=60, speed=0.004, rot_speed=0.02, name="actuate", hold=60),
        ]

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
