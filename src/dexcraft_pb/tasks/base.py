"""The task contract: load the scene, initialise an episode from a seed, step at 20 Hz, observe, evaluate.

A task file declares its tool, its randomization ranges and its fixtures; everything else is here. Episodes
rebuild the scene from scratch (``resetSimulation`` + reload), so the same seed gives a bitwise-identical
episode whatever ran before. ``evaluate()`` is the single source of success and stage signals: rewards, eval,
MimicGen and the experts read it. It only reads the state; ``reset`` and ``step`` then make the stage and
failure it found the episode's own (``_advance_stage``), once per control step.

Physics honesty: the tool is a free body held only by contact and friction. Nothing here creates a
constraint between hand and tool, moves the tool after ``reset``, or touches masses or gravity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pybullet
from scipy.spatial.transform import Rotation

from dexcraft_pb.errors import UnknownNameError
from dexcraft_pb.keys import OBS_MODES, Stage, observation_keys
from dexcraft_pb.robots.joint_orders import LEAP_FINGER_LINKS, LEAP_KEYPOINT_LINKS
from dexcraft_pb.robots.xarm6_leap import XArm6Leap
from dexcraft_pb.sim.cameras import DEFAULT_CAMERAS, PointCloudConfig, capture, capture_pointcloud, scene_pointcloud
from dexcraft_pb.sim.client import PhysicsConfig, configure, make_client
from dexcraft_pb.sim.pose import Pose, pose_errors
from dexcraft_pb.sim.render import render_rgb
from dexcraft_pb.tools.fixtures import load_fixture, load_ghost, reference_for, support_for
from dexcraft_pb.tools.loader import ToolHandle, load_tool, reset_base_frame
from dexcraft_pb.tools.registry import resolve_spec

TABLE_HALF_EXTENTS = (0.6, 0.6, 0.02)
TABLE_CENTRE = (-0.2, 0.0, -0.02)  # top surface at z = 0
GHOST_PARKING = Pose((0.0, 0.0, -5.0))  # where the ghost waits while observation cameras render

# Blow-up bounds: beyond these the episode ends as failed (the run goes on).
MAX_JOINT_SPEED = 60.0  # rad/s
MAX_TOOL_SPEED = 8.0  # m/s
MIN_TOOL_HEIGHT = -0.2  # m, below the table


@dataclass(frozen=True)
class Randomization:
    """Initial pose and goal ranges (paper appendix A.2). Angles in degrees, distances in metres.

    Attributes:
        spawn_centre: centre of the square the tool spawns in (and the goal's xy square).
        spawn_half: half side of both squares (0.05 -> a 0.1 × 0.1 m region).
        spawn_yaw: z-rotation range of the tool at spawn.
        goal_yaw: z-rotation range of the goal.
        goal_pitch: y-rotation range of the goal.
        goal_height: goal height above the tool's spawn height.
    """

    spawn_centre: tuple[float, float] = (-0.1, 0.0)
    spawn_half: float = 0.05
    spawn_yaw: tuple[float, float] = (-30.0, 30.0)
    goal_yaw: tuple[float, float] = (-30.0, 30.0)
    goal_pitch: tuple[float, float] = (-60.0, 0.0)
    goal_height: tuple[float, float] = (0.1, 0.3)


@dataclass(frozen=True)
class SuccessThresholds:
    position: float = 0.04  # m
    rotation_deg: float = 30.0
    grasp_force: float = 0.5  # N, per finger
    grasp_fingers: int = 2


class DexToolTask:
    """Base of the six DexCraft tool tasks (xArm6 + LEAP, one articulated tool, a goal pose).

    Args:
        obs_mode: "state", "pointcloud", "rgb" or "all" — a user pays only for what they use.
        gui: open the PyBullet GUI (for a person); the default is headless DIRECT.
        physics: engine settings.
        max_episode_steps: episode length at 20 Hz (default: the task's registered length).
    """

    task_name: ClassVar[str]
    max_episode_steps: ClassVar[int]
    tool_name: ClassVar[str]
    randomization: ClassVar[Randomization] = Randomization()
    thresholds: ClassVar[SuccessThresholds] = SuccessThresholds()
    self_collision: ClassVar[bool] = False

    def __init__(self, obs_mode: str = "state", gui: bool = False, physics: dict[str, Any] | None = None,
                 max_episode_steps: int | None = None) -> None:
        if obs_mode not in OBS_MODES:
            raise UnknownNameError(f"unknown observation mode {obs_mode!r}; modes: {', '.join(OBS_MODES)}")
        self.obs_mode = obs_mode
        self.physics = PhysicsConfig(**(physics or {}))
        self.client = make_client(gui=gui, config=self.physics)
        self.spec = resolve_spec(self.tool_name)
        self.episode_steps = max_episode_steps or type(self).max_episode_steps
        self.pointcloud_config = PointCloudConfig()
        self.rng = np.random.default_rng(0)
        self.seed: int | None = None
        self.elapsed_steps = 0
        self.stage = int(Stage.GRASP)
        self.fail_reason = ""
        self._loaded = False

    # ----------------------------------------------------------------- scene
    def _load_scene(self) -> None:
        client = self.client
        client.resetSimulation()
        configure(client, self.physics)
        shape = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=TABLE_HALF_EXTENTS)
        visual = client.createVisualShape(pybullet.GEOM_BOX, halfExtents=TABLE_HALF_EXTENTS,
                                          rgbaColor=[0.55, 0.42, 0.3, 1.0])
        self.table = client.createMultiBody(0.0, shape, visual, TABLE_CENTRE)
        client.changeDynamics(self.table, -1, lateralFriction=0.5)
        self.robot = XArm6Leap(client, self_collision=self.self_collision)
        first_hand_link = self.robot.link_id("palm_lower")
        self.hand_links = {i for i in self.robot.link_index.values() if i >= first_hand_link}
        self._finger_link_ids = {
            finger: {self.robot.link_id(name) for name in links} for finger, links in LEAP_FINGER_LINKS.items()
        }
        self.tool: ToolHandle = load_tool(client, self.spec, self.spec.rest_pose(self.randomization.spawn_centre))
        self.support = support_for(self.spec)
        self.support_body = (load_fixture(client, self.support.fixture, GHOST_PARKING)
                             if self.support is not None else None)
        self.reference = reference_for(self.spec)
        self.reference_body = load_fixture(client, self.reference.fixture, GHOST_PARKING)
        self.ghost = load_ghost(client, self.spec, GHOST_PARKING)
        self._loaded = True

    # --------------------------------------------------------------- episode
    def sample_tool_pose(self, rng: np.random.Generator) -> Pose:
        r = self.randomization
        xy = np.asarray(r.spawn_centre) + rng.uniform(-r.spawn_half, r.spawn_half, size=2)
        yaw = math.radians(rng.uniform(*r.spawn_yaw))
        pose = self.spec.rest_pose((float(xy[0]), float(xy[1])), yaw)
        if self.support is not None:
            pose = Pose((pose.p[0], pose.p[1], pose.p[2] + self.support.tool_lift), pose.q_xyzw)
        return pose

    def sample_goal_pose(self, rng: np.random.Generator, tool_pose: Pose) -> Pose:
        r = self.randomization
        xy = np.asarray(r.spawn_centre) + rng.uniform(-r.spawn_half, r.spawn_half, size=2)
        z = tool_pose.p[2] + rng.uniform(*r.goal_height)
        pitch = math.radians(rng.uniform(*r.goal_pitch))
        yaw = math.radians(rng.uniform(*r.goal_yaw))
        # Extrinsic x-y-z: tilt about world y first, then turn about world z; the tool starts upright.
        quat = Rotation.from_euler("xyz", [0.0, pitch, yaw]).as_quat()
        return Pose((float(xy[0]), float(xy[1]), float(z)), tuple(float(v) for v in quat))

    def reset(self, seed: int | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode; the same seed gives the same episode."""
        if seed is None:
            seed = int(self.rng.integers(0, 2**31 - 1))
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self._load_scene()
        self.tool_start = self.sample_tool_pose(self.rng)
        self.goal = self.sample_goal_pose(self.rng, self.tool_start)
        self.tool.reset(self.tool_start)
        if self.support is not None:
            rest_frame = Pose((self.tool_start.p[0], self.tool_start.p[1],
                               self.tool_start.p[2] - self.support.tool_lift), self.tool_start.q_xyzw)
            reset_base_frame(self.client, self.support_body, self.support.world_pose(rest_frame))
        reset_base_frame(self.client, self.reference_body, self.reference.world_pose(self.goal))
        self.ghost.place(self.goal)
        self.robot.reset()
        # Let the tool settle on the table (and in its support) before the first observation.
        for _ in range(24):
            self.client.stepSimulation()
        self.elapsed_steps = 0
        self.stage = int(Stage.GRASP)
        self.fail_reason = ""
        info = self.evaluate()
        self._advance_stage(info)
        return self.observe(), info

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """One 20 Hz control step: ``(obs, reward, terminated, truncated, info)``."""
        self.robot.set_action(action)
        n = self.physics.substeps
        for k in range(n):
            self.robot.apply_substep(k, n)
            self.client.stepSimulation()
        self.elapsed_steps += 1
        info = self.evaluate()
        self._advance_stage(info)
        reward = self.compute_dense_reward(info)
        terminated = bool(info["success"] or info["fail"])
        truncated = bool(not terminated and self.elapsed_steps >= self.episode_steps)
        return self.observe(), reward, terminated, truncated, info

    # --------------------------------------------------------------- signals
    def finger_forces(self) -> dict[str, float]:
        """Total normal force (N) each LEAP finger applies to the tool."""
        forces = dict.fromkeys(self._finger_link_ids, 0.0)
        for pt in self.client.getContactPoints(bodyA=self.robot.body, bodyB=self.tool.body_id):
            for finger, links in self._finger_link_ids.items():
                if pt[3] in links:
                    forces[finger] += pt[9]
        return forces

    def tool_supported(self) -> bool:
        """Whether the tool touches anything but the robot: the table, its support fixture or the reference
        object (then a grasp may be a pinch of a tool that still lies where it was)."""
        others = [self.table, self.reference_body] + ([self.support_body] if self.support_body is not None else [])
        return any(self.client.getContactPoints(bodyA=self.tool.body_id, bodyB=body) for body in others)

    def pose_error(self) -> tuple[float, float]:
        """(position error m, orientation error deg) of the tool against the goal."""
        position, rotation_deg = pose_errors(self.tool.pose().as_array(), self.goal.as_array())
        return float(position), float(rotation_deg)

    def _blow_up(self) -> str:
        qvel = self.robot.joint_velocities()
        lin, _ = self.client.getBaseVelocity(self.tool.body_id)
        tool_z = self.tool.pose().p[2]
        if not (np.all(np.isfinite(qvel)) and np.all(np.isfinite(lin)) and math.isfinite(tool_z)):
            return "nan"
        if np.abs(qvel).max() > MAX_JOINT_SPEED:
            return "robot_joint_speed"
        if np.linalg.norm(lin) > MAX_TOOL_SPEED:
            return "tool_speed"
        if tool_z < MIN_TOOL_HEIGHT:
            return "tool_fell_off_table"
        return ""

    def evaluate(self) -> dict[str, Any]:
        """Success and stage signals of the current state (the single source of truth); changes nothing.

        ``stage``, ``fail`` and ``fail_reason`` are the episode's progress as this state makes it: the stage
        moves on from the one reached so far (grasp -> align once grasped, align -> trigger once grasped and
        aligned), and the first blow-up stays the failure reason. ``_advance_stage`` records them.
        """
        forces = self.finger_forces()
        n_fingers = sum(f > self.thresholds.grasp_force for f in forces.values())
        grasp = n_fingers >= self.thresholds.grasp_fingers
        held = bool(grasp and not self.tool_supported())
        pos_err, rot_err = self.pose_error()
        align = pos_err <= self.thresholds.position and rot_err <= self.thresholds.rotation_deg
        joint = self.tool.joint_position()
        trigger = self.spec.is_triggered(joint)
        success = bool(align and trigger)
        stage = self.stage
        if grasp and stage == Stage.GRASP:
            stage = int(Stage.ALIGN)
        if grasp and align and stage == Stage.ALIGN:
            stage = int(Stage.TRIGGER)
        blow_up = self._blow_up()
        fail_reason = self.fail_reason or blow_up
        return {
            "success": success,
            "fail": bool(fail_reason),
            "fail_reason": fail_reason,
            "grasp": bool(grasp),
            "held": held,
            "align": bool(align),
            "trigger": bool(trigger),
            "stage": stage,
            "n_fingers_in_contact": int(n_fingers),
            "position_error": pos_err,
            "rotation_error_deg": rot_err,
            "joint_position": joint,
            "elapsed_steps": self.elapsed_steps,
        }

    def _advance_stage(self, info: dict[str, Any]) -> None:
        """Make the stage and failure reason ``info`` (this state's ``evaluate``) found the episode's own; called
        once per reset and per control step, so the stage only moves on with simulated time."""
        self.stage = int(info["stage"])
        self.fail_reason = str(info["fail_reason"])

    def compute_dense_reward(self, info: dict[str, Any]) -> float:
        """Staged dense reward in [0, 1] (normalized by its maximum of 6).

        reach (≤ 1): palm close to the tool; grasp (+1); align (≤ 2): pose error shrinking while grasped;
        trigger (≤ 1): joint progress towards its threshold while aligned; success (+1) on top of everything,
        so a successful step always scores highest (stages add up; none overwrites another).
        """
        palm = np.asarray(self.robot.tcp_pose().p)
        reach = 1.0 - math.tanh(5.0 * float(np.linalg.norm(palm - np.asarray(self.tool.pose().p))))
        reward = reach
        if info["grasp"]:
            reward += 1.0
            reward += 1.0 - math.tanh(5.0 * info["position_error"])
            reward += 1.0 - min(info["rotation_error_deg"] / 180.0, 1.0)
            if info["align"]:
                span = abs(self.spec.threshold - self.spec.rest) or 1.0
                reward += min(abs(info["joint_position"] - self.spec.rest) / span, 1.0)
        if info["success"]:
            reward += 1.0
        return reward / 6.0

    # ----------------------------------------------------------- observation
    def observe(self) -> dict[str, np.ndarray]:
        proprio = self.robot.proprioception()
        obs = {key: np.asarray(value, dtype=np.float32) for key, value in proprio.items()}
        obs["hand_kp"] = self.robot.link_positions(LEAP_KEYPOINT_LINKS).astype(np.float32)
        if self.obs_mode in ("pointcloud", "rgb", "all"):
            goal = self.ghost.pose()
            self.ghost.place(GHOST_PARKING)  # observations never see the goal ghost
            if self.obs_mode == "pointcloud":  # depth + segmentation of the window around the tool and the hand
                obs["pointcloud"], obs["point_labels"] = capture_pointcloud(
                    self.client, DEFAULT_CAMERAS, self.observed_objects, self.robot.body, self.hand_links,
                    self.pointcloud_config)
            else:  # one full render per camera serves the image and, in "all", the cloud
                frames = [capture(self.client, cam) for cam in DEFAULT_CAMERAS]
                if self.obs_mode == "all":
                    obs["pointcloud"], obs["point_labels"] = scene_pointcloud(
                        frames, self.observed_objects, self.robot.body, self.hand_links, self.pointcloud_config)
                obs["rgb"] = np.stack([f.rgb.transpose(2, 0, 1) for f in frames]).astype(np.uint8)
            self.ghost.place(goal)
        return obs

    @property
    def observed_objects(self) -> set[int]:
        """Bodies the cloud labels ``is_object``: the tool and the reference object, which marks the goal (the
        policy sees where to bring the tool; the goal ghost itself stays hidden)."""
        return {self.tool.body_id, self.reference_body}

    def observation_spec(self) -> dict[str, Any]:
        return observation_keys(self.obs_mode)

    def render(self, width: int = 320, height: int = 240) -> np.ndarray:
        """(H, W, 3) uint8 view of the scene with the goal ghost, for videos and people."""
        return render_rgb(self.client, eye=(0.45, -0.65, 0.6), target=(-0.15, 0.0, 0.15), width=width,
                          height=height)

    def close(self) -> None:
        if self.client is not None:
            self.client.disconnect()
            self.client = None  # type: ignore[assignment]

    def __enter__(self) -> DexToolTask:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
