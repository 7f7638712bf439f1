"""Procedural objects: meshes, sampling, signed distances and PyBullet loading for every kind."""

from __future__ import annotations

import hashlib
import math
import pickle

import numpy as np
import pytest
import trimesh

from dexcraft_pb.pretrain.objects import (
    DEFAULT_SCALES,
    KINDS,
    PRIMITIVE_KINDS,
    ProceduralObject,
    sample_objects,
    sample_params,
)
from dexcraft_pb.pretrain.sdf import ANALYTIC_SDF_KINDS, MeshSDF, analytic_sdf, mesh_signed_distance


def _object(kind: str, scale: float = 0.07, seed: int = 3) -> ProceduralObject:
    return ProceduralObject(kind, sample_params(kind, np.random.default_rng(seed)), scale)


def _box_points(obj: ProceduralObject, n: int, seed: int, spread: float = 0.75) -> np.ndarray:
    """Uniform points in a cube 1.5x the object's extent, centred on its centre of mass."""
    return np.random.default_rng(seed).uniform(-spread, spread, (n, 3)) * obj.scale


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("scale", [0.02, 0.12])
def test_mesh_is_watertight_with_the_requested_scale(kind, scale):
    obj = _object(kind, scale)
    mesh = obj.mesh()
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0 and obj.volume == pytest.approx(mesh.volume)
    assert float(mesh.extents.max()) == pytest.approx(scale, rel=1e-9)
    np.testing.assert_allclose(mesh.center_mass, 0.0, atol=1e-9 * scale)  # centre-of-mass frame
    assert np.all(mesh.area_faces > 0)
    inertia = obj.inertia()
    np.testing.assert_allclose(inertia, inertia.T, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(inertia) > 0)


def test_mesh_is_a_copy():
    obj = _object("box")
    m = obj.mesh()
    m.apply_scale(10.0)
    assert float(obj.mesh().extents.max()) == pytest.approx(0.07)


def test_sample_objects_is_deterministic_and_covers_kinds_and_scales():
    a = sample_objects(24, np.random.default_rng(7))
    b = sample_objects(24, np.random.default_rng(7))
    c = sample_objects(24, np.random.default_rng(8))
    assert [o.to_dict() for o in a] == [o.to_dict() for o in b]
    assert a == b and hash(a[0]) == hash(b[0])
    assert [o.to_dict() for o in a] != [o.to_dict() for o in c]
    assert {o.kind for o in a} == set(KINDS)
    assert len({o.scale for o in a}) >= 3
    assert all(min(DEFAULT_SCALES) <= o.scale <= max(DEFAULT_SCALES) for o in a)
    assert all(o.mass == pytest.approx(0.1) for o in a)
    assert ProceduralObject(**a[5].to_dict()) == a[5]
    only = sample_objects(4, np.random.default_rng(0), scales=[0.05], kinds=["torus"])
    assert {(o.kind, o.scale) for o in only} == {("torus", 0.05)}


def test_objects_pickle_for_worker_processes():
    obj = _object("handle")
    obj.signed_distance(np.zeros((1, 3)), method="mesh")  # fill the caches first
    clone = pickle.loads(pickle.dumps(obj))
    assert clone == obj and clone.to_dict() == obj.to_dict()
    np.testing.assert_array_equal(clone.mesh().vertices, obj.mesh().vertices)
    assert sample_objects(0, np.random.default_rng(0)) == []


@pytest.mark.parametrize("kind", KINDS)
def test_surface_samples_lie_on_the_surface_with_outward_normals(kind):
    obj = _object(kind, 0.06)
    p1, n1 = obj.sample_surface(300, np.random.default_rng(11))
    p2, n2 = obj.sample_surface(300, np.random.default_rng(11))
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(n1, n2)
    assert p1.shape == n1.shape == (300, 3)
    np.testing.assert_allclose(np.linalg.norm(n1, axis=1), 1.0, atol=1e-9)
    assert np.abs(obj.signed_distance(p1)).max() < 1e-6
    eps = 2e-4
    assert np.all(obj.signed_distance(p1 + eps * n1) > 0)
    assert np.all(obj.signed_distance(p1 - eps * n1) < 0)


@pytest.mark.parametrize("kind", ANALYTIC_SDF_KINDS)
def test_analytic_sdf_agrees_with_the_mesh_within_1mm(kind):
    obj = _object(kind, 0.12)
    pts = np.concatenate([_box_points(obj, 400, 5), obj.sample_surface(100, np.random.default_rng(6))[0]])
    analytic = obj.signed_distance(pts, method="analytic")
    mesh = obj.signed_distance(pts, method="mesh")
    assert np.abs(analytic - mesh).max() < 1e-3
    clear = np.abs(analytic) > 1e-3
    assert np.all(np.sign(analytic[clear]) == np.sign(mesh[clear]))
    assert (analytic < 0).any() and (analytic > 0).any()


def test_analytic_sdf_known_values():
    sphere = ProceduralObject("sphere", {"radius": 1.0}, 0.1)
    np.testing.assert_allclose(sphere.signed_distance([[0, 0, 0], [0.1, 0, 0]]), [-0.05, 0.05], atol=1e-12)
    box = ProceduralObject("box", {"x": 1.0, "y": 0.5, "z": 0.25}, 0.08)  # 8 x 4 x 2 cm
    d = box.signed_distance([[0, 0, 0], [0.05, 0, 0], [0.05, 0.03, 0.0]])
    np.testing.assert_allclose(d, [-0.01, 0.01, math.hypot(0.01, 0.01)], atol=1e-12)
    torus = ProceduralObject("torus", {"major_radius": 0.8, "minor_radius": 0.2}, 0.1)  # R 4 cm, r 1 cm
    np.testing.assert_allclose(torus.signed_distance([[0, 0, 0], [0.04, 0, 0]]), [0.03, -0.01], atol=1e-12)
    cone = ProceduralObject("cone", {"radius": 0.5, "height": 1.0}, 0.1)  # COM a quarter up from the base
    np.testing.assert_allclose(cone.signed_distance([[0, 0, -0.025], [0, 0, 0.075]]), [0.0, 0.0], atol=1e-6)


def test_exact_meshes_match_analytic_to_round_off():
    for kind in ("box",):
        obj = _object(kind, 0.1)
        pts = _box_points(obj, 500, 9)
        np.testing.assert_allclose(
            obj.signed_distance(pts, "mesh"), obj.signed_distance(pts, "analytic"), atol=1e-9
        )


@pytest.mark.parametrize("kind", ["torus", "convex_hull", "cone"])
def test_mesh_sdf_pruning_is_exact(kind):
    mesh = _object(kind, 0.1).mesh()
    pts = np.random.default_rng(4).uniform(-0.08, 0.08, (150, 3))
    _, naive, _ = trimesh.proximity.closest_point_naive(mesh, pts)
    np.testing.assert_allclose(np.abs(MeshSDF(mesh)(pts)), naive, atol=1e-12)
    np.testing.assert_allclose(mesh_signed_distance(mesh, pts), MeshSDF(mesh)(pts))


def test_mesh_sdf_signs_at_box_edges_and_corners():
    mesh = trimesh.creation.box(extents=(0.02, 0.02, 0.02))
    dirs = np.array([[1, 1, 0], [1, 1, 1], [-1, 1, -1], [0, -1, 1]], dtype=float)
    corners = np.sign(dirs) * 0.01
    outside = corners + 1e-3 * dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    assert np.all(MeshSDF(mesh)(outside) > 0)
    assert np.all(MeshSDF(mesh)(corners * 0.9) < 0)
    with pytest.raises(ValueError, match="watertight"):
        MeshSDF(trimesh.Trimesh(mesh.vertices, mesh.faces[:-1]))


def test_analytic_formulas_cover_exactly_the_analytic_kinds():
    # The shared formulas (numpy and torch) list their kinds on their own; the object kinds must agree.
    assert [k for k in KINDS if analytic_sdf(k, _object(k).params) is not None] == list(ANALYTIC_SDF_KINDS)
    assert set(KINDS) - set(ANALYTIC_SDF_KINDS) == {"convex_hull"}


def test_convex_hull_has_no_analytic_sdf():
    obj = _object("convex_hull")
    assert not obj.has_analytic_sdf
    with pytest.raises(ValueError, match="no analytic"):
        obj.signed_distance(np.zeros((1, 3)), method="analytic")
    assert obj.signed_distance(np.zeros((1, 3)))[0] < 0


@pytest.mark.parametrize(
    ("kind", "params", "pattern"),
    [
        ("blob", {}, "unknown object kind"),
        ("box", {"x": 1.0, "y": 1.0}, "needs params"),
        ("sphere", {"radius": -1.0}, "positive"),
        ("sphere", {"radius": "big"}, "must be a number"),
        ("torus", {"major_radius": 0.2, "minor_radius": 0.3}, "smaller"),
        ("handle", {"arc_radius": 1.0, "tube_radius": 0.2, "arc_angle": 6.0}, "arc_angle"),
        ("convex_hull", {"seed": 1.5, "num_points": 10, "x": 1.0, "y": 1.0, "z": 1.0}, "seed"),
        ("convex_hull", {"seed": 1, "num_points": 3, "x": 1.0, "y": 1.0, "z": 1.0}, "num_points"),
    ],
)
def test_bad_params_are_rejected(kind, params, pattern):
    with pytest.raises(ValueError, match=pattern):
        ProceduralObject(kind, params, 0.05)


def test_bad_scale_and_mass_are_rejected():
    with pytest.raises(ValueError, match="scale"):
        ProceduralObject("sphere", {"radius": 1.0}, 0.0)
    with pytest.raises(ValueError, match="mass"):
        ProceduralObject("sphere", {"radius": 1.0}, 0.05, mass=-1.0)


# --------------------------------------------------------------------------------------------- PyBullet


def _rays_hit_surface(client, body: int, obj: ProceduralObject, n: int = 48) -> float:
    """Largest |signed distance| of ray hits on ``body`` (at the origin, identity pose)."""
    dirs = np.random.default_rng(2).normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    hits = client.rayTestBatch((dirs * 0.5).tolist(), (-dirs * 0.5).tolist())
    on_body = np.array([h[3] for h in hits if h[0] == body])
    assert len(on_body) >= n // 8  # thin handles let many rays pass; most shapes catch all
    return float(np.abs(obj.signed_distance(on_body)).max())


@pytest.mark.parametrize("kind", KINDS)
def test_pybullet_loads_each_kind(client, object_cache, kind):
    obj = _object(kind, 0.08)
    text = obj.to_urdf_text(object_cache)
    assert text == obj.to_urdf_text(object_cache)  # deterministic: same content, same cached file names
    assert ("<mesh" in text) == (kind not in PRIMITIVE_KINDS)
    body = obj.load_pybullet(client, cache_dir=object_cache)
    assert body >= 0
    assert client.getDynamicsInfo(body, -1)[0] == pytest.approx(obj.mass)
    assert client.getDynamicsInfo(body, -1)[1] == pytest.approx(1.0)  # lateral friction from the URDF
    # PyBullet pads shapes by a collision margin of about 1 mm (2 mm at edges); more would be a wrong shape
    assert _rays_hit_surface(client, body, obj) < 3e-3
    moved = obj.load_pybullet(
        client, (0.3, 0.0, 0.1), (0.0, 0.0, math.sin(0.5), math.cos(0.5)), cache_dir=object_cache
    )
    pos, quat = client.getBasePositionAndOrientation(moved)
    np.testing.assert_allclose(pos, (0.3, 0.0, 0.1), atol=1e-9)
    np.testing.assert_allclose(quat, (0.0, 0.0, math.sin(0.5), math.cos(0.5)), atol=1e-9)


def test_torus_hole_stays_open_in_pybullet(client, object_cache):
    obj = ProceduralObject("torus", {"major_radius": 1.0, "minor_radius": 0.25}, 0.1)
    body = obj.load_pybullet(client, cache_dir=object_cache)
    assert client.rayTest([0, 0, 0.1], [0, 0, -0.1])[0][0] == -1  # through the hole
    assert client.rayTest([0.04, 0, 0.1], [0.04, 0, -0.1])[0][0] == body  # through the tube


def test_mesh_files_are_cached_by_content_hash(object_cache):
    obj = _object("cone", 0.05, seed=21)
    before = set(object_cache.iterdir())
    text = obj.to_urdf_text(object_cache)
    written = set(object_cache.iterdir()) - before
    assert {p.suffix for p in written} == {".obj"} and len(written) == 2
    for path in written:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()[:20]
        assert path.stem.endswith(digest) and str(path) in text
        assert not any(p.name.startswith(f".{path.name}.") for p in object_cache.iterdir())  # no temp left
    obj.to_urdf_text(object_cache)
    assert set(object_cache.iterdir()) - before == written
