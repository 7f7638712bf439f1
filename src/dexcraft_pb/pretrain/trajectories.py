"""G2D-Pretrain trajectories: one static grasp becomes one simulated, recorded trajectory (appendix C.3).

Key frames, in the order the floating Shadow hand visits them:

1. a random start pose, fingers open (10 % of the time a fixed rest pose above the workspace);
2. the open hand at the first (farthest) pre-grasp root pose;
3. the pre-grasp rows (root and fingers), then the grasp, then the squeeze;
4. a short straight lift, then a translated final pose that keeps the squeeze orientation and fingers.

Motion 1 → 2 is planned with OMPL RRTConnect over the root pose (:mod:`dexcraft_pb.pretrain.planner`),
collision-checked against the object and its support; later motions are interpolated, positions linearly
and orientations by slerp, every motion (the approach included) on one time profile with cosine ramps and zero
velocity at both ends, so the palm and the fingers move smoothly.
Every control step sends one 28-D delta action to :class:`~dexcraft_pb.robots.shadow_floating.ShadowFloating`
at 20 Hz; the recorded action is exactly what was sent.

Scene: the object is a free body held only by contact and friction. It starts at rest on a pedestal (a
narrow static cylinder standing on the table) in one of its stable resting poses, rotated about the vertical
and placed at a random spot; the same rigid transform moves the grasp's hand poses, so the hand-object grasp
geometry is the grasp's own (the paper's "random spatial offset to both the object pose and the target hand
poses"). The pedestal carries the object on a patch of its own material around the point under its centre of
mass (a torus on its ring, never its hole; a resting pose on a point or a line is avoided: it rolls at a
touch), as wide as that patch allows up to 2.5 cm, or as narrow as it allows where the hand reaches under the
object; it is raised where the grasp reaches below the object, so the hand stays above the table.

Physics filter: a trajectory is kept only if, after its last action, the object is lifted (off its support
and at least ``FilterConfig.min_lift`` above its start), has stayed with the hand (moved less than
``FilterConfig.max_slip`` in the palm frame since the squeeze) and at least ``FilterConfig.min_fingers``
fingers touch it. With ``approach_only`` the trajectory ends at the grasp and the filter asks for finger
contact and an object not knocked away instead. Each rejection carries one reason (:data:`REJECTION_REASONS`).

Stored per step (canonical Shadow space, float32 unless noted; DESIGN §6):

- ``action`` (28): palm (TCP) delta — translation, m, and roll/pitch/yaw, rad, about world axes — then 22
  joint-target deltas, Dexonomy order.
- ``qpos`` (28): palm position (3, m) + palm rotation vector (3, rad), world frame, then the 22 measured
  joint angles. The first six play the role of the LEAP robot's six arm joints: a LEAP state embedded with
  ``robots.adapter.leap_to_shadow`` puts its arm joints there and zeros in the unused Shadow slots, which is
  the paper's zero padding.
- ``qvel`` (28): palm linear (m/s) and angular (rad/s) velocity, world frame, then the 22 joint velocities.
- ``prev_target`` (28): the commanded palm target (position + rotation vector) and the 22 joint targets in
  force when the observation was taken.
- ``eef_pose`` (7): palm position + quaternion xyzw (w >= 0). ``tool_pose`` (7): the object's centre-of-mass
  frame, same layout. ``goal_pose`` (7): where the object would end if it stayed in the hand.
- ``hand_kp`` (16, 3): the 16 Shadow keypoints (link origins, world), by batched FK of the measured state.
- ``goal_hand_kp`` (16, 3): ``hand_kp`` at the end frame of the step's stage (added by the demo writer).
- ``stage`` (int64): 0 approach (ends when the open hand is at the pre-grasp), 1 grasp (ends after the
  squeeze), 2 post-grasp (ends at the last frame). The sub-goal frames are therefore the pre-grasp, squeeze
  and end frames.
- ``grasp`` (bool, >= 2 fingers touching the object), ``align``/``trigger`` (always False: no tool to
  operate), ``success`` (True on the last frame), ``joint_position`` (0: a rigid object), ``grasp_type``
  (int64, taxonomy id).

Point clouds are not stored by default: they are regenerated at load time by re-rendering the recorded
scene (:class:`SceneRenderer`); see :mod:`dexcraft_pb.pretrain.generator` for the measurement behind that.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pybullet
import trimesh
from pybullet_utils.bullet_client import BulletClient
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation, Slerp

from dexcraft_pb import urdf_dir
from dexcraft_pb.io import write_atomic
from dexcraft_pb.pretrain.dexonomy import GraspRecord, HandQpos
from dexcraft_pb.pretrain.objects import PRIMITIVE_KINDS, ProceduralObject
from dexcraft_pb.pretrain.planner import HandCollisionChecker, PlannerConfig, SE3Planner, path_length
from dexcraft_pb.robots.base import RobotBody
from dexcraft_pb.robots.joint_orders import SHADOW_JOINT_ORDER, SHADOW_KEYPOINT_LINKS
from dexcraft_pb.robots.keypoints import KeypointFK, shadow_keypoints, to_world
from dexcraft_pb.robots.shadow_floating import ROOT_TO_PALM, ShadowFloating, couple_targets
from dexcraft_pb.sim.cameras import DEFAULT_CAMERAS, PointCloudConfig, capture_pointcloud
from dexcraft_pb.sim.client import make_client
from dexcraft_pb.sim.pose import Pose

STAGE_APPROACH, STAGE_GRASP, STAGE_POST = 0, 1, 2
N_JOINTS = len(SHADOW_JOINT_ORDER)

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

# Links that count as a finger touching the object (the little finger's metacarpal belongs to the palm).
FINGER_LINKS: Mapping[str, tuple[str, ...]] = {
    "ff": ("ffknuckle", "ffproximal", "ffmiddle", "ffdistal", "fftip"),
    "mf": ("mfknuckle", "mfproximal", "mfmiddle", "mfdistal", "mftip"),
    "rf": ("rfknuckle", "rfproximal", "rfmiddle", "rfdistal", "rftip"),
    "lf": ("lfknuckle", "lfproximal", "lfmiddle", "lfdistal", "lftip"),
    "th": ("thbase", "thproximal", "thhub", "thmiddle", "thdistal", "thtip"),
}

TABLE_HALF_EXTENTS = (1.0, 1.0, 0.02)
REST_ROOT = Pose((-0.25, 0.0, 0.40), tuple(Rotation.from_matrix(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0],
                                                                          [0.0, 1.0, 0.0]])).as_quat()))


# --------------------------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class MotionConfig:
    """Speeds and durations, per 20 Hz control step.

    Every interpolated motion follows the same time profile: a cosine ramp up over ``ramp`` of its steps, a
    constant cruise, a cosine ramp down (zero velocity at both ends). Speeds are the cruise (peak) values;
    they stay below the action bounds (0.1 m, 0.1 rad per step), so no action is ever clipped.

    Attributes:
        approach_speed: palm translation per step on the planned approach, m.
        turn_speed: rotation per step, rad.
        finger_speed: joint-target change per step, rad.
        grasp_speed: palm translation per step between the pre-grasp rows and the grasp, m.
        lift_speed: palm translation per step of the first, straight lift, m (gentle: the grip has just
            closed and a hard pull-up shakes the object out of it).
        carry_speed: palm translation per step while carrying the object to the final pose, m.
        ramp: fraction of a motion's steps spent speeding up (and again slowing down).
        min_segment_steps: fewest steps of a motion that moves at all (one that moves nothing is skipped).
        lift_height: the straight lift before the translation, m.
        settle_steps: unrecorded steps at the start (the object comes to rest on its pedestal).
        grip_steps: steps holding the squeeze before the lift (the finger motors catch up with their targets).
        hold_steps: steps holding still at the end of the trajectory.
    """

    approach_speed: float = 0.04
    turn_speed: float = 0.095
    finger_speed: float = 0.095
    grasp_speed: float = 0.015
    lift_speed: float = 0.01
    carry_speed: float = 0.03
    ramp: float = 0.2
    min_segment_steps: int = 4
    lift_height: float = 0.06
    settle_steps: int = 8
    grip_steps: int = 3
    hold_steps: int = 3


@dataclass(frozen=True)
class SceneConfig:
    """Random scene layout (world frame, metres; the table top is z = 0).

    Attributes:
        object_low, object_high: range of the object's xy position.
        support_height: range of the pedestal height (the object's resting height); raised where the grasp
            reaches below the object, up to ``max_support_height``, so the hand keeps ``table_clearance``
            above the table.
        pedestal_radius: the preferred (largest) pedestal radius, m; see :data:`PEDESTAL_RADII`.
        support_candidates: distinct resting poses tried before the grasp is rejected for support collision.
        support_clearance: clearance between the hand at the grasp key frames and the support, m.
        start_low, start_high: range of the random start root position (the paper repo's ranges).
        rest_probability: chance that the start is the fixed rest pose instead.
        start_tries: random start poses tried before giving up.
        end_low, end_high: range of the final root position; its height is at least ``min_end_rise`` above
            the squeeze.
        min_end_rise: m.
    """

    object_low: tuple[float, float] = (-0.35, -0.20)
    object_high: tuple[float, float] = (-0.05, 0.20)
    support_height: tuple[float, float] = (0.08, 0.18)
    max_support_height: float = 0.30
    table_clearance: float = 0.01
    pedestal_radius: float = 0.025
    support_candidates: int = 8
    support_clearance: float = 0.002
    start_low: tuple[float, float, float] = (-0.6, -0.35, 0.10)
    start_high: tuple[float, float, float] = (0.2, 0.35, 0.30)
    rest_probability: float = 0.1
    start_tries: int = 30
    end_low: tuple[float, float, float] = (-0.6, -0.35, 0.30)
    end_high: tuple[float, float, float] = (0.2, 0.35, 0.50)
    min_end_rise: float = 0.10


@dataclass(frozen=True)
class FilterConfig:
    """Attributes:
    min_lift: the object's final height above its start, m.
    max_slip: the object's displacement in the palm frame between the squeeze and the end, m.
    min_fingers: fingers touching the object at the end.
    max_disturbance: approach-only: how far the object may have moved by the end, m (closing fingers pull
        it a few centimetres into the hand; a knocked-off object moves much further or drops).
    contact_distance: a contact point counts when its distance is at most this, m.
    """

    min_lift: float = 0.05
    max_slip: float = 0.03
    min_fingers: int = 2
    max_disturbance: float = 0.08
    contact_distance: float = 0.001


@dataclass(frozen=True)
class TrajectoryConfig:
    """Everything that decides a trajectory besides its grasp and its seed."""

    motion: MotionConfig = field(default_factory=MotionConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    planner: PlannerConfig = field(default_factory=lambda: PlannerConfig(resolution=0.003))
    approach_only: bool = False
    store_pointcloud: bool = False  # render and keep float16 clouds per step (see generator for sizes)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrajectoryConfig:
        def tupled(values: Mapping[str, Any]) -> dict[str, Any]:
            return {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}

        return cls(MotionConfig(**tupled(data["motion"])), SceneConfig(**tupled(data["scene"])),
                   FilterConfig(**tupled(data["filter"])), PlannerConfig(**tupled(data["planner"])),
                   bool(data["approach_only"]), bool(data.get("store_pointcloud", False)))


# --------------------------------------------------------------------------------------------- objects


def _canonical_quat(quat: Sequence[float]) -> np.ndarray:
    """Quaternion xyzw with w >= 0 (q and -q are the same rotation; one sign keeps stored data continuous)."""
    q = np.asarray(quat, dtype=np.float64)
    return -q if q[3] < 0 else q


def _pose_matrix(pos: Sequence[float], quat_xyzw: Sequence[float]) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_quat(quat_xyzw).as_matrix()
    out[:3, 3] = pos
    return out


@dataclass(frozen=True, eq=False)
class GraspObject:
    """The object a grasp holds, in its centre-of-mass frame.

    Attributes:
        spec: JSON-ready description from which :meth:`from_spec` rebuilds it (procedural parameters, or a
            mesh file relative to the dataset folder).
        mesh: watertight or convex mesh in the centre-of-mass frame, metres.
        mass: kg.
        com_in_record: the centre-of-mass frame in the frame the grasp record gives the object pose of.
        procedural: the procedural object, when it is one (loaded with exact primitive shapes).
        mesh_file: absolute path of the centred mesh, when it is a mesh object.
    """

    spec: Mapping[str, Any]
    mesh: trimesh.Trimesh
    mass: float
    com_in_record: np.ndarray
    procedural: ProceduralObject | None = None
    mesh_file: Path | None = None

    @property
    def key(self) -> str:
        return json.dumps(self.spec, sort_keys=True)

    @classmethod
    def from_procedural(cls, obj: ProceduralObject) -> GraspObject:
        spec = {"type": "procedural", **obj.to_dict()}
        return cls(spec, obj.mesh(), obj.mass, np.eye(4), procedural=obj)

    @classmethod
    def from_mesh(cls, mesh_path: str | Path, scale: Sequence[float], mass: float,
                  cache_dir: str | Path) -> GraspObject:
        """A scaled mesh file, re-centred on its centre of mass and written (named by content) into ``cache_dir``.

        The spec names the file as ``objects/<name>``: the generator copies it into the dataset folder with
        the first trajectory that uses it, so a dataset is self-contained (clouds are re-rendered from it).
        """
        loaded = trimesh.load(str(mesh_path), force="mesh", process=True)
        loaded.apply_scale(np.asarray(scale, dtype=np.float64))
        # A closed mesh has a volume centroid; an open one (scanned objects) falls back to its hull's.
        com = loaded.center_mass if loaded.is_watertight else loaded.convex_hull.center_mass
        centred = loaded.copy()
        centred.apply_translation(-np.asarray(com))
        text = trimesh.exchange.obj.export_obj(centred, include_normals=False, digits=7)
        digest = hashlib.sha256(text.encode()).hexdigest()[:20]
        name = f"objects/{digest}.obj"
        target = Path(cache_dir) / f"{digest}.obj"
        if not target.exists():  # same name, same content: another worker's copy is as good
            write_atomic(target, text)
        offset = np.eye(4)
        offset[:3, 3] = com
        spec = {"type": "mesh", "file": name, "mass": float(mass)}
        return cls(spec, centred, float(mass), offset, mesh_file=target.resolve())

    @classmethod
    def from_spec(cls, spec: Mapping[str, Any], root: str | Path) -> GraspObject:
        """Rebuild from :attr:`spec`; mesh files are looked up relative to the dataset folder ``root``."""
        if spec.get("type") == "procedural":
            obj = ProceduralObject(spec["kind"], dict(spec["params"]), float(spec["scale"]), float(spec["mass"]))
            return cls.from_procedural(obj)
        if spec.get("type") == "mesh":
            path = (Path(root) / spec["file"]).resolve()
            mesh = trimesh.load(str(path), force="mesh", process=False)
            return cls(dict(spec), mesh, float(spec["mass"]), np.eye(4), mesh_file=path)
        raise ValueError(f"unknown object spec type {spec.get('type')!r}")

    def collision_surface(self, n: int = 6000) -> np.ndarray:
        """(n, 3) points of the surface PyBullet collides with: the ideal shape for the primitives it models
        exactly (box, cylinder, sphere, capsule), the mesh otherwise (convex meshes are flat-faceted there too)."""
        if self.procedural is not None and self.procedural.kind in PRIMITIVE_KINDS:
            points, _ = self.procedural.sample_surface(n, np.random.default_rng(0))
            return points
        points, _ = trimesh.sample.sample_surface(self.mesh, n, seed=0)
        return np.asarray(points)

    def load(self, client: BulletClient, pose: Pose, fixed: bool = False) -> int:
        """A PyBullet body whose base frame is the centre-of-mass frame, placed at ``pose``."""
        if self.procedural is not None:
            return self.procedural.load_pybullet(client, pose.p, pose.q_xyzw, fixed_base=fixed)
        assert self.mesh_file is not None
        collision = client.createCollisionShape(pybullet.GEOM_MESH, fileName=str(self.mesh_file))
        visual = client.createVisualShape(pybullet.GEOM_MESH, fileName=str(self.mesh_file),
                                          rgbaColor=[0.8, 0.45, 0.2, 1.0])
        body = client.createMultiBody(0.0 if fixed else self.mass, collision, visual, pose.p, pose.q_xyzw)
        client.changeDynamics(body, -1, lateralFriction=1.0, spinningFriction=0.005, frictionAnchor=1)
        return int(body)


def object_for_record(record: GraspRecord, cache_dir: str | Path) -> GraspObject | None:
    """The mesh object of a Dexonomy grasp, or None when the record names no mesh file that exists."""
    path = record.object_mesh_path
    if path is None or not Path(path).is_file():
        return None
    return GraspObject.from_mesh(path, record.object_scale, record.object_mass, cache_dir)


# --------------------------------------------------------------------------------------------- placement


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


def _transform_hand(hand: HandQpos, transform: np.ndarray) -> HandQpos:
    matrices = transform @ hand.root_matrix()
    quats = Rotation.from_matrix(matrices[:, :3, :3]).as_quat()
    return HandQpos(matrices[:, :3, 3], quats, hand.joints)


def _root_pose(hand: HandQpos, index: int) -> Pose:
    return Pose(tuple(float(v) for v in hand.root_pos[index]),
                tuple(float(v) for v in hand.root_quat_xyzw[index]))


def _keyframe_joints(joints: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Joint targets as the hand can hold them: tendon-coupled (J1 = J2) and inside the limits."""
    return np.clip(couple_targets(joints), lower, upper)


# --------------------------------------------------------------------------------------------- the attempt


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
    (:func:`_place`: resting poses drawn by probability, the widest and the narrowest pedestal) on one planning
    client kept for the probe's lifetime: a few milliseconds per grasp, against seconds of synthesis and
    simulation. Given the seed of the attempt that would run the grasp, its answer is that attempt's placement
    (``_place`` is the first user of the attempt's generator).
    """

    def __init__(self, config: TrajectoryConfig, context: AttemptContext) -> None:
        self.config = config
        self.context = context
        self.client = make_client()
        self.hand_model = RobotBody(self.client, urdf_dir() / "shadow_hand.urdf", Pose((0.0, 0.0, 1.0)), True,
                                    SHADOW_JOINT_ORDER)
        self.table = load_table(self.client)
        self.checker = HandCollisionChecker(self.client, self.hand_model.body, [], margin=0.005,
                                            root_offset=self.hand_model._base_inertial)

    def __call__(self, record: GraspRecord, obj: GraspObject, seed: int) -> bool:
        placement = _place(record, obj, np.random.default_rng(seed), self.config, self.context, self.client,
                           self.hand_model, self.checker, self.table, {})
        return placement is not None

    def close(self) -> None:
        self.client.disconnect()


def _run(record: GraspRecord, obj: GraspObject, seed: int, config: TrajectoryConfig, context: AttemptContext,
         planning: BulletClient, info: dict[str, Any]) -> AttemptOutcome:
    rng = np.random.default_rng(seed)
    scene = config.scene
    hand_model = RobotBody(planning, urdf_dir() / "shadow_hand.urdf", Pose((0.0, 0.0, 1.0)), True,
                           SHADOW_JOINT_ORDER)
    lower, upper = hand_model.lower, hand_model.upper
    table = load_table(planning)
    checker = HandCollisionChecker(planning, hand_model.body, [], margin=0.005,
                                   root_offset=hand_model._base_inertial)

    placement = _place(record, obj, rng, config, context, planning, hand_model, checker, table, info)
    if placement is None:
        return _reject("support_collision", info)
    info["support"] = placement.support.to_dict()
    keyframes = placement.keyframes
    pedestal = placement.support.load(planning)
    obj_static = obj.load(planning, placement.object_pose, fixed=True)

    # Approach planning against everything, the fingers open; where straight open fingers would touch the
    # object at the pre-grasp pose, the hand approaches already shaped as the first pre-grasp row instead.
    checker.obstacles = (obj_static, pedestal, table)
    open_pregrasp = _root_pose(keyframes, 0)
    approach_joints = np.zeros(N_JOINTS)
    hand_model.reset_joints(approach_joints)
    if not checker(open_pregrasp):
        approach_joints = _keyframe_joints(keyframes.joints[0], lower, upper)
        hand_model.reset_joints(approach_joints)
        if not checker(open_pregrasp):
            return _reject("pregrasp_collision", info)
        info["approach_fingers"] = "pregrasp"
    start = _sample_start(rng, scene, checker)
    if start is None:
        return _reject("no_free_start", info)
    plan = SE3Planner(checker, config.planner).plan(start, open_pregrasp, seed=int(rng.integers(1, 2**31 - 1)))
    info["plan"] = {"status": plan.status, "checks": plan.checks}
    if plan.path is None:
        return _reject("plan_failed", info)

    squeeze_root = _root_pose(keyframes, len(keyframes) - 1)
    end_root = _sample_end(rng, scene, squeeze_root)
    sim = make_client()
    try:
        return _execute(record, obj, config, context, sim, placement, plan.path, approach_joints, end_root, lower,
                        upper, info)
    finally:
        sim.disconnect()


def _place(record: GraspRecord, obj: GraspObject, rng: np.random.Generator, config: TrajectoryConfig,
           context: AttemptContext, planning: BulletClient, hand_model: RobotBody,
           checker: HandCollisionChecker, table: int, info: dict[str, Any]) -> Placement | None:
    """Choose a resting pose, yaw, spot and pedestal that keep clear of the hand at the grasp key frames.

    Distinct resting poses are tried, most probable first (drawn without replacement). For each, the pedestal
    is made tall enough that the hand, wherever the grasp puts it, stays above the table; then the widest
    pedestal the resting face allows is tried, and the narrowest one if the hand would touch that. The
    squeeze is not checked: its finger targets lie inside the object, where the object stops them first.
    """
    scene = config.scene
    poses = context.resting_poses(obj)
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
                hand_model.reset_joints(_keyframe_joints(moved.joints[k], hand_model.lower, hand_model.upper))
                if checker.clearance(_root_pose(moved, k), [pedestal, table]) < scene.support_clearance:
                    clear = False
                    break
            planning.removeBody(pedestal)
            if clear:
                quat = _canonical_quat(Rotation.from_matrix(com_world[:3, :3]).as_quat())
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
        hand_model.reset_joints(_keyframe_joints(hand.joints[k], hand_model.lower, hand_model.upper))
        base = _root_pose(hand, k) * hand_model._base_inertial
        client.resetBasePositionAndOrientation(hand_model.body, base.p, base.q_xyzw)
        for link in range(client.getNumJoints(hand_model.body)):
            lowest = min(lowest, float(client.getAABB(hand_model.body, link)[0][2]))
    return lowest


def _sample_start(rng: np.random.Generator, scene: SceneConfig, checker: HandCollisionChecker) -> Pose | None:
    if rng.random() < scene.rest_probability and checker(REST_ROOT):
        return REST_ROOT
    for _ in range(scene.start_tries):
        pos = rng.uniform(scene.start_low, scene.start_high)
        quat = Rotation.random(random_state=rng).as_quat()
        pose = Pose(tuple(float(v) for v in pos), tuple(float(v) for v in quat))
        if checker(pose):
            return pose
    return None


def _sample_end(rng: np.random.Generator, scene: SceneConfig, squeeze: Pose) -> Pose:
    pos = rng.uniform(scene.end_low, scene.end_high)
    pos[2] = max(pos[2], squeeze.p[2] + scene.min_end_rise)
    return Pose(tuple(float(v) for v in pos), squeeze.q_xyzw)


# --------------------------------------------------------------------------------------------- execution


def _profile(n: int, ramp: float) -> np.ndarray:
    """(n,) progress after each of n steps, ending at 1: cosine ramps of ``ramp`` x n steps, cruise between."""
    u = (np.arange(n, dtype=np.float64) + 0.5) / n
    speed = np.ones(n)
    if ramp > 0:
        rising, falling = u < ramp, u > 1.0 - ramp
        speed[rising] = 0.5 - 0.5 * np.cos(np.pi * u[rising] / ramp)
        speed[falling] = 0.5 - 0.5 * np.cos(np.pi * (1.0 - u[falling]) / ramp)
    progress = np.cumsum(speed)
    return progress / progress[-1]


def _steps_for(effort: float, motion: MotionConfig) -> int:
    """Steps for a motion whose largest ratio of distance to cruise speed is ``effort``; 0 if it is still."""
    if effort <= 1e-9:
        return 0
    # A profile of n steps covers at most (1 - ramp) x n cruise steps of distance.
    return max(motion.min_segment_steps, math.ceil(effort / (1.0 - motion.ramp)))


def _distance(a: Pose, b: Pose) -> float:
    return float(np.linalg.norm(np.subtract(a.p, b.p)))


def _rotation_angle(a: Pose, b: Pose) -> float:
    return float(np.linalg.norm((Rotation.from_quat(b.q_xyzw) * Rotation.from_quat(a.q_xyzw).inv()).as_rotvec()))


def _interp_pose(a: Pose, b: Pose, s: float) -> Pose:
    pos = (1.0 - s) * np.asarray(a.p) + s * np.asarray(b.p)
    quat = Slerp([0.0, 1.0], Rotation.from_quat([a.q_xyzw, b.q_xyzw]))([s]).as_quat()[0]
    return Pose(tuple(float(v) for v in pos), tuple(float(v) for v in quat))


class _Recorder:
    """Runs the hand toward targets one control step at a time and records (observation, action) pairs."""

    def __init__(self, client: BulletClient, hand: ShadowFloating, body: int, supports: Sequence[int],
                 filters: FilterConfig, grasp_type_id: int, store_pointcloud: bool) -> None:
        self.client, self.hand, self.body, self.supports = client, hand, body, tuple(supports)
        self.filters = filters
        self.grasp_type_id = grasp_type_id
        self.store_pointcloud = store_pointcloud
        self.rows: list[dict[str, np.ndarray]] = []
        self.blowup = False
        self._by_index = {index: name for name, index in hand.link_index.items()}
        self._hand_links = list(range(client.getNumJoints(hand.body)))

    # ---- signals

    def fingers_touching(self) -> set[str]:
        names = {self._by_index[pt[3]] for pt in self.client.getContactPoints(bodyA=self.hand.body, bodyB=self.body)
                 if pt[8] <= self.filters.contact_distance}
        return {finger for finger, links in FINGER_LINKS.items() if names & set(links)}

    def on_support(self) -> bool:
        return any(self.client.getContactPoints(bodyA=self.body, bodyB=s) for s in self.supports)

    def object_pose(self) -> Pose:
        pos, quat = self.client.getBasePositionAndOrientation(self.body)
        return Pose(tuple(pos), tuple(quat))

    # ---- stepping

    def observe(self, stage: int) -> dict[str, np.ndarray]:
        hand, client = self.hand, self.client
        palm_id = hand.link_id(hand.tcp_link)
        state = client.getLinkState(hand.body, palm_id, computeLinkVelocity=1, computeForwardKinematics=1)
        palm_pos, palm_quat = np.asarray(state[4]), _canonical_quat(state[5])
        joints, velocities = hand.joint_positions(), hand.joint_velocities()
        target = Pose.from_matrix(hand.root_target) * ROOT_TO_PALM
        root = hand.root_pose()
        obj = self.object_pose()
        row = {
            "qpos": np.concatenate([palm_pos, Rotation.from_quat(palm_quat).as_rotvec(), joints]),
            "qvel": np.concatenate([state[6], state[7], velocities]),
            "prev_target": np.concatenate([target.p, Rotation.from_quat(target.q_xyzw).as_rotvec(),
                                           hand.prev_target]),
            "eef_pose": np.concatenate([palm_pos, palm_quat]),
            "tool_pose": np.concatenate([obj.p, _canonical_quat(obj.q_xyzw)]),
            "root_pose": np.concatenate([root.p, root.q_xyzw]),
            "joints": joints,
        }
        row = {key: value.astype(np.float32) for key, value in row.items()}
        row["stage"] = np.asarray(stage, dtype=np.int64)
        row["grasp"] = np.asarray(len(self.fingers_touching()) >= self.filters.min_fingers)
        if self.store_pointcloud:
            points, labels = capture_pointcloud(client, DEFAULT_CAMERAS, [self.body], hand.body,
                                                [*self._hand_links, -1], PointCloudConfig())
            row["pointcloud"], row["point_labels"] = points, labels
        return row

    def step_to(self, root: Pose, joints: np.ndarray, stage: int) -> None:
        """One control step whose targets are ``root`` and ``joints``; records what was observed and sent."""
        hand = self.hand
        row = self.observe(stage)
        palm_now = Pose.from_matrix(hand.root_target) * ROOT_TO_PALM
        palm_goal = root * ROOT_TO_PALM
        action = np.zeros(6 + N_JOINTS)
        action[:3] = np.subtract(palm_goal.p, palm_now.p)
        action[3:6] = Rotation.from_matrix(palm_goal.matrix()[:3, :3] @ palm_now.matrix()[:3, :3].T).as_euler("xyz")
        action[6:] = joints - hand.prev_target
        # What the robot executes: float32 values inside its per-step bounds.
        action = np.clip(action.astype(np.float32), -hand.bounds, hand.bounds).astype(np.float32)
        row["action"] = action
        self.rows.append(row)
        hand.step(action.astype(np.float64))
        lin, ang = self.client.getBaseVelocity(self.body)
        if not (np.all(np.isfinite(lin)) and np.linalg.norm(lin) < 5.0 and np.linalg.norm(ang) < 100.0):
            self.blowup = True

    def segment(self, a: tuple[Pose, np.ndarray], b: tuple[Pose, np.ndarray], n: int, stage: int,
                ramp: float) -> None:
        if n == 0:
            return
        for s in _profile(n, ramp):
            self.step_to(_interp_pose(a[0], b[0], float(s)), a[1] + s * (b[1] - a[1]), stage)
            if self.blowup:
                return


def _segment_steps(a: tuple[Pose, np.ndarray], b: tuple[Pose, np.ndarray], speed: float,
                   motion: MotionConfig) -> int:
    effort = max(_distance(a[0], b[0]) / speed, _rotation_angle(a[0], b[0]) / motion.turn_speed,
                 float(np.max(np.abs(b[1] - a[1]))) / motion.finger_speed)
    return _steps_for(effort, motion)


def _path_waypoints(path: Sequence[Pose], motion: MotionConfig) -> list[Pose]:
    """Root targets along a planned path, one per control step, one speed profile over the whole path."""
    costs = [max(_distance(a, b) / motion.approach_speed, _rotation_angle(a, b) / motion.turn_speed)
             for a, b in itertools.pairwise(path)]
    total = float(sum(costs))
    n = _steps_for(total, motion)
    bounds = np.concatenate([[0.0], np.cumsum(costs)])
    out = []
    for s in _profile(n, motion.ramp) if n else []:
        u = s * total
        k = int(min(np.searchsorted(bounds, u, side="right") - 1, len(costs) - 1))
        local = 0.0 if costs[k] <= 0 else (u - bounds[k]) / costs[k]
        out.append(_interp_pose(path[k], path[k + 1], float(np.clip(local, 0.0, 1.0))))
    return out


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
    recorder = _Recorder(sim, hand, body, [pedestal], filters, record.grasp_type_id, config.store_pointcloud)
    for _ in range(motion.settle_steps):
        hand.step(np.zeros(6 + N_JOINTS))
    start_obj = recorder.object_pose()
    drift = float(np.linalg.norm(np.subtract(start_obj.p, placement.object_pose.p)))
    if drift > 0.005 or _rotation_angle(start_obj, placement.object_pose) > math.radians(3.0):
        return _reject("support_unstable", info)

    # Stage 0: the planned approach, the fingers held.
    for root in _path_waypoints(path, motion):
        recorder.step_to(root, approach_joints, STAGE_APPROACH)
    approach_steps = len(recorder.rows)
    trans, turn = path_length(path)
    info["approach"] = {"steps": approach_steps, "length_m": round(trans, 4), "turn_rad": round(turn, 4),
                        "object_moved_m": round(_distance(recorder.object_pose(), start_obj), 4)}

    # Stage 1: fingers to the first pre-grasp, through the pre-grasp rows, to the grasp and the squeeze.
    frames = [(_root_pose(keyframes, k), _keyframe_joints(keyframes.joints[k], lower, upper))
              for k in range(len(keyframes))]
    current = (path[-1], approach_joints)
    for k, frame in enumerate(frames):
        if config.approach_only and k == len(frames) - 1:
            break  # approach-only trajectories end at the grasp
        recorder.segment(current, frame, _segment_steps(current, frame, motion.grasp_speed, motion), STAGE_GRASP,
                         motion.ramp)
        current = frame
        if recorder.blowup:
            return _reject("blowup", info)
    if config.approach_only:
        for _ in range(motion.hold_steps):
            recorder.step_to(current[0], current[1], STAGE_GRASP)
        return _finish_approach_only(recorder, start_obj, approach_steps, context, info, filters)

    for _ in range(motion.grip_steps):
        recorder.step_to(current[0], current[1], STAGE_GRASP)
    # The object in the palm frame after the squeeze: the reference for slip and for the goal pose.
    obj_after_squeeze = recorder.object_pose()
    root_after_squeeze = hand.root_pose()
    info["squeeze"] = {"object_moved_m": round(_distance(obj_after_squeeze, start_obj), 4),
                       "fingers": sorted(recorder.fingers_touching())}
    in_hand = root_after_squeeze.inverse() * obj_after_squeeze
    goal_pose = end_root * in_hand
    grasp_steps = len(recorder.rows) - approach_steps

    # Stage 2: straight lift, translation to the final pose, hold.
    lift = Pose((current[0].p[0], current[0].p[1], current[0].p[2] + motion.lift_height), current[0].q_xyzw)
    for target, speed in ((lift, motion.lift_speed), (end_root, motion.carry_speed)):
        nxt = (target, current[1])
        recorder.segment(current, nxt, _segment_steps(current, nxt, speed, motion), STAGE_POST, motion.ramp)
        current = nxt
        if recorder.blowup:
            return _reject("blowup", info)
    for _ in range(motion.hold_steps):
        recorder.step_to(current[0], current[1], STAGE_POST)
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
    goal = np.concatenate([goal_pose.p, _canonical_quat(goal_pose.q_xyzw)]).astype(np.float32)
    return _accept(recorder, context, info, goal)


def _finish_approach_only(recorder: _Recorder, start_obj: Pose, approach_steps: int, context: AttemptContext,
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
    goal = np.concatenate([start_obj.p, _canonical_quat(start_obj.q_xyzw)]).astype(np.float32)
    return _accept(recorder, context, info, goal)


def _accept(recorder: _Recorder, context: AttemptContext, info: dict[str, Any],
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


def hand_keypoints(fk: KeypointFK, root_pose: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """(T, 16, 3) float32 world keypoints from (T, 7) root poses (xyz + quat xyzw) and (T, 22) joints."""
    import torch

    with torch.no_grad():
        local = fk(torch.as_tensor(joints, dtype=fk.dtype))
        world = to_world(local, torch.as_tensor(root_pose[:, :3], dtype=fk.dtype),
                         torch.as_tensor(root_pose[:, 3:], dtype=fk.dtype))
    return world.numpy().astype(np.float32)


def palm_to_root(qpos: np.ndarray) -> np.ndarray:
    """(T, 28) stored qpos -> (T, 7) hand-root poses (xyz + quat xyzw), undoing the palm offset."""
    palm = np.asarray(qpos, dtype=np.float64)
    rot = Rotation.from_rotvec(palm[:, 3:6])
    offset = -np.asarray(ROOT_TO_PALM.p)
    pos = palm[:, :3] + rot.apply(offset)
    return np.concatenate([pos, rot.as_quat()], axis=1)


# --------------------------------------------------------------------------------------------- point clouds


class SceneRenderer:
    """Re-renders the scene point cloud of stored frames: the same cameras, masks and sampling as
    :func:`dexcraft_pb.sim.cameras.scene_pointcloud`, on a kinematic copy of the scene (hand, object, pedestal)
    posed from the stored state.

    Args:
        root: the dataset folder (mesh objects are stored relative to it).
        config: point-cloud settings.
    """

    def __init__(self, root: str | Path, config: PointCloudConfig | None = None) -> None:
        self.root = Path(root)
        self.config = config or PointCloudConfig()
        self.client = make_client()
        self.client.setGravity(0, 0, 0)
        self.hand = RobotBody(self.client, urdf_dir() / "shadow_hand.urdf", Pose((0.0, 0.0, 1.0)), True,
                              SHADOW_JOINT_ORDER)
        self._hand_links = [*range(self.client.getNumJoints(self.hand.body)), -1]
        self._objects: dict[str, int] = {}
        self._support: tuple[str, int] | None = None

    def close(self) -> None:
        if self.client.isConnected():
            self.client.disconnect()

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def _object_body(self, spec: Mapping[str, Any]) -> int:
        key = json.dumps(spec, sort_keys=True)
        if key not in self._objects:
            body = GraspObject.from_spec(spec, self.root).load(self.client, Pose((0.0, 0.0, -5.0)), fixed=True)
            self._objects[key] = body
        return self._objects[key]

    def _support_body(self, support: Mapping[str, Any] | None) -> None:
        key = json.dumps(support, sort_keys=True)
        if self._support is not None and self._support[0] == key:
            return
        if self._support is not None:
            self.client.removeBody(self._support[1])
            self._support = None
        if support is not None:
            self._support = (key, Support.from_dict(support).load(self.client))

    def render(self, qpos: np.ndarray, tool_pose: np.ndarray, object_spec: Mapping[str, Any],
               support: Mapping[str, Any] | None) -> tuple[np.ndarray, np.ndarray]:
        """(F, N, 3) points and (F, N, 2) labels for F stored frames (qpos (F, 28), tool_pose (F, 7))."""
        body = self._object_body(object_spec)
        self._support_body(support)
        for other in self._objects.values():
            if other != body:
                self.client.resetBasePositionAndOrientation(other, [0.0, 0.0, -5.0], [0, 0, 0, 1])
        roots = palm_to_root(np.asarray(qpos))
        points, labels = [], []
        for root, q, tool in zip(roots, np.asarray(qpos), np.asarray(tool_pose), strict=True):
            base = Pose(tuple(root[:3]), tuple(root[3:])) * self.hand._base_inertial
            self.client.resetBasePositionAndOrientation(self.hand.body, base.p, base.q_xyzw)
            self.hand.reset_joints(np.asarray(q[6:], dtype=np.float64))
            self.client.resetBasePositionAndOrientation(body, tool[:3].tolist(), tool[3:].tolist())
            p, lab = capture_pointcloud(self.client, DEFAULT_CAMERAS, [body], self.hand.body, self._hand_links,
                                        self.config)
            points.append(p)
            labels.append(lab)
        return np.stack(points), np.stack(labels)


def keypoint_link_names() -> tuple[str, ...]:
    """The 16 links whose origins are ``hand_kp`` (for documentation and inspection)."""
    return SHADOW_KEYPOINT_LINKS
