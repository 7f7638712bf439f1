"""Placement: where a grasp's object rests (resting pose, yaw, spot, pedestal) and where the hand starts and ends.

The object is a free body held only by contact and friction. It starts at rest on a pedestal (a narrow static
cylinder standing on the table) in one of its stable resting poses, rotated about the vertical and placed at a
random spot; the same rigid transform moves the grasp's hand poses, so the hand-object grasp geometry is the
grasp's own (the paper's "random spatial offset to both the object pose and the target hand poses"). The
pedestal carries the object on a patch of its own material around the point under its centre of mass (a torus
on its ring, never its hole; a resting pose on a point or a line is avoided: it rolls at a touch), as wide as
that patch allows up to 2.5 cm, or as narrow as it allows where the hand reaches under the object; it is
raised where the grasp reaches below the object, so the hand stays above the table (:func:`place_grasp`).

The hand starts at a random collision-free pose (10 % of the time a fixed rest pose above the workspace) and
ends at a random pose above the squeeze that keeps its orientation (:func:`sample_start`, :func:`sample_end`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pybullet
import trimesh
from pybullet_utils.bullet_client import BulletClient
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation

from dexcraft_pb import urdf_dir
from dexcraft_pb.pretrain.grasp_object import GraspObject
from dexcraft_pb.pretrain.grasp_record import GraspRecord, HandQpos
from dexcraft_pb.pretrain.motion import canonical_quat
from dexcraft_pb.pretrain.planner import HandCollisionChecker
from dexcraft_pb.pretrain.trajectory_config import SceneConfig, TrajectoryConfig
from dexcraft_pb.robots.base import RobotBody
from dexcraft_pb.robots.joint_orders import SHADOW_JOINT_ORDER
from dexcraft_pb.robots.shadow_floating import couple_targets
from dexcraft_pb.sim.pose import Pose

TABLE_HALF_EXTENTS = (1.0, 1.0, 0.02)
REST_ROOT = Pose((-0.25, 0.0, 0.40), tuple(Rotation.from_matrix(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0],
                                                                          [0.0, 1.0, 0.0]])).as_quat()))


# Pedestal radii tried, m: a pedestal must carry the object where it has material (a torus rests on its
# ring, not on its hole), and a narrow one leaves room for fingers that wrap under the object.
PEDESTAL_RADII: tuple[float, ...] = (0.006, 0.01, 0.015, 0.02, 0.025, 0.035, 0.05)


@dataclass(frozen=True)
class RestingPose:
    """A stable resting pose of an object on a plane.

    Attributes:
        transform: maps the centre-of-mass frame to a frame whose z = 0 plane is the support, with the centre of
            mass above the origin.
        probability: how likely the object comes to rest this way (trimesh's estimate).
        radii: pedestal radii (from :data:`PEDESTAL_RADII`) on which the object rests on a patch of its own
            material around the point under its centre of mass; empty for a point or line contact (a sphere, a
            lying cylinder), where it would roll off at a touch.
    """

    transform: np.ndarray
    probability: float
    radii: tuple[float, ...]


def resting_poses(mesh: trimesh.Trimesh, surface: np.ndarray | None = None) -> list[RestingPose]:
    """Stable poses of a rigid mesh on a plane (trimesh, on its convex hull), most probable first.

    Args:
        mesh: the object in its centre-of-mass frame.
        surface: points of the surface the simulator collides with (default: samples of ``mesh``). A pedestal
            touches the object's own surface, not its hull; and a primitive the simulator models exactly (a
            round cylinder) has no flat facets for a lying object to rest on.
    """
    transforms, probabilities = trimesh.poses.compute_stable_poses(mesh, center_mass=np.zeros(3), sigma=0.0,
                                                                   n_samples=1, threshold=0.0)
    if surface is None:
        surface, _ = trimesh.sample.sample_surface(mesh, 6000, seed=0)
    out = []
    for transform, probability in zip(transforms, probabilities, strict=True):
        transform = np.array(transform, dtype=np.float64)
        transform[:2, 3] -= transform[:2, 3].copy()  # centre of mass above the origin
        points = surface @ transform[:3, :3].T + transform[:3, 3]
        bottom = points[points[:, 2] < points[:, 2].min() + 1e-4, :2]
        radii = []
        for radius in PEDESTAL_RADII:
            patch = bottom[np.linalg.norm(bottom, axis=1) <= radius]
            # Carried: the flat patch the pedestal touches surrounds the centre-of-mass point with a real margin
            # (a lying round cylinder touches along a line: no margin across it, it rolls).
            if _inner_radius(patch) >= max(0.6 * radius, 0.004):
                radii.append(radius)
        out.append(RestingPose(transform, float(probability), tuple(radii)))
    order = np.argsort([-p.probability for p in out], kind="stable")
    return [out[i] for i in order]


def _inner_radius(face: np.ndarray) -> float:
    """Distance from the origin to the boundary of the convex hull of 2-D points (0 if outside/degenerate)."""
    if len(face) < 3:
        return 0.0
    try:
        hull = ConvexHull(face)
    except QhullError:
        return 0.0
    # equations: n . x + d <= 0 inside, n unit; the origin's distance to facet k is -d_k.
    return float(max(0.0, np.min(-hull.equations[:, 2])))


@dataclass(frozen=True)
class Support:
    """The pedestal: a static cylinder from the table (z = 0) up to ``height``, centred at ``xy``."""

    xy: tuple[float, float]
    height: float
    radius: float

    def to_dict(self) -> dict[str, Any]:
        return {"xy": list(self.xy), "height": self.height, "radius": self.radius}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Support:
        return cls((float(data["xy"][0]), float(data["xy"][1])), float(data["height"]), float(data["radius"]))

    def load(self, client: BulletClient) -> int:
        shape = client.createCollisionShape(pybullet.GEOM_CYLINDER, radius=self.radius, height=self.height)
        visual = client.createVisualShape(pybullet.GEOM_CYLINDER, radius=self.radius, length=self.height,
                                          rgbaColor=[0.6, 0.6, 0.6, 1.0])
        body = client.createMultiBody(0.0, shape, visual, [self.xy[0], self.xy[1], 0.5 * self.height])
        client.changeDynamics(body, -1, lateralFriction=1.0, spinningFriction=0.005, frictionAnchor=1)
        return int(body)


def load_table(client: BulletClient) -> int:
    """The static table, its top at z = 0."""
    shape = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=TABLE_HALF_EXTENTS)
    body = client.createMultiBody(0.0, shape, -1, [0.0, 0.0, -TABLE_HALF_EXTENTS[2]])
    client.changeDynamics(body, -1, lateralFriction=0.5)
    return int(body)


@dataclass(frozen=True)
class Placement:
    """A placed grasp: the object's start pose, its pedestal, and the hand key frames moved with it."""

    object_pose: Pose
    support: Support
    keyframes: HandQpos  # (K + 2,): pre-grasp rows, grasp, squeeze (world, after the placement transform)
    resting_index: int


def _pose_matrix(pos: Sequence[float], quat_xyzw: Sequence[float]) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(quat_xyzw).as_matrix()
    out[:3, 3] = pos
    return out


def _transform_hand(hand: HandQpos, transform: np.ndarray) -> HandQpos:
    matrices = transform @ hand.root_matrix()
    quats = Rotation.from_matrix(matrices[:, :3, :3]).as_quat()
    return HandQpos(matrices[:, :3, 3], quats, hand.joints)


def keyframe_root(hand: HandQpos, index: int) -> Pose:
    """The hand-root pose of key frame ``index``."""
    return Pose(tuple(float(v) for v in hand.root_pos[index]),
                tuple(float(v) for v in hand.root_quat_xyzw[index]))


def keyframe_joints(joints: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Joint targets as the hand can hold them: tendon-coupled (J1 = J2) and inside the limits."""
    return np.clip(couple_targets(joints), lower, upper)


def kinematic_hand(client: BulletClient) -> RobotBody:
    """The Shadow hand as a fixed-base body that is posed by resets (collision checks, re-rendering)."""
    return RobotBody(client, urdf_dir() / "shadow_hand.urdf", Pose((0.0, 0.0, 1.0)), True, SHADOW_JOINT_ORDER)


def planning_scene(client: BulletClient) -> tuple[RobotBody, int, HandCollisionChecker]:
    """(kinematic hand, table, hand collision checker) on a planning client, for the placement search."""
    hand_model = kinematic_hand(client)
    table = load_table(client)
    checker = HandCollisionChecker(client, hand_model.body, [], margin=0.005, root_offset=hand_model._base_inertial)
    return hand_model, table, checker


def place_grasp(record: GraspRecord, obj: GraspObject, poses: Sequence[RestingPose], rng: np.random.Generator,
                config: TrajectoryConfig, planning: BulletClient, hand_model: RobotBody,
                checker: HandCollisionChecker, table: int, info: dict[str, Any]) -> Placement | None:
    """Choose a resting pose, yaw, spot and pedestal that keep clear of the hand at the grasp key frames.

    ``poses`` are the object's resting poses (:func:`resting_poses`); ``planning`` holds the
    :func:`planning_scene`. Distinct resting poses are tried, most probable first (drawn without
    replacement). For each, the pedestal
    is made tall enough that the hand, wherever the grasp puts it, stays above the table; then the widest
    pedestal the resting face allows is tried, and the narrowest one if the hand would touch that. The
    squeeze is not checked: its finger targets lie inside the object, where the object stops them first.
    """
    scene = config.scene
    # A pose resting on a face is preferred: on a point or a line (a lying cylinder) the object rolls away
    # from the slightest touch.
    weights = np.array([p.probability * (1.0 if p.radii else 0.02) for p in poses], dtype=np.float64) + 1e-12
    order = rng.choice(len(poses), size=min(scene.support_candidates, len(poses)), replace=False,
                       p=weights / weights.sum())
    record_com = _pose_matrix(record.object_pos, record.object_quat_xyzw) @ obj.com_in_record
    hand = record.keyframes()
    checked = len(hand) - 1  # pre-grasp rows and grasp
    failures: dict[str, int] = {}
    for index in (int(i) for i in order):
        resting = poses[index]
        yaw = np.eye(4)
        yaw[:3, :3] = Rotation.from_euler("z", rng.uniform(-math.pi, math.pi)).as_matrix()
        xy = rng.uniform(scene.object_low, scene.object_high)
        rest_frame = yaw @ resting.transform  # object bottom on z = 0, centre of mass above the origin
        moved = _transform_hand(hand, rest_frame @ np.linalg.inv(record_com))
        lowest = _lowest_point(planning, hand_model, moved, checked)
        height = max(float(rng.uniform(*scene.support_height)), scene.table_clearance - lowest)
        if height > scene.max_support_height:
            failures["table"] = failures.get("table", 0) + 1
            continue
        shift = np.eye(4)
        shift[:3, 3] = (xy[0], xy[1], height)
        com_world = shift @ rest_frame
        moved = _transform_hand(hand, com_world @ np.linalg.inv(record_com))
        if not all(np.all(moved.root_pos[k] >= config.planner.low) and np.all(moved.root_pos[k] <= config.planner.high)
                   for k in range(len(moved))):
            failures["bounds"] = failures.get("bounds", 0) + 1
            continue
        # The widest carrying pedestal up to the preferred size, then the narrowest (room for the fingers). On a
        # point or a line contact: the preferred size, the best chance to stay put.
        narrowest = min(resting.radii, default=scene.pedestal_radius)
        fits = [r for r in resting.radii if r <= scene.pedestal_radius] or [narrowest]
        for radius in dict.fromkeys((max(fits), narrowest)):
            support = Support((float(xy[0]), float(xy[1])), height, radius)
            pedestal = support.load(planning)
            clear = True
            for k in range(checked):
                hand_model.reset_joints(keyframe_joints(moved.joints[k], hand_model.lower, hand_model.upper))
                if checker.clearance(keyframe_root(moved, k), [pedestal, table]) < scene.support_clearance:
                    clear = False
                    break
            planning.removeBody(pedestal)
            if clear:
                quat = canonical_quat(Rotation.from_matrix(com_world[:3, :3]).as_quat())
                object_pose = Pose(tuple(float(v) for v in com_world[:3, 3]), tuple(float(v) for v in quat))
                if failures:
                    info["placement_retries"] = failures
                return Placement(object_pose, support, moved, index)
        failures["pedestal"] = failures.get("pedestal", 0) + 1
    info["placement_retries"] = failures
    return None


def _lowest_point(client: BulletClient, hand_model: RobotBody, hand: HandQpos, count: int) -> float:
    """Lowest z of the hand's collision shapes over its first ``count`` key frames (world frame of ``hand``)."""
    lowest = np.inf
    for k in range(count):
        hand_model.reset_joints(keyframe_joints(hand.joints[k], hand_model.lower, hand_model.upper))
        base = keyframe_root(hand, k) * hand_model._base_inertial
        client.resetBasePositionAndOrientation(hand_model.body, base.p, base.q_xyzw)
        for link in range(client.getNumJoints(hand_model.body)):
            lowest = min(lowest, float(client.getAABB(hand_model.body, link)[0][2]))
    return lowest


def sample_start(rng: np.random.Generator, scene: SceneConfig, checker: HandCollisionChecker) -> Pose | None:
    """A collision-free start root pose (sometimes the rest pose), or None when ``start_tries`` all collide."""
    if rng.random() < scene.rest_probability and checker(REST_ROOT):
        return REST_ROOT
    for _ in range(scene.start_tries):
        pos = rng.uniform(scene.start_low, scene.start_high)
        quat = Rotation.random(random_state=rng).as_quat()
        pose = Pose(tuple(float(v) for v in pos), tuple(float(v) for v in quat))
        if checker(pose):
            return pose
    return None


def sample_end(rng: np.random.Generator, scene: SceneConfig, squeeze: Pose) -> Pose:
    """The final root pose: a random spot at least ``min_end_rise`` above the squeeze, its orientation kept."""
    pos = rng.uniform(scene.end_low, scene.end_high)
    pos[2] = max(pos[2], squeeze.p[2] + scene.min_end_rise)
    return Pose(tuple(float(v) for v in pos), squeeze.q_xyzw)
