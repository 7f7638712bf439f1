"""G2D-Pretrain trajectories: the approach planner, one recorded trajectory, its physics filter and its data.

The grasps here are built by hand — a power grasp of an upright cylinder, palm against its side — so these tests
do not depend on the grasp synthesizer. ``write_scripted_dexonomy`` stores such grasps as Dexonomy files for the
generator and command-line tests.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from dexcraft_pb.io import write_atomic
from dexcraft_pb.keys import PretrainStage
from dexcraft_pb.pretrain.attempt import AttemptContext, PlacementProbe, run_attempt
from dexcraft_pb.pretrain.dexonomy import load_dexonomy_grasp
from dexcraft_pb.pretrain.grasp_object import GraspObject
from dexcraft_pb.pretrain.grasp_record import GraspRecord, HandQpos
from dexcraft_pb.pretrain.objects import ProceduralObject
from dexcraft_pb.pretrain.placement import resting_poses
from dexcraft_pb.pretrain.planner import HandCollisionChecker, PlannerConfig, SE3Planner
from dexcraft_pb.pretrain.recorder import hand_keypoints, palm_to_root
from dexcraft_pb.pretrain.trajectory_config import SceneConfig, TrajectoryConfig
from dexcraft_pb.robots.joint_orders import SHADOW_JOINT_ORDER, SHADOW_KEYPOINT_LINKS
from dexcraft_pb.robots.keypoints import shadow_keypoints
from dexcraft_pb.robots.shadow_floating import ShadowFloating, couple_targets
from dexcraft_pb.robots.shadow_model import shadow_joint_limits
from dexcraft_pb.sim.pose import Pose, quat_xyzw_to_wxyz

# Measured on this model: the cylinder axis along the root x axis, its centre 3 mm off the palm and level with
# the proximal phalanges; fingers closed past the surface so the motor torque cap sets the grip.
_FINGERS = ("FF", "MF", "RF", "LF")


def _grasp_joints(squeeze: bool) -> np.ndarray:
    joints = np.zeros(len(SHADOW_JOINT_ORDER))
    for finger in _FINGERS:
        for j in ("J3", "J2", "J1"):
            joints[SHADOW_JOINT_ORDER.index(finger + j)] = 1.57 if squeeze else 1.3
    for name, value in (("THJ5", 0.5), ("THJ4", 1.2), ("THJ1", 0.6)):
        joints[SHADOW_JOINT_ORDER.index(name)] = value
    return joints


def scripted_power_grasp(radius: float, height: float, rng: np.random.Generator,
                         object_pose: Pose | None = None) -> GraspRecord:
    """A large-diameter power grasp of an upright cylinder (axis z) whose centre is at ``object_pose``.

    Pre-grasp rows: the open hand 6 cm back along the palm normal, then the open hand at the grasp pose; the
    fingers close only there (closing while still approaching would push the object away).
    """
    pose = object_pose or Pose((0.0, 0.0, 0.0))
    axes = np.column_stack([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # root x along the axis
    rot = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_matrix() @ axes
    along = rng.uniform(-1.0, 1.0) * max(0.0, height / 2 - 0.045)
    centre_in_root = np.array([along, -(0.012 + radius + 0.003), 0.129 + 0.5 * radius])
    root = -rot @ centre_in_root
    normal = rot @ np.array([0.0, -1.0, 0.0])
    world = pose.matrix()
    quat = Rotation.from_matrix(world[:3, :3] @ rot).as_quat()

    def hand(positions: np.ndarray, joints: np.ndarray) -> HandQpos:
        positions = np.atleast_2d(positions) @ world[:3, :3].T + world[:3, 3]
        return HandQpos(positions, np.tile(quat, (len(positions), 1)), np.atleast_2d(joints))

    open_joints = np.zeros(len(SHADOW_JOINT_ORDER))
    pregrasp = hand(np.stack([root - 0.06 * normal, root]), np.stack([open_joints, open_joints]))
    return GraspRecord(Path("scripted"), 2, "shadow", 1, "1_Large_Diameter", pregrasp,
                       hand(root, _grasp_joints(False))[0], hand(root, _grasp_joints(True))[0],
                       np.asarray(pose.p), np.asarray(pose.q_xyzw), np.ones(3), 0.1)


def write_scripted_dexonomy(root: str | os.PathLike[str], n: int, seed: int = 0) -> list[Path]:
    """``n`` scripted power grasps as a Dexonomy v2 dataset (three cylinder sizes); returns the grasp files."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    sizes = ((0.03, 0.12), (0.028, 0.10), (0.032, 0.11))
    scenes = []
    for k, (radius, height) in enumerate(sizes):
        name = f"scripted_cylinder_{k}"
        mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=32)
        mesh_path = root / "object" / name / "mesh" / "simplified.obj"
        write_atomic(mesh_path, trimesh.exchange.obj.export_obj(mesh, include_normals=False))
        scene_rel = Path("object") / name / "scene_cfg" / "floating" / "scale100.npy"
        (root / scene_rel).parent.mkdir(parents=True, exist_ok=True)
        np.save(root / scene_rel, {
            "scene": {name: {"type": "rigid_object", "file_path": os.path.relpath(mesh_path, (root / scene_rel).parent),
                             "scale": np.ones(3), "pose": np.array([0, 0, 0, 1.0, 0, 0, 0])}},
            "task": {"type": "force_closure", "obj_name": name},
        }, allow_pickle=True)
        scenes.append((name, scene_rel, radius, height))
    paths = []
    for i in range(n):
        name, scene_rel, radius, height = scenes[i % len(scenes)]
        record = scripted_power_grasp(radius, height, rng)

        def qpos(h: HandQpos) -> np.ndarray:
            return np.atleast_2d(h.to_dexonomy_qpos()).astype(np.float32)

        data: dict[str, Any] = {
            "hand_name": "shadow", "tmpl_name": "1_Large_Diameter", "scene_path": str(scene_rel),
            "obj_pose": np.concatenate([np.zeros(3), quat_xyzw_to_wxyz(np.array([0, 0, 0, 1.0]))]).astype(np.float32),
            "obj_scale": np.ones(3, dtype=np.float32),
            "pregrasp_qpos": qpos(record.pregrasp), "grasp_qpos": qpos(record.grasp),
            "squeeze_qpos": qpos(record.squeeze),
        }
        path = root / "grasp" / "1_Large_Diameter" / name / "floating" / f"scale100_{i:03d}.npy"
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, data, allow_pickle=True)
        paths.append(path)
    return sorted(paths)


# --------------------------------------------------------------------------------------------- planner


def test_planner_goes_around_an_obstacle(client):
    """A wall between start and goal: the straight motion is blocked, the planned path is collision-free."""
    import pybullet

    from dexcraft_pb import urdf_dir
    from dexcraft_pb.robots.base import RobotBody

    hand = RobotBody(client, urdf_dir() / "shadow_hand.urdf", Pose((0.0, 0.0, 1.0)), True, SHADOW_JOINT_ORDER)
    wall = client.createMultiBody(0.0, client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[0.02, 0.3, 0.3]),
                                  -1, [0.0, 0.0, 0.3])
    checker = HandCollisionChecker(client, hand.body, [wall], margin=0.005)
    start, goal = Pose((-0.3, 0.0, 0.3)), Pose((0.3, 0.0, 0.3), tuple(Rotation.from_euler("z", 1.0).as_quat()))
    config = PlannerConfig(low=(-0.6, -0.8, 0.0), high=(0.6, 0.8, 0.9))
    planner = SE3Planner(checker, config)
    result = planner.plan(start, goal, seed=7)
    assert result.status == "planned" and result.path is not None
    assert result.path[0] == start and result.path[-1] == goal
    # Dense check of every segment (finer than the planner's own motion checks).
    for a, b in zip(result.path[:-1], result.path[1:], strict=True):
        for s in np.linspace(0.0, 1.0, 40):
            pos = (1 - s) * np.asarray(a.p) + s * np.asarray(b.p)
            slerp = Rotation.from_quat([a.q_xyzw, b.q_xyzw])
            rel = (slerp[1] * slerp[0].inv()).as_rotvec()
            quat = (Rotation.from_rotvec(s * rel) * slerp[0]).as_quat()
            assert checker.clearance(Pose(tuple(pos), tuple(quat)), reach=0.01) > 0.0
    again = planner.plan(start, goal, seed=7)
    assert [p.p for p in again.path] == [p.p for p in result.path]  # deterministic by seed
    assert planner.plan(start, Pose((0.0, 0.0, 0.3)), seed=7).status == "goal_invalid"


# --------------------------------------------------------------------------------------------- trajectories


@pytest.fixture(scope="module")
def context() -> AttemptContext:
    return AttemptContext()


@pytest.fixture(scope="module")
def accepted(context: AttemptContext) -> tuple[Any, GraspRecord]:
    """The first accepted scripted grasp over a few seeds (the filter is honest: not every one holds)."""
    obj = ProceduralObject("cylinder", {"radius": 0.3, "height": 1.2}, 0.12)
    rng = np.random.default_rng(3)
    for seed in range(6):
        record = scripted_power_grasp(0.03, 0.12, rng)
        outcome = run_attempt(record, GraspObject.from_procedural(obj), 100 + seed, TrajectoryConfig(), context)
        if outcome.accepted:
            return outcome, record
    pytest.fail("no scripted power grasp of the cylinder was accepted in 6 seeds")


def test_trajectory_contract(accepted):
    outcome, _ = accepted
    steps, info = outcome.steps, outcome.info
    length = info["length"]
    shapes = {"action": (28,), "qpos": (28,), "qvel": (28,), "prev_target": (28,), "eef_pose": (7,),
              "tool_pose": (7,), "goal_pose": (7,), "hand_kp": (16, 3)}
    for key, shape in shapes.items():
        assert steps[key].shape == (length, *shape), key
        assert steps[key].dtype == np.float32 and np.all(np.isfinite(steps[key])), key
    stage = steps["stage"]
    assert stage.dtype == np.int64 and set(np.unique(stage)) == set(PretrainStage)
    assert stage[0] == PretrainStage.APPROACH and stage[-1] == PretrainStage.LIFT and np.all(np.diff(stage) >= 0)
    assert info["subgoal_frames"] == [int(np.argmax(stage > PretrainStage.APPROACH)),
                                      int(np.argmax(stage > PretrainStage.CLOSE)), length - 1]
    assert np.abs(steps["action"]).max() <= 0.1 + 1e-6  # inside the controller bounds: nothing was clipped
    assert steps["success"][-1] and not steps["success"][:-1].any() and steps["grasp"][-1]
    # The object ends lifted with the hand; the final observation shows it.
    assert steps["tool_pose"][-1, 2] - steps["tool_pose"][0, 2] > 0.05
    assert len(info["filter"]["fingers"]) >= 2


def test_keypoints_match_pybullet_links(accepted, client):
    """hand_kp (batched FK of the recorded state) equals PyBullet's link origins for the same state."""
    outcome, _ = accepted
    steps = outcome.steps
    hand = ShadowFloating(client)
    roots = palm_to_root(steps["qpos"])
    for t in (0, len(roots) // 2, len(roots) - 1):
        hand.reset(Pose(tuple(roots[t, :3]), tuple(roots[t, 3:])))
        hand.reset_joints(steps["qpos"][t, 6:].astype(np.float64))  # as measured (reset would couple J1, J2)
        expected = hand.link_positions(SHADOW_KEYPOINT_LINKS)
        np.testing.assert_allclose(steps["hand_kp"][t], expected, atol=2e-4)
    kp = hand_keypoints(shadow_keypoints(), roots[:2], steps["qpos"][:2, 6:].astype(np.float64))
    np.testing.assert_allclose(kp, steps["hand_kp"][:2], atol=2e-4)


def test_actions_replay_the_commanded_targets(accepted):
    """The recorded action is what was sent: its deltas reproduce the recorded joint targets."""
    outcome, _ = accepted
    steps = outcome.steps
    limits = shadow_joint_limits()
    lower, upper = (np.array([limits[name][i] for name in SHADOW_JOINT_ORDER]) for i in (0, 1))
    targets = steps["prev_target"][:, 6:].astype(np.float64)
    expected = np.clip(couple_targets(targets[:-1] + steps["action"][:-1, 6:]), lower, upper)
    np.testing.assert_allclose(targets[1:], expected, atol=1e-5)


def test_rejections_carry_a_reason(context):
    """A grasp that cannot hold (the hand far from the object) is rejected with a reason, not stored."""
    obj = ProceduralObject("cylinder", {"radius": 0.3, "height": 1.2}, 0.12)
    record = scripted_power_grasp(0.03, 0.12, np.random.default_rng(0))
    lifted = record.grasp.root_pos + np.array([0.0, 0.0, 0.25])
    away = HandQpos(lifted, record.grasp.root_quat_xyzw, record.grasp.joints)
    far = GraspRecord(record.source_path, 2, "shadow", 1, "1_Large_Diameter", record.pregrasp[1:], away,
                      HandQpos(away.root_pos, away.root_quat_xyzw, record.squeeze.joints), record.object_pos,
                      record.object_quat_xyzw, record.object_scale, 0.1)
    outcome = run_attempt(far, GraspObject.from_procedural(obj), 5, TrajectoryConfig(), context)
    assert not outcome.accepted and outcome.steps is None
    assert outcome.reason in ("dropped", "few_fingers", "support_collision", "pregrasp_collision")


def test_placement_probe_agrees_with_the_attempt(context):
    """The probe's answer, given an attempt's seed, is that attempt's placement: a grasp it passes is never a
    support collision, and one it refuses (a clearance no pedestal allows) is exactly one."""
    obj = GraspObject.from_procedural(ProceduralObject("cylinder", {"radius": 0.3, "height": 1.2}, 0.12))
    record = scripted_power_grasp(0.03, 0.12, np.random.default_rng(1))
    strict = TrajectoryConfig(scene=SceneConfig(support_clearance=0.3))
    for config, placeable in ((TrajectoryConfig(), True), (strict, False)):
        probe = PlacementProbe(config, context)
        try:
            answers = [probe(record, obj, seed) for seed in (11, 12)]
        finally:
            probe.close()
        assert answers == [placeable, placeable]
        outcome = run_attempt(record, obj, 11, config, context)
        assert (outcome.reason == "support_collision") == (not placeable), outcome.reason


def test_resting_poses_find_faces_not_lines():
    cylinder = GraspObject.from_procedural(ProceduralObject("cylinder", {"radius": 0.3, "height": 1.2}, 0.12))
    poses = resting_poses(cylinder.mesh, cylinder.collision_surface())
    upright = [p for p in poses if abs(p.transform[2, 2]) > 0.99]  # the axis stays vertical
    assert upright and all(p.radii for p in upright)
    lying = [p for p in poses if abs(p.transform[2, 2]) < 0.1]
    assert lying and not any(p.radii for p in lying)  # a line contact carries nothing
    torus = GraspObject.from_procedural(ProceduralObject("torus", {"major_radius": 1.0, "minor_radius": 0.25}, 0.10))
    flat = resting_poses(torus.mesh, torus.collision_surface())[0]
    assert flat.radii and min(flat.radii) > 0.02  # it rests on its ring, never on its hole


def test_config_round_trips_through_json():
    import json

    config = TrajectoryConfig(approach_only=True)
    assert TrajectoryConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config


def test_scripted_dexonomy_files_round_trip(tmp_path):
    paths = write_scripted_dexonomy(tmp_path, 3, seed=1)
    record = load_dexonomy_grasp(paths[0])
    assert record.grasp_type_name == "1_Large_Diameter" and record.object_mesh_path is not None
    assert record.num_pregrasp == 2


def test_regenerated_clouds_match_the_rendered_ones(context, tmp_path):
    """Clouds re-rendered from the stored state are the clouds the cameras saw while recording."""
    from scipy.spatial import cKDTree

    from dexcraft_pb.pretrain.renderer import SceneRenderer

    obj = GraspObject.from_procedural(ProceduralObject("cylinder", {"radius": 0.3, "height": 1.2}, 0.12))
    rng = np.random.default_rng(3)
    config = TrajectoryConfig(store_pointcloud=True)
    for seed in range(6):
        outcome = run_attempt(scripted_power_grasp(0.03, 0.12, rng), obj, 100 + seed, config, context)
        if outcome.accepted:
            break
    else:
        pytest.fail("no scripted power grasp of the cylinder was accepted in 6 seeds")
    steps = outcome.steps
    frames = [0, len(steps["qpos"]) // 2, len(steps["qpos"]) - 1]
    with SceneRenderer(tmp_path) as renderer:
        points, labels = renderer.render(steps["qpos"][frames], steps["tool_pose"][frames], outcome.info["object"],
                                         outcome.info["support"])
    for k, t in enumerate(frames):
        seen, again = steps["pointcloud"][t], points[k]
        np.testing.assert_array_equal(labels[k].sum(0) > 0, steps["point_labels"][t].sum(0) > 0)
        # Same surfaces: every point of one cloud lies near the other (sampling may pick other points).
        assert np.percentile(cKDTree(seen).query(again)[0], 95) < 0.004
        assert np.percentile(cKDTree(again).query(seen)[0], 95) < 0.004
