"""The built-in grasp synthesizer: templates, torch distances, the optimiser, keyframes and the physics filter."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from dexcraft_pb.pretrain.attempt import AttemptContext, run_attempt
from dexcraft_pb.pretrain.grasp_object import GraspObject
from dexcraft_pb.pretrain.grasp_record import GraspRecord
from dexcraft_pb.pretrain.grasp_types import UnknownGraspTypeError, g2d_pretrain_types
from dexcraft_pb.pretrain.hand_model import BOX_POINT_SPACING, ShadowHandModel
from dexcraft_pb.pretrain.objects import KINDS, ProceduralObject, sample_params
from dexcraft_pb.pretrain.sdf import sampled_surface_sdf, torch_sdf
from dexcraft_pb.pretrain.synth import GraspBatch, SynthConfig, SynthReport, synthesize_batch, synthesize_grasps
from dexcraft_pb.pretrain.templates import CONTACT_LINKS, TEMPLATES, grasp_template, power_types
from dexcraft_pb.pretrain.trajectory_config import TrajectoryConfig
from dexcraft_pb.robots.joint_orders import SHADOW_COUPLED_FINGERS, SHADOW_JOINT_ORDER
from dexcraft_pb.robots.shadow_model import shadow_joint_limits, shadow_links
from dexcraft_pb.sim.pose import Pose
from dexcraft_pb.sim.urdf import Box, Capsule, Cylinder

CYLINDER = ProceduralObject("cylinder", {"radius": 0.35, "height": 1.0}, 0.12)  # 8.4 cm across, 12 cm tall
BOX = ProceduralObject("box", {"x": 0.5, "y": 0.6, "z": 1.0}, 0.10)  # 5 x 6 x 10 cm
LIMITS = np.array([shadow_joint_limits()[n] for n in SHADOW_JOINT_ORDER])
COUPLED = [(SHADOW_JOINT_ORDER.index(f"{f}J1"), SHADOW_JOINT_ORDER.index(f"{f}J2")) for f in SHADOW_COUPLED_FINGERS]
FAST = SynthConfig(batch_size=16)


@pytest.fixture(scope="module")
def hand() -> ShadowHandModel:
    return ShadowHandModel()


@pytest.fixture(scope="module")
def wraps(hand: ShadowHandModel) -> dict[str, GraspBatch]:
    """One small optimised batch of a power wrap per object, shared by the optimiser tests."""
    return {name: synthesize_batch(obj, "1_Large_Diameter", 16, rng=0, config=FAST, hand=hand)
            for name, obj in (("cylinder", CYLINDER), ("box", BOX))}


def _sphere_gaps(hand: ShadowHandModel, obj: ProceduralObject, root_pos: np.ndarray, root_quat: np.ndarray,
                 joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B, S) proxy-sphere gaps to the surface from the objects module's own numpy distance, and centres."""
    rot = torch.as_tensor(Rotation.from_quat(root_quat).as_matrix(), dtype=torch.float32)
    link_rot, link_pos = hand.link_frames(torch.as_tensor(root_pos, dtype=torch.float32), rot,
                                          torch.as_tensor(joints, dtype=torch.float32))
    centres = hand.spheres(link_rot, link_pos).detach().double().numpy()
    sdf = obj.signed_distance(centres.reshape(-1, 3)).reshape(centres.shape[:2])
    return sdf - hand.sphere_radius.double().numpy(), centres


# ------------------------------------------------------------------------------------------- templates


def test_templates_cover_the_31_table_10_types() -> None:
    assert list(TEMPLATES) == [gt.name for gt in g2d_pretrain_types()]
    assert len(TEMPLATES) == 31
    for name, t in TEMPLATES.items():
        assert t.name == name and t.grasp_type.in_g2d_pretrain
        for q in (np.array(t.joints), np.array(t.open_joints)):
            assert q.shape == (22,)
            assert np.all(q >= LIMITS[:, 0] - 1e-9) and np.all(q <= LIMITS[:, 1] + 1e-9), name
            for j1, j2 in COUPLED:
                assert q[j1] == pytest.approx(q[j2]), name  # the tendon-coupled split the controller keeps
        assert t.contacts and all(c.link in CONTACT_LINKS for c in t.contacts)
        assert len(set(t.contact_links)) == len(t.contact_links)
        assert math.isclose(float(np.linalg.norm(t.approach)), 1.0, rel_tol=1e-9)
        assert t.description


def test_templates_express_their_family() -> None:
    for name, t in TEMPLATES.items():
        links = set(t.contact_links)
        if t.grasp_type.family == "precision":
            assert "palm" not in links, name  # fingertip types keep the palm clear
            assert "thdistal" in links, name
    for name in ("1_Large_Diameter", "2_Small_Diameter", "3_Medium_Wrap", "10_Power_Disk", "11_Power_Sphere"):
        assert TEMPLATES[name].uses_palm
    assert "15_Fixed_Hook" in power_types() and not any(c.startswith("th") for c in TEMPLATES["15_Fixed_Hook"]
                                                         .contact_links)
    lateral = {c.link: c.facing for c in TEMPLATES["16_Lateral"].contacts}
    assert lateral["thdistal"] == "pad" and lateral["ffmiddle"] == "radial"  # thumb on the side of the index


def test_template_lookup() -> None:
    assert grasp_template(1) is TEMPLATES["1_Large_Diameter"]
    assert grasp_template("large diameter") is TEMPLATES["1_Large_Diameter"]
    with pytest.raises(UnknownGraspTypeError):
        grasp_template("19_Distal")  # not in Table 10
    with pytest.raises(UnknownGraspTypeError):
        grasp_template(99)


# ------------------------------------------------------------------------------------------- distances


@pytest.mark.parametrize("kind", KINDS)
def test_torch_sdf_matches_the_objects_module(kind: str) -> None:
    rng = np.random.default_rng(3)
    obj = ProceduralObject(kind, sample_params(kind, rng), 0.08)
    points = rng.uniform(-0.06, 0.06, (2000, 3))
    got = torch_sdf(obj)(torch.as_tensor(points)).numpy()
    want = obj.signed_distance(points)
    if kind == "convex_hull":
        # Face-plane distance: exact inside, never more than the true distance outside.
        inside = want < 0
        np.testing.assert_allclose(got[inside], want[inside], atol=1e-9)
        assert np.all(got[~inside] <= want[~inside] + 1e-9) and np.all(got[~inside] > 0)
    else:
        np.testing.assert_allclose(got, want, atol=1e-9)


def test_sampled_surface_fallback_is_close() -> None:
    rng = np.random.default_rng(4)
    points = rng.uniform(-0.07, 0.07, (500, 3))
    got = sampled_surface_sdf(BOX, n_points=8000)(torch.as_tensor(points)).numpy()
    want = BOX.signed_distance(points)
    near = np.abs(want) < 0.02
    assert np.abs(got - want)[near].max() < 0.004  # within about the sample spacing
    clear = near & (np.abs(want) > 0.004)
    np.testing.assert_array_equal(np.sign(got[clear]), np.sign(want[clear]))


def test_hand_model_matches_the_urdf_tips(hand: ShadowHandModel) -> None:
    # With the hand open, the distal spheres end one radius short of the tip frames of the URDF.
    link_rot, link_pos = hand.link_frames(torch.zeros(1, 3), torch.eye(3)[None], torch.zeros(1, 22))
    centres = hand.spheres(link_rot, link_pos)[0]
    top = centres[hand.link_spheres["ffdistal"]][:, 2].max() + hand.sphere_radius[hand.link_spheres["ffdistal"]][0]
    assert float(top) == pytest.approx(0.034 + 0.095 + 0.045 + 0.025 + 0.024 + 0.00705, abs=1e-6)
    assert len(hand.sphere_radius) < 400  # small enough to evaluate every step


def test_hand_proxies_cover_the_collision_shapes(hand: ShadowHandModel) -> None:
    """Round shapes lie inside their sphere chains to within a millimetre; the box links' outer surface is
    sampled no coarser than the point spacing."""
    rng = np.random.default_rng(0)
    for link in shadow_links():
        if link.name not in hand.link_index:
            continue
        idx = hand.link_spheres[link.name].numpy()
        centres, radii = hand.sphere_local[idx].double().numpy(), hand.sphere_radius[idx].double().numpy()
        for shape in link.shapes:
            g = shape.geometry
            rot = Rotation.from_euler("xyz", shape.rpy).as_matrix()
            if isinstance(g, Box):
                half = np.asarray(g.size) / 2
                p = rng.uniform(-1, 1, (500, 3)) * half
                axis = rng.integers(0, 3, 500)
                p[np.arange(500), axis] = np.sign(p[np.arange(500), axis]) * half[axis]
                p = p @ rot.T + np.asarray(shape.xyz)
                others = [s for s in link.shapes if s is not shape]
                outer = np.ones(len(p), dtype=bool)
                for o in others:  # points inside another box of the link are not on the outer surface
                    outer &= ~np.all(np.abs(p - np.asarray(o.xyz)) < np.asarray(o.geometry.size) / 2 - 1e-3, axis=1)
                d = np.linalg.norm(p[outer, None] - centres[None], axis=2).min(1)
                assert d.max() <= 1.25 * BOX_POINT_SPACING, link.name  # thinned from a spacing/4 grid
            else:
                u = rng.normal(size=(500, 3))
                u /= np.linalg.norm(u, axis=1, keepdims=True)
                if isinstance(g, Capsule):  # swept-sphere surface
                    p = u * g.radius
                    p[:, 2] += rng.uniform(-g.length / 2, g.length / 2, 500)
                elif isinstance(g, Cylinder):  # side and caps
                    angle = rng.uniform(0, 2 * np.pi, 500)
                    rad = np.where(rng.random(500) < 0.6, g.radius, g.radius * np.sqrt(rng.random(500)))
                    z = np.where(rad == g.radius, rng.uniform(-1, 1, 500), rng.choice([-1.0, 1.0], 500))
                    p = np.stack([rad * np.cos(angle), rad * np.sin(angle), z * g.length / 2], 1)
                else:
                    p = u * g.radius
                p = p @ rot.T + np.asarray(shape.xyz)
                d = (np.linalg.norm(p[:, None] - centres[None], axis=2) - radii[None]).min(1)
                assert d.max() < 1.2e-3, link.name


# ------------------------------------------------------------------------------------------- optimiser


@pytest.mark.parametrize("name", ["cylinder", "box"])
def test_optimiser_lowers_energy_and_touches_without_penetrating(
        name: str, wraps: dict[str, GraspBatch], hand: ShadowHandModel) -> None:
    batch = wraps[name]
    obj = CYLINDER if name == "cylinder" else BOX
    assert np.all(batch.energy < batch.energy_start)
    assert np.median(batch.energy) < 0.2 * np.median(batch.energy_start)
    assert batch.accepted.sum() >= 4  # of 16
    ok = batch.accepted
    assert np.all(batch.contact_distance[ok] <= 0.005) and np.all(batch.penetration[ok] <= 0.003)
    # Checked again with the objects module's numpy distance, not the optimiser's torch one.
    gaps, _ = _sphere_gaps(hand, obj, batch.root_pos[ok], batch.root_quat_xyzw[ok], batch.joints[ok])
    assert gaps.min() > -0.003
    for c in batch.template.contacts:
        assert np.all(np.abs(gaps[:, hand.link_spheres[c.link].numpy()].min(1)) <= 0.005), c.link
    # Joints inside their limits, J1 = J2 on the coupled fingers.
    for q in (batch.joints, batch.squeeze_joints, batch.pregrasp_joints.reshape(-1, 22)):
        assert np.all(q >= LIMITS[:, 0] - 1e-6) and np.all(q <= LIMITS[:, 1] + 1e-6)
        for j1, j2 in COUPLED:
            np.testing.assert_allclose(q[:, j1], q[:, j2], atol=1e-6)


def test_keyframes(wraps: dict[str, GraspBatch], hand: ShadowHandModel) -> None:
    batch = wraps["cylinder"]
    ok = np.flatnonzero(batch.accepted)
    # Squeeze: the touching fingers' joints move further, the largest by the configured 0.15 rad.
    delta = batch.squeeze_joints[ok] - batch.joints[ok]
    assert np.all(np.abs(delta).max(1) <= 0.15 + 1e-6) and np.all(np.abs(delta).max(1) >= 0.1)
    flexion = [SHADOW_JOINT_ORDER.index(f"{f}J3") for f in ("FF", "MF", "RF")]
    assert np.mean(delta[:, flexion] > 0) > 0.8  # mostly further closed
    # Pre-grasp: K rows, clear of the object, farthest first, ending close to the grasp.
    k = FAST.n_pregrasp
    assert batch.pregrasp_pos.shape == (len(batch), k, 3)
    back = np.linalg.norm(batch.pregrasp_pos[ok] - batch.root_pos[ok, None], axis=-1)
    assert np.all(np.diff(back, axis=1) <= 1e-6) and np.all(back[:, 0] >= FAST.pregrasp_backoff - 1e-6)
    for i in range(k):
        gaps, _ = _sphere_gaps(hand, CYLINDER, batch.pregrasp_pos[ok, i], batch.pregrasp_quat_xyzw[ok, i],
                               batch.pregrasp_joints[ok, i])
        assert gaps.min() > 0.0
    curl = [SHADOW_JOINT_ORDER.index(f"{f}J{j}") for f in ("FF", "MF", "RF", "LF") for j in (3, 2, 1)]
    assert np.all(batch.pregrasp_joints[ok, 0][:, curl].sum(1) < batch.joints[ok][:, curl].sum(1) - 0.5)


def test_deterministic_by_seed(hand: ShadowHandModel) -> None:
    config = SynthConfig(batch_size=4, iterations=40)
    a = synthesize_batch(BOX, "24_Tip_Pinch", 4, rng=7, config=config, hand=hand)
    b = synthesize_batch(BOX, "24_Tip_Pinch", 4, rng=np.random.default_rng(7), config=config, hand=hand)
    c = synthesize_batch(BOX, "24_Tip_Pinch", 4, rng=8, config=config, hand=hand)
    for name in ("root_pos", "root_quat_xyzw", "joints", "squeeze_joints", "pregrasp_pos", "pregrasp_joints"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.allclose(a.root_pos, c.root_pos)


def test_synthesize_grasps_returns_labelled_records(hand: ShadowHandModel) -> None:
    report: list[SynthReport] = []
    pose = Pose((0.3, -0.2, 0.5), tuple(Rotation.from_euler("xyz", [0.3, -0.5, 1.0]).as_quat()))
    recs = synthesize_grasps(CYLINDER, "10_Power_Disk", 3, rng=1, config=FAST, hand=hand, report=report)
    placed = synthesize_grasps(CYLINDER, "10_Power_Disk", 3, rng=1, config=FAST, hand=hand, object_pose=pose)
    assert len(recs) == 3 and report[0].returned == 3 and report[0].grasps_per_second > 0
    for rec, moved in zip(recs, placed, strict=True):
        assert isinstance(rec, GraspRecord)
        assert rec.grasp_type_id == 10 and rec.grasp_type_name == "10_Power_Disk" and rec.hand_name == "shadow"
        assert rec.num_pregrasp == FAST.n_pregrasp and len(rec.keyframes()) == FAST.n_pregrasp + 2
        np.testing.assert_allclose(np.linalg.norm(rec.grasp.root_quat_xyzw), 1.0, atol=1e-9)
        assert rec.object_mass == CYLINDER.mass and rec.object_name.startswith("cylinder(")
        np.testing.assert_array_equal(rec.object_scale, np.ones(3))
        # The same grasp relative to the object, wherever the object is.
        np.testing.assert_allclose(moved.object_pos, pose.p)
        rel = (Pose(tuple(rec.object_pos), tuple(rec.object_quat_xyzw)).inverse()
               * Pose(tuple(rec.grasp.root_pos), tuple(rec.grasp.root_quat_xyzw)))
        rel_moved = (Pose(tuple(moved.object_pos), tuple(moved.object_quat_xyzw)).inverse()
                     * Pose(tuple(moved.grasp.root_pos), tuple(moved.grasp.root_quat_xyzw)))
        np.testing.assert_allclose(rel.matrix(), rel_moved.matrix(), atol=1e-6)
        np.testing.assert_array_equal(rec.squeeze.root_pos, rec.grasp.root_pos)
    assert synthesize_grasps(CYLINDER, 10, 0, rng=1, config=FAST, hand=hand) == []


# ------------------------------------------------------------------------------------------- physics


def _filter(records: list[GraspRecord], obj: ProceduralObject, seed: int = 0) -> list:
    """The generator's physics filter (the object on a pedestal, approach, grasp, squeeze, lift) per record."""
    context, grasp_object = AttemptContext(), GraspObject.from_procedural(obj)
    return [run_attempt(r, grasp_object, seed + k, TrajectoryConfig(), context) for k, r in enumerate(records)]


def test_physics_filter_holds_a_power_grasp(hand: ShadowHandModel) -> None:
    recs = synthesize_grasps(CYLINDER, "1_Large_Diameter", 2, rng=0, config=FAST, hand=hand)
    outcomes = _filter(recs, CYLINDER)
    held = next((o for o in outcomes if o.accepted), None)
    assert held is not None, [o.reason for o in outcomes]
    steps = held.steps
    assert len(held.info["filter"]["fingers"]) >= 2
    assert steps["tool_pose"][-1, 2] - steps["tool_pose"][0, 2] > 0.05  # it came up with the hand


POWER = ("1_Large_Diameter", "2_Small_Diameter", "3_Medium_Wrap", "10_Power_Disk", "11_Power_Sphere")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["cylinder", "box"])
def test_physics_filter_survival_of_power_types(name: str, hand: ShadowHandModel) -> None:
    """Every synthesized power grasp counts, the unplaceable ones (no pedestal fits beside the hand) as failures."""
    obj = CYLINDER if name == "cylinder" else BOX
    outcomes = []
    for i, gtype in enumerate(POWER):
        outcomes += _filter(synthesize_grasps(obj, gtype, 4, rng=i, hand=hand), obj, seed=10 * i)
    assert len(outcomes) >= 16
    assert sum(o.accepted for o in outcomes) / len(outcomes) >= 0.5, [o.reason for o in outcomes]
