"""One grasp attempt: a static grasp becomes one simulated, recorded, filtered trajectory (appendix C.3).

Key frames, in the order the floating Shadow hand visits them:

1. a random start pose, fingers open (10 % of the time a fixed rest pose above the workspace);
2. the open hand at the first (farthest) pre-grasp root pose;
3. the pre-grasp rows (root and fingers), then the grasp, then the squeeze;
4. a short straight lift, then a translated final pose that keeps the squeeze orientation and fingers.

Motion 1 → 2 is planned with OMPL RRTConnect over the root pose (:mod:`dexcraft_pb.pretrain.planner`),
collision-checked against the object and its support; later motions are interpolated on one time profile
(:mod:`dexcraft_pb.pretrain.motion`), so the palm and the fingers move smoothly. The scene (object, pedestal,
start and end poses) comes from :mod:`dexcraft_pb.pretrain.placement`; the steps are recorded by
:class:`~dexcraft_pb.pretrain.recorder.Recorder`, whose docstring lists the stored keys.

Physics filter: a trajectory is kept only if, after its last action, the object is lifted (off its support
and at least ``FilterConfig.min_lift`` above its start), has stayed with the hand (moved less than
``FilterConfig.max_slip`` in the palm frame since the squeeze) and at least ``FilterConfig.min_fingers``
fingers touch it. With ``approach_only`` the trajectory ends at the grasp and the filter asks for finger
contact and an object not knocked away instead. Each rejection carries one reason (:data:`REJECTION_REASONS`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pybullet_utils.bullet_client import BulletClient

from dexcraft_pb.keys import PretrainStage
from dexcraft_pb.pretrain.grasp_object import GraspObject
from dexcraft_pb.pretrain.grasp_record import NUM_SHADOW_JOINTS, GraspRecord
from dexcraft_pb.pretrain.motion import canonical_quat, distance, path_waypoints, rotation_angle, segment_steps
from dexcraft_pb.pretrain.placement import (
    Placement,
    RestingPose,
    keyframe_joints,
    keyframe_root,
    load_table,
    place_grasp,
    planning_scene,
    resting_poses,
    sample_end,
    sample_start,
)
from dexcraft_pb.pretrain.planner import SE3Planner, path_length
from dexcraft_pb.pretrain.recorder import Recorder, hand_keypoints
from dexcraft_pb.pretrain.trajectory_config import FilterConfig, TrajectoryConfig
from dexcraft_pb.robots.keypoints import KeypointFK, shadow_keypoints
from dexcraft_pb.robots.shadow_floating import ShadowFloating
from dexcraft_pb.sim.client import make_client
from dexcraft_pb.sim.pose import Pose

# Every reason an attempt can be rejected for, in the order the checks run.
REJECTION_REASONS: tuple[str, ...] = (
    "no_object",  # the grasp names no usable object geometry
    "synthesis_failed",  # the synthesizer returned no grasp
    "unplaceable",  # synthesized, but no pedestal can carry the object clear of the grasp (PlacementProbe)
    "support_collision",  # no resting pose keeps the grasp clear of the pedestal and the table
    "pregrasp_collision",  # the open hand at the pre-grasp pose touches the object
    "no_free_start",  # no collision-free random start pose was found
    "plan_failed",  # the planner found no approach within its check budget
    "support_unstable",  # the object did not stay at rest on its pedestal
    "blowup",  # NaN or runaway velocities in the simulation
    "dropped",  # the object is not lifted at the end (it fell, or never left the support)
    "slipped",  # lifted, but it moved in the hand by more than the slip bound
    "few_fingers",  # fewer than the required fingers touch it at the end
    "disturbed",  # approach-only: the hand knocked the object away or off its pedestal
    "error",  # an exception inside the attempt (a bug); the run goes on
)

# Rejections that mean no grasp reached the physics pipeline (not counted in the acceptance rate).
NO_GRASP_REASONS = frozenset({"synthesis_failed", "unplaceable", "no_object"})


@dataclass
class AttemptOutcome:
    """One attempt: accepted with its per-step arrays, or rejected with a reason.

    Attributes:
        accepted: passed the physics filter.
        reason: rejection reason (one of :data:`REJECTION_REASONS`), "" when accepted.
        steps: per-step arrays (stacked, leading axis T) when accepted, else None.
        info: JSON-ready facts about the attempt (object, support, sub-goal frames, diagnostics).
        cpu_s: CPU seconds the attempt took (for throughput figures; never stored with the data).
    """

    accepted: bool
    reason: str
    steps: dict[str, np.ndarray] | None
    info: dict[str, Any]
    cpu_s: float = 0.0


def _reject(reason: str, info: dict[str, Any]) -> AttemptOutcome:
    assert reason in REJECTION_REASONS, reason
    return AttemptOutcome(False, reason, None, info)


class AttemptContext:
    """What a worker keeps between attempts: the keypoint FK chain and the resting poses of objects seen.

    Simulation clients are not kept: each attempt gets fresh ones, so its result cannot depend on what the
    worker ran before (bitwise reproducibility across worker counts).
    """

    def __init__(self, max_cached_objects: int = 64) -> None:
        self.fk: KeypointFK = shadow_keypoints()
        self._resting: dict[str, list[RestingPose]] = {}
        self._max_cached = max_cached_objects

    def resting_poses(self, obj: GraspObject) -> list[RestingPose]:
        """The object's resting poses, computed once per object (the oldest of ``max_cached_objects`` dropped)."""
        key = obj.key
        if key not in self._resting:
            if len(self._resting) >= self._max_cached:
                self._resting.pop(next(iter(self._resting)))
            self._resting[key] = resting_poses(obj.mesh, obj.collision_surface())
        return self._resting[key]


def run_attempt(record: GraspRecord, obj: GraspObject, seed: int, config: TrajectoryConfig,
                context: AttemptContext) -> AttemptOutcome:
    """Turn one grasp into one trajectory (or a rejection), deterministically from ``seed``."""
    started = time.process_time()
    info: dict[str, Any] = {"grasp_type": record.grasp_type_name, "grasp_type_id": record.grasp_type_id,
                            "object": dict(obj.spec)}
    planning = make_client()
    try:
        outcome = _run(record, obj, seed, config, context, planning, info)
    finally:
        planning.disconnect()
    outcome.cpu_s = time.process_time() - started
    return outcome


class PlacementProbe:
    """Says, before any planning or simulation, whether a grasp can be set up on a pedestal at all.

    A grasp that wraps the underside of its object leaves no room for anything to carry the object (the
    attempt would end in ``support_collision``). The probe runs the attempt's own placement search
    (:func:`~dexcraft_pb.pretrain.placement.place_grasp`: resting poses drawn by probability, the widest and the
    narrowest pedestal) on one planning client kept for the probe's lifetime: a few milliseconds per grasp,
    against seconds of synthesis and simulation. Given the seed of the attempt that would run the grasp, its
    answer is that attempt's placement (``place_grasp`` is the first user of the attempt's generator).
    """

    def __init__(self, config: TrajectoryConfig, context: AttemptContext) -> None:
        self.config = config
        self.context = context
        self.client = make_client()
        self.hand_model, self.table, self.checker = planning_scene(self.client)

    def __call__(self, record: GraspRecord, obj: GraspObject, seed: int) -> bool:
        placement = place_grasp(record, obj, self.context.resting_poses(obj), np.random.default_rng(seed),
                                self.config, self.client, self.hand_model, self.checker, self.table, {})
        return placement is not None

    def close(self) -> None:
        self.client.disconnect()


def _run(record: GraspRecord, obj: GraspObject, seed: int, config: TrajectoryConfig, context: AttemptContext,
         planning: BulletClient, info: dict[str, Any]) -> AttemptOutcome:
    rng = np.random.default_rng(seed)
    scene = config.scene
    hand_model, table, checker = planning_scene(planning)
    lower, upper = hand_model.lower, hand_model.upper

    placement = place_grasp(record, obj, context.resting_poses(obj), rng, config, planning, hand_model, checker,
                            table, info)
    if placement is None:
        return _reject("support_collision", info)
    info["support"] = placement.support.to_dict()
    keyframes = placement.keyframes
    pedestal = placement.support.load(planning)
    obj_static = obj.load(planning, placement.object_pose, fixed=True)

    # Approach planning against everything, the fingers open; where straight open fingers would touch the
    # object at the pre-grasp pose, the hand approaches already shaped as the first pre-grasp row instead.
    checker.obstacles = (obj_static, pedestal, table)
    open_pregrasp = keyframe_root(keyframes, 0)
    approach_joints = np.zeros(NUM_SHADOW_JOINTS)
    hand_model.reset_joints(approach_joints)
    if not checker(open_pregrasp):
        approach_joints = keyframe_joints(keyframes.joints[0], lower, upper)
        hand_model.reset_joints(approach_joints)
        if not checker(open_pregrasp):
            return _reject("pregrasp_collision", info)
        info["approach_fingers"] = "pregrasp"
    start = sample_start(rng, scene, checker)
    if start is None:
        return _reject("no_free_start", info)
    plan = SE3Planner(checker, config.planner).plan(start, open_pregrasp, seed=int(rng.integers(1, 2**31 - 1)))
    info["plan"] = {"status": plan.status, "checks": plan.checks}
    if plan.path is None:
        return _reject("plan_failed", info)

    squeeze_root = keyframe_root(keyframes, len(keyframes) - 1)
    end_root = sample_end(rng, scene, squeeze_root)
    sim = make_client()
    try:
        return _execute(record, obj, config, context, sim, placement, plan.path, approach_joints, end_root, lower,
                        upper, info)
    finally:
        sim.disconnect()


def _execute(record: GraspRecord, obj: GraspObject, config: TrajectoryConfig, context: AttemptContext,
             sim: BulletClient, placement: Placement, path: Sequence[Pose], approach_joints: np.ndarray,
             end_root: Pose, lower: np.ndarray, upper: np.ndarray, info: dict[str, Any]) -> AttemptOutcome:
    motion, filters = config.motion, config.filter
    keyframes = placement.keyframes
    load_table(sim)
    pedestal = placement.support.load(sim)
    body = obj.load(sim, placement.object_pose)
    hand = ShadowFloating(sim, path[0])
    hand.reset(path[0], approach_joints)
    recorder = Recorder(sim, hand, body, [pedestal], filters, record.grasp_type_id, config.store_pointcloud)
    for _ in range(motion.settle_steps):
        hand.step(np.zeros(6 + NUM_SHADOW_JOINTS))
    start_obj = recorder.object_pose()
    drift = float(np.linalg.norm(np.subtract(start_obj.p, placement.object_pose.p)))
    if drift > 0.005 or rotation_angle(start_obj, placement.object_pose) > math.radians(3.0):
        return _reject("support_unstable", info)

    # Stage 0: the planned approach, the fingers held.
    for root in path_waypoints(path, motion):
        recorder.step_to(root, approach_joints, PretrainStage.APPROACH)
    approach_steps = len(recorder.rows)
    trans, turn = path_length(path)
    info["approach"] = {"steps": approach_steps, "length_m": round(trans, 4), "turn_rad": round(turn, 4),
                        "object_moved_m": round(distance(recorder.object_pose(), start_obj), 4)}

    # Stage 1: fingers to the first pre-grasp, through the pre-grasp rows, to the grasp and the squeeze.
    frames = [(keyframe_root(keyframes, k), keyframe_joints(keyframes.joints[k], lower, upper))
              for k in range(len(keyframes))]
    current = (path[-1], approach_joints)
    for k, frame in enumerate(frames):
        if config.approach_only and k == len(frames) - 1:
            break  # approach-only trajectories end at the grasp
        n_steps = segment_steps(current, frame, motion.grasp_speed, motion)
        recorder.segment(current, frame, n_steps, PretrainStage.CLOSE, motion.ramp)
        current = frame
        if recorder.blowup:
            return _reject("blowup", info)
    if config.approach_only:
        for _ in range(motion.hold_steps):
            recorder.step_to(current[0], current[1], PretrainStage.CLOSE)
        return _finish_approach_only(recorder, start_obj, approach_steps, context, info, filters)

    for _ in range(motion.grip_steps):
        recorder.step_to(current[0], current[1], PretrainStage.CLOSE)
    # The object in the palm frame after the squeeze: the reference for slip and for the goal pose.
    obj_after_squeeze = recorder.object_pose()
    root_after_squeeze = hand.root_pose()
    info["squeeze"] = {"object_moved_m": round(distance(obj_after_squeeze, start_obj), 4),
                       "fingers": sorted(recorder.fingers_touching())}
    in_hand = root_after_squeeze.inverse() * obj_after_squeeze
    goal_pose = end_root * in_hand
    grasp_steps = len(recorder.rows) - approach_steps

    # Stage 2: straight lift, translation to the final pose, hold.
    lift = Pose((current[0].p[0], current[0].p[1], current[0].p[2] + motion.lift_height), current[0].q_xyzw)
    for target, speed in ((lift, motion.lift_speed), (end_root, motion.carry_speed)):
        nxt = (target, current[1])
        recorder.segment(current, nxt, segment_steps(current, nxt, speed, motion), PretrainStage.LIFT, motion.ramp)
        current = nxt
        if recorder.blowup:
            return _reject("blowup", info)
    for _ in range(motion.hold_steps):
        recorder.step_to(current[0], current[1], PretrainStage.LIFT)
    if recorder.blowup:
        return _reject("blowup", info)

    # Physics filter on the final state.
    final_obj = recorder.object_pose()
    final_root = hand.root_pose()
    slip = float(np.linalg.norm(np.subtract((final_root.inverse() * final_obj).p, in_hand.p)))
    rise = float(final_obj.p[2] - start_obj.p[2])
    fingers = recorder.fingers_touching()
    info["filter"] = {"rise_m": round(rise, 4), "slip_m": round(slip, 4), "fingers": sorted(fingers)}
    if rise < filters.min_lift or recorder.on_support():
        return _reject("dropped", info)
    if slip > filters.max_slip:
        return _reject("slipped", info)
    if len(fingers) < filters.min_fingers:
        return _reject("few_fingers", info)
    info["stage_steps"] = [approach_steps, grasp_steps, len(recorder.rows) - approach_steps - grasp_steps]
    goal = np.concatenate([goal_pose.p, canonical_quat(goal_pose.q_xyzw)]).astype(np.float32)
    return _accept(recorder, context, info, goal)


def _finish_approach_only(recorder: Recorder, start_obj: Pose, approach_steps: int, context: AttemptContext,
                          info: dict[str, Any], filters: FilterConfig) -> AttemptOutcome:
    final_obj = recorder.object_pose()
    moved = float(np.linalg.norm(np.subtract(final_obj.p, start_obj.p)))
    fingers = recorder.fingers_touching()
    drop = float(start_obj.p[2] - final_obj.p[2])
    info["filter"] = {"moved_m": round(moved, 4), "drop_m": round(drop, 4), "fingers": sorted(fingers)}
    if moved > filters.max_disturbance or drop > 0.5 * filters.max_disturbance:
        return _reject("disturbed", info)
    if len(fingers) < filters.min_fingers:
        return _reject("few_fingers", info)
    info["stage_steps"] = [approach_steps, len(recorder.rows) - approach_steps]
    goal = np.concatenate([start_obj.p, canonical_quat(start_obj.q_xyzw)]).astype(np.float32)
    return _accept(recorder, context, info, goal)


def _accept(recorder: Recorder, context: AttemptContext, info: dict[str, Any],
            goal_pose: np.ndarray) -> AttemptOutcome:
    rows = recorder.rows
    steps = {key: np.stack([row[key] for row in rows]) for key in rows[0]}
    root_pose = steps.pop("root_pose").astype(np.float64)
    joints = steps.pop("joints").astype(np.float64)
    steps["hand_kp"] = hand_keypoints(context.fk, root_pose, joints)
    length = len(rows)
    steps["goal_pose"] = np.tile(goal_pose, (length, 1))
    steps["align"] = np.zeros(length, dtype=bool)
    steps["trigger"] = np.zeros(length, dtype=bool)
    success = np.zeros(length, dtype=bool)
    success[-1] = True
    steps["success"] = success
    steps["joint_position"] = np.zeros(length, dtype=np.float32)
    steps["grasp_type"] = np.full(length, recorder.grasp_type_id, dtype=np.int64)
    stage = steps["stage"]
    info["subgoal_frames"] = [int(np.nonzero(stage > s)[0][0]) if np.any(stage > s) else length - 1
                              for s in sorted(set(stage.tolist()))]
    info["length"] = length
    return AttemptOutcome(True, "", steps, info)
