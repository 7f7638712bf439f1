"""Scripted experts: stage machines that act only through ``env.step(action)``, like a teleoperator.

An expert may read privileged state (tool pose, goal pose, contact forces) to decide what to do, but it moves
the robot exclusively with the 22-D delta action, so its demonstrations are replayable and physically honest.

Building blocks:
- ``Waypoint``: a TCP pose target (world frame, 4×4) plus 16 finger targets (paper order) and a step budget;
  either target may be a function of the env, re-evaluated every step, and an ``on_start`` hook may complete
  the targets from the state earlier stages left.
- ``ScriptedExpert``: runs a list of waypoints produced stage by stage by the task's expert subclass.
- ``tcp_delta`` / ``finger_delta``: the bounded action that moves the current targets towards a waypoint.
- ``measured_grasp`` / ``carry_to_goal``: how the tool sits in the hand, and the TCP pose that puts it at the goal;
  ``functional_point_in_palm``: where the tool's press point is, seen from the palm.

The motions several experts share (approach, close, lift, carry, hold) are in ``experts.motions``; the LEAP
finger kinematics they plan with is ``robots.leap_fingers``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from dexcraft_pb.sim.urdf import Joint
from dexcraft_pb.tasks.base import DexToolTask
from dexcraft_pb.tools.spec import local_to_tool


def tcp_delta(current: np.ndarray, desired: np.ndarray, max_translation: float, max_rotation: float) -> np.ndarray:
    """6-D action moving a 4×4 TCP target towards ``desired`` by at most the given bounds (world axes)."""
    dp = desired[:3, 3] - current[:3, 3]
    norm = np.linalg.norm(dp)
    if norm > max_translation:
        dp = dp * (max_translation / norm)
    rotvec = Rotation.from_matrix(desired[:3, :3] @ current[:3, :3].T).as_rotvec()
    angle = np.linalg.norm(rotvec)
    if angle > max_rotation:
        rotvec = rotvec * (max_rotation / angle)
    # The controller applies extrinsic roll-pitch-yaw; for the small steps used here convert exactly.
    rpy = Rotation.from_rotvec(rotvec).as_euler("xyz")
    return np.concatenate([dp, rpy])


def finger_delta(current: np.ndarray, desired: np.ndarray, max_delta: float) -> np.ndarray:
    return np.clip(desired - current, -max_delta, max_delta)


@dataclass
class Waypoint:
    """Where the TCP and fingers should go, and how.

    Attributes:
        tcp: desired TCP pose (4×4, world) or a callable giving it from the env (re-evaluated every step).
        fingers: desired 16 finger targets, paper order (rad), a callable giving them from the env (re-evaluated
            every step, for targets that follow the measured scene), or None to keep the current targets.
        steps: maximum control steps for this waypoint.
        speed: TCP translation per step (m); rotation per step is ``rot_speed`` (rad).
        tolerance: the waypoint ends early once the TCP target is within this distance (m) and 0.02 rad.
        name: a label for logs.
        on_start: called as ``on_start(env, waypoint)`` at the waypoint's first step, before its targets are
            read: it fills in targets that depend on how the tool settled in the hand (known only after closing).
    """

    tcp: np.ndarray | Callable[[DexToolTask], np.ndarray] | None
    fingers: np.ndarray | Callable[[DexToolTask], np.ndarray] | None = None
    steps: int = 40
    speed: float = 0.01
    rot_speed: float = 0.05
    finger_speed: float = 0.1
    tolerance: float = 0.0
    name: str = ""
    hold: int = 0  # extra steps spent at the waypoint after reaching it
    on_start: Callable[[DexToolTask, Waypoint], None] | None = None


@dataclass
class ScriptedExpert:
    """Follows waypoints planned by ``plan(env)``; subclasses implement ``plan``.

    The plan is built after ``reset``; ``act`` returns the next 22-D action or None when the plan is over.
    """

    env: DexToolTask
    waypoints: list[Waypoint] = field(default_factory=list)
    _index: int = 0
    _steps_in: int = 0
    _held: int = 0

    def plan(self, env: DexToolTask) -> list[Waypoint]:
        raise NotImplementedError

    def reset(self) -> None:
        self.waypoints = self.plan(self.env)
        self._index = self._steps_in = self._held = 0

    @property
    def current(self) -> Waypoint | None:
        return self.waypoints[self._index] if self._index < len(self.waypoints) else None

    def act(self, obs: dict[str, np.ndarray] | None = None, info: dict[str, Any] | None = None) -> np.ndarray:
        """The next 22-D action (zeros once the plan is over: the robot holds its targets)."""
        robot = self.env.robot
        action = np.zeros(22)
        wp = self.current
        if wp is None:
            return action
        if wp.on_start is not None and self._steps_in == 0:
            wp.on_start(self.env, wp)
        target = wp.tcp(self.env) if callable(wp.tcp) else wp.tcp
        fingers = wp.fingers(self.env) if callable(wp.fingers) else wp.fingers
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


def carry_to_goal(env: DexToolTask, grasp_in_tool: np.ndarray) -> np.ndarray:
    """TCP pose that puts the grasped tool at the goal, given the TCP pose measured in the tool frame."""
    return env.goal.matrix() @ grasp_in_tool


def measured_grasp(env: DexToolTask) -> np.ndarray:
    """The current TCP pose in the tool frame (4×4): how the tool actually sits in the hand."""
    return np.linalg.inv(env.tool.pose().matrix()) @ env.robot.tcp_pose().matrix()


def functional_point_in_palm(env: DexToolTask, joint_position: float) -> tuple[np.ndarray, np.ndarray]:
    """The tool's press point and push direction in the palm frame, for the joint at ``joint_position``.

    Uses the measured hand-tool pose (privileged state), so the finger targets follow how the tool actually
    sits in the hand after closing, not how it was planned to.
    """
    spec = env.spec
    joint = _functional_joint(spec.params, spec.joint_name)
    point, direction = local_to_tool(joint, joint_position, spec.functional_point_local,
                                     spec.press_direction_local)
    tool_in_palm = np.linalg.inv(measured_grasp(env))
    return (tool_in_palm[:3, :3] @ np.asarray(point) + tool_in_palm[:3, 3],
            tool_in_palm[:3, :3] @ np.asarray(direction))


@cache
def _functional_joint(params: Any, joint_name: str) -> Joint:
    # Tool parameter records are frozen dataclasses, so one build per tool variant serves every episode.
    return params.build().joint(joint_name)
