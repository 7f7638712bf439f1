"""Procedural objects for the built-in grasp synthesizer: meshes, surface samples, signed distances, bodies.

A :class:`ProceduralObject` is a shape kind, its proportions (``params``) and a ``scale``: the largest
bounding-box extent of the object in metres (a hand grasps things of about 2-12 cm). Only the ratios of the
length parameters matter; angles are radians. Every object lives in its centre-of-mass frame: the mesh, the
signed distance, the surface samples and the PyBullet body all share that frame.

Kinds: ``box``, ``cylinder`` (axis z), ``sphere``, ``capsule`` (axis z), ``cone`` (axis z, apex up),
``torus`` (axis z), ``handle`` (a torus segment with round ends, in the xy-plane) and ``convex_hull`` (random
points in an ellipsoid, along its principal axes). All but ``convex_hull`` have an exact analytic signed
distance; every kind has the mesh one.

Signed distances are in metres, negative inside. Measured speed (one core, Xeon CI-class machine, 1e4 points
uniform in a cube 1.5x the object's extent; near-surface points are about 2x faster for the mesh method):

- analytic (every kind but ``convex_hull``): 1e7-4e7 points/s. This is what an optimiser should call.
- :class:`MeshSDF`, any watertight mesh: 5e3-1.5e5 points/s (slowest for meshes with long sliver faces such
  as trimesh's cylinder and capsule sides; fastest for small convex hulls), after 2-9 ms of set-up. Exact:
  trimesh's point-to-triangle closest points over the faces a KD-tree cannot rule out, signs from
  angle-weighted pseudo-normals, and the face planes alone for points inside a convex mesh.
- trimesh itself: ``trimesh.proximity.signed_distance`` needs the ``rtree`` package, which the pinned stack
  does not include; its brute-force ``closest_point_naive`` gives 1e3-1.4e4 points/s, unsigned.
"""

from __future__ import annotations

import hashlib
import math
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from dexcraft_pb.io import write_atomic

KINDS: tuple[str, ...] = ("box", "cylinder", "sphere", "capsule", "cone", "torus", "handle", "convex_hull")
PRIMITIVE_KINDS: tuple[str, ...] = ("box", "cylinder", "sphere", "capsule")  # URDF/PyBullet has these shapes
ANALYTIC_SDF_KINDS: tuple[str, ...] = KINDS[:-1]
DEFAULT_SCALES: tuple[float, ...] = (0.02, 0.04, 0.06, 0.08, 0.10, 0.12)  # metres, largest extent
DEFAULT_MASS = 0.1  # kg, as Dexonomy

_PARAM_NAMES: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "box": ("x", "y", "z"),
        "cylinder": ("radius", "height"),
        "sphere": ("radius",),
        "capsule": ("radius", "length"),  # length: the cylinder part between the two hemisphere centres
        "cone": ("radius", "height"),
        "torus": ("major_radius", "minor_radius"),
        "handle": ("arc_radius", "tube_radius", "arc_angle"),
        "convex_hull": ("seed", "num_points", "x", "y", "z"),
    }
)
_MAX_HANDLE_ANGLE = 1.5 * math.pi  # beyond this the round ends of a thick handle could meet

SdfFn = Callable[[np.ndarray], np.ndarray]


# --------------------------------------------------------------------------------------------- raw shapes


def _tube_mesh(
    centres: np.ndarray,
    radial: np.ndarray,
    radius: float,
    *,
    n_ring: int,
    closed: bool,
    per_piece: int,
    n_cap: int = 6,
) -> tuple[trimesh.Trimesh, list[np.ndarray]]:
    """A sphere-swept curve in the xy-plane (rings around ``centres``), optionally closed into a loop.

    Open tubes get hemispherical end caps. Returns the mesh and the vertex sets of its convex pieces: groups
    of ``per_piece`` consecutive tube segments, the end caps joined to the first and last group.
    """
    z = np.array([0.0, 0.0, 1.0])
    beta = np.linspace(0.0, 2.0 * math.pi, n_ring, endpoint=False)
    ring_dirs = np.cos(beta)[None, :, None] * radial[:, None, :] + np.sin(beta)[None, :, None] * z
    rings = [centres[i] + radius * ring_dirs[i] for i in range(len(centres))]
    start_cap: list[np.ndarray] = []
    end_cap: list[np.ndarray] = []
    poles: list[np.ndarray] = []
    if not closed:
        for end, sign in ((0, -1.0), (-1, 1.0)):
            tangent = centres[1] - centres[0] if end == 0 else centres[-1] - centres[-2]
            outward = sign * tangent / np.linalg.norm(tangent)
            cap = []
            for k in range(1, n_cap):
                gamma = k * (math.pi / 2) / n_cap
                along = centres[end] + radius * math.sin(gamma) * outward
                cap.append(along + radius * math.cos(gamma) * ring_dirs[end])
            poles.append(centres[end] + radius * outward)
            (start_cap if end == 0 else end_cap).extend(cap)
        start_cap.reverse()  # pole side first
    sequence = [*start_cap, *rings, *end_cap]
    verts = [np.asarray(v) for v in sequence]
    vertices = np.concatenate(verts)
    n_seq = len(sequence)
    faces = []
    b = np.arange(n_ring)
    b1 = (b + 1) % n_ring
    for i in range(n_seq - 1 + int(closed)):
        a0, a1 = i * n_ring, ((i + 1) % n_seq) * n_ring
        faces.append(np.stack([a0 + b, a1 + b, a1 + b1], 1))
        faces.append(np.stack([a0 + b, a1 + b1, a0 + b1], 1))
    if not closed:
        p0, p1 = len(vertices), len(vertices) + 1
        vertices = np.concatenate([vertices, poles[0][None], poles[1][None]])
        last = (n_seq - 1) * n_ring
        faces.append(np.stack([np.full(n_ring, p0), b, b1], 1))
        faces.append(np.stack([last + b, np.full(n_ring, p1), last + b1], 1))
    # process=False keeps the vertex order, which the piece indices below rely on; nothing needs merging
    mesh = trimesh.Trimesh(vertices, np.concatenate(faces), process=False)
    if mesh.volume < 0:
        mesh.invert()
    offset = len(start_cap)
    ring_index = [np.arange((offset + i) * n_ring, (offset + i + 1) * n_ring) for i in range(len(rings))]
    if not closed:
        ring_index[0] = np.concatenate([ring_index[0], np.arange(offset * n_ring), [p0]])
        tail = np.arange((offset + len(rings)) * n_ring, n_seq * n_ring)
        ring_index[-1] = np.concatenate([ring_index[-1], tail, [p1]])
    n = len(ring_index)
    stop = n if closed else n - 1
    pieces = []
    for start in range(0, stop, per_piece):
        group = [ring_index[(start + j) % n] for j in range(min(per_piece, stop - start) + 1)]
        pieces.append(vertices[np.concatenate(group)])
    return mesh, pieces


def _arc_frames(radius: float, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    radial = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], 1)
    return radius * radial, radial


def _hull_points(params: Mapping[str, float]) -> np.ndarray:
    rng = np.random.default_rng(int(params["seed"]))
    dirs = rng.normal(size=(int(params["num_points"]), 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    radii = rng.uniform(0.6, 1.0, size=(len(dirs), 1))  # some points inside the ellipsoid: irregular hulls
    return dirs * radii * np.array([params["x"], params["y"], params["z"]]) / 2


def _raw_shape(kind: str, p: Mapping[str, float]) -> tuple[trimesh.Trimesh, list[np.ndarray] | None]:
    """Mesh in the kind's construction frame, plus convex piece vertex sets when one hull is not enough."""
    if kind == "box":
        return trimesh.creation.box(extents=(p["x"], p["y"], p["z"])), None
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=3, radius=p["radius"]), None
    if kind == "cylinder":
        return trimesh.creation.cylinder(radius=p["radius"], height=p["height"], sections=64), None
    if kind == "capsule":
        return trimesh.creation.capsule(height=p["length"], radius=p["radius"], count=[32, 16]), None
    if kind == "cone":
        return trimesh.creation.cone(radius=p["radius"], height=p["height"], sections=64), None
    if kind == "torus":
        centres, radial = _arc_frames(p["major_radius"], np.linspace(0, 2 * math.pi, 64, endpoint=False))
        return _tube_mesh(centres, radial, p["minor_radius"], n_ring=24, closed=True, per_piece=4)
    if kind == "handle":
        half = p["arc_angle"] / 2
        n_pieces = max(3, math.ceil(p["arc_angle"] / (math.pi / 8)))
        centres, radial = _arc_frames(p["arc_radius"], np.linspace(-half, half, 4 * n_pieces + 1))
        return _tube_mesh(centres, radial, p["tube_radius"], n_ring=24, closed=False, per_piece=4)
    if kind == "convex_hull":
        return trimesh.convex.convex_hull(_hull_points(p)), None
    raise ValueError(f"unknown object kind {kind!r}")


# --------------------------------------------------------------------------------------------- analytic SDFs


def _segment_2d_distance(
    px: np.ndarray, pz: np.ndarray, a: tuple[float, float], b: tuple[float, float]
) -> np.ndarray:
    ax, az = a
    dx, dz = b[0] - ax, b[1] - az
    t = np.clip(((px - ax) * dx + (pz - az) * dz) / (dx * dx + dz * dz), 0.0, 1.0)
    return np.hypot(px - ax - t * dx, pz - az - t * dz)


def _raw_sdf(kind: str, p: Mapping[str, float]) -> SdfFn | None:
    """Exact signed distance in the construction frame of :func:`_raw_shape` (negative inside)."""
    if kind == "box":
        half = np.array([p["x"], p["y"], p["z"]]) / 2

        def box(x: np.ndarray) -> np.ndarray:
            q = np.abs(x) - half
            return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)

        return box
    if kind == "sphere":
        return lambda x: np.linalg.norm(x, axis=1) - p["radius"]
    if kind == "cylinder":
        r, hh = p["radius"], p["height"] / 2

        def cylinder(x: np.ndarray) -> np.ndarray:
            d = np.stack([np.hypot(x[:, 0], x[:, 1]) - r, np.abs(x[:, 2]) - hh], 1)
            return np.minimum(d.max(axis=1), 0.0) + np.linalg.norm(np.maximum(d, 0.0), axis=1)

        return cylinder
    if kind == "capsule":
        r, hl = p["radius"], p["length"] / 2
        return lambda x: np.hypot(np.hypot(x[:, 0], x[:, 1]), np.maximum(np.abs(x[:, 2]) - hl, 0.0)) - r
    if kind == "cone":
        r, h = p["radius"], p["height"]

        def cone(x: np.ndarray) -> np.ndarray:
            rho, z = np.hypot(x[:, 0], x[:, 1]), x[:, 2]
            dist = np.minimum(_segment_2d_distance(rho, z, (0.0, 0.0), (r, 0.0)),
                              _segment_2d_distance(rho, z, (r, 0.0), (0.0, h)))  # fmt: skip
            inside = (z >= 0.0) & (z <= h) & (rho <= r * (1.0 - z / h))
            return np.where(inside, -dist, dist)

        return cone
    if kind == "torus":
        big, small = p["major_radius"], p["minor_radius"]
        return lambda x: np.hypot(np.hypot(x[:, 0], x[:, 1]) - big, x[:, 2]) - small
    if kind == "handle":
        big, small, half = p["arc_radius"], p["tube_radius"], p["arc_angle"] / 2
        ends = big * np.array([[math.cos(half), math.sin(half), 0.0], [math.cos(half), -math.sin(half), 0.0]])

        def handle(x: np.ndarray) -> np.ndarray:
            # nearest point of the arc: straight out from the axis when within the arc's angles, else an end
            rho = np.hypot(x[:, 0], x[:, 1])
            on_arc = np.abs(np.arctan2(x[:, 1], x[:, 0])) <= half
            to_arc = np.hypot(rho - big, x[:, 2])
            to_end = np.minimum(np.linalg.norm(x - ends[0], axis=1), np.linalg.norm(x - ends[1], axis=1))
            return np.where(on_arc, to_arc, to_end) - small

        return handle
    return None


# --------------------------------------------------------------------------------------------- mesh SDF


class MeshSDF:
    """Exact signed distance to a watertight triangle mesh, metres, negative inside.

    Distances: trimesh's point-to-triangle closest points, restricted to faces a KD-tree over face centroids
    cannot rule out. Signs: the angle-weighted pseudo-normal of the closest face, edge or vertex (exact for a
    closed, consistently wound mesh). Build once per mesh; calls are read-only.
    """

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        if not mesh.is_watertight:
            raise ValueError("MeshSDF needs a watertight mesh (the inside must be defined)")
        self._triangles = np.asarray(mesh.triangles, dtype=np.float64)
        centroids = self._triangles.mean(axis=1)
        self._centroids = centroids
        self._radius = np.linalg.norm(self._triangles - centroids[:, None], axis=2).max(axis=1)
        self._max_radius = float(self._radius.max())
        self._tree = cKDTree(centroids)
        face_normals = np.asarray(mesh.face_normals)
        vertex_normals = np.zeros((len(mesh.vertices), 3))
        np.add.at(vertex_normals, mesh.faces, face_normals[:, None, :] * mesh.face_angles[:, :, None])
        edge_normals = np.zeros((len(mesh.edges_unique), 3))
        np.add.at(edge_normals, mesh.faces_unique_edges, face_normals[:, None, :])
        # Inside a convex mesh the distance is exactly the smallest distance to a face plane: no search.
        self._convex = bool(mesh.is_convex)
        self._plane_offset = np.einsum("ij,ij->i", face_normals, self._triangles[:, 0])
        self._faces = np.asarray(mesh.faces)
        self._face_edges = np.asarray(mesh.faces_unique_edges)
        self._face_normals = face_normals
        self._vertex_normals = vertex_normals
        self._edge_normals = edge_normals

    def _closest(self, points: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        closest = trimesh.triangles.closest_point(self._triangles[faces], points)
        return closest, np.linalg.norm(points - closest, axis=1)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed distances of (N, 3) points."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.empty(len(points))
        chunk = max(256, 2**21 // len(self._triangles))  # bounds the (chunk, faces) temporaries
        for start in range(0, len(points), chunk):
            out[start : start + chunk] = self._query(points[start : start + chunk])
        return out

    def _query(self, points: np.ndarray) -> np.ndarray:
        if not self._convex:
            return self._search(points)
        plane = (points @ self._face_normals.T - self._plane_offset).max(axis=1)
        out = plane.copy()
        outside = plane > 0
        if outside.any():
            out[outside] = self._search(points[outside])
        return out

    def _search(self, points: np.ndarray) -> np.ndarray:
        n = len(points)
        k = min(4, len(self._triangles))
        _, near = self._tree.query(points, k=k)
        near = near.reshape(n, k)
        _, d_near = self._closest(np.repeat(points, k, axis=0), near.ravel())
        bound = d_near.reshape(n, k).min(axis=1) * (1 + 1e-9) + 1e-12
        # every face within `bound` has its centroid within bound + its own radius
        balls = self._tree.query_ball_point(points, bound + self._max_radius, return_sorted=False)
        counts = np.fromiter((len(b) for b in balls), dtype=np.int64, count=n)
        face_idx = np.fromiter((f for b in balls for f in b), dtype=np.int64, count=int(counts.sum()))
        point_idx = np.repeat(np.arange(n), counts)
        gap = np.linalg.norm(points[point_idx] - self._centroids[face_idx], axis=1) - self._radius[face_idx]
        keep = gap <= bound[point_idx]
        point_idx, face_idx = point_idx[keep], face_idx[keep]
        closest, dist = self._closest(points[point_idx], face_idx)
        order = np.lexsort((dist, point_idx))
        _, first = np.unique(point_idx[order], return_index=True)
        best = order[first]
        face, closest, dist = face_idx[best], closest[best], dist[best]
        return np.where(self._side(points, face, closest) < 0, -dist, dist)

    def _side(self, points: np.ndarray, face: np.ndarray, closest: np.ndarray) -> np.ndarray:
        bary = trimesh.triangles.points_to_barycentric(self._triangles[face], closest)
        on_zero = bary < 1e-7
        n_zero = on_zero.sum(axis=1)
        normal = self._face_normals[face].copy()
        edge_rows = np.flatnonzero(n_zero == 1)
        if len(edge_rows):
            opposite = np.argmax(on_zero[edge_rows], axis=1)  # the vertex the edge does not touch
            edges = self._face_edges[face[edge_rows], (opposite + 1) % 3]
            normal[edge_rows] = self._edge_normals[edges]
        vertex_rows = np.flatnonzero(n_zero >= 2)
        if len(vertex_rows):
            corner = np.argmax(bary[vertex_rows], axis=1)
            normal[vertex_rows] = self._vertex_normals[self._faces[face[vertex_rows], corner]]
        return np.einsum("ij,ij->i", points - closest, normal)


def mesh_signed_distance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """(N,) signed distance, metres, negative inside; builds a :class:`MeshSDF` (keep one to query often)."""
    return MeshSDF(mesh)(points)


# --------------------------------------------------------------------------------------------- the object


@dataclass(frozen=True)
class _Built:
    mesh: trimesh.Trimesh  # centred at the centre of mass and scaled to metres
    factor: float  # metres per construction unit
    com: np.ndarray  # centre of mass in the construction frame
    pieces: tuple[np.ndarray, ...]  # convex-piece vertices in the object frame (empty: the mesh is one piece)


def _checked_params(kind: str, params: Mapping[str, Any]) -> dict[str, float]:
    """The kind's params as plain numbers in a fixed order, or a ValueError saying what is wrong."""
    if kind not in KINDS:
        raise ValueError(f"unknown object kind {kind!r}; expected one of {', '.join(KINDS)}")
    expected = _PARAM_NAMES[kind]
    if set(params) != set(expected):
        raise ValueError(f"{kind} needs params {list(expected)}, got {sorted(params)}")
    out: dict[str, float] = {}
    for name in expected:
        value = params[name]
        if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
            raise ValueError(f"{kind} param {name!r} must be a number, got {value!r}")
        number = float(value)
        if not math.isfinite(number) or (number <= 0 and name != "seed"):
            raise ValueError(f"{kind} param {name!r} must be a positive number, got {value!r}")
        out[name] = int(number) if name in ("seed", "num_points") and number.is_integer() else number
    if kind == "torus" and out["minor_radius"] >= out["major_radius"]:
        raise ValueError("torus minor_radius must be smaller than major_radius")
    if kind == "handle":
        if out["tube_radius"] >= out["arc_radius"]:
            raise ValueError("handle tube_radius must be smaller than arc_radius")
        if out["arc_angle"] > _MAX_HANDLE_ANGLE:
            raise ValueError(f"handle arc_angle must be at most {_MAX_HANDLE_ANGLE:.4f} rad")
    if kind == "convex_hull":
        if not isinstance(out["seed"], int) or out["seed"] < 0:
            raise ValueError("convex_hull seed must be a non-negative integer")
        if not isinstance(out["num_points"], int) or out["num_points"] < 4:
            raise ValueError("convex_hull num_points must be an integer >= 4")
    return out


@dataclass(frozen=True)
class ProceduralObject:
    """A procedural rigid object (see the module docstring for kinds and frames).

    Attributes:
        kind: one of :data:`KINDS`.
        params: the kind's shape parameters (lengths are proportions, angles radians); read-only.
        scale: largest bounding-box extent of the object, metres.
        mass: kg (Dexonomy's default 0.1).
    """

    kind: str
    params: Mapping[str, float]
    scale: float
    mass: float = DEFAULT_MASS

    def __post_init__(self) -> None:
        params = _checked_params(self.kind, self.params)
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"scale must be a positive length in metres, got {self.scale!r}")
        if not (math.isfinite(self.mass) and self.mass > 0):
            raise ValueError(f"mass must be positive, got {self.mass!r}")
        object.__setattr__(self, "params", MappingProxyType(params))
        object.__setattr__(self, "scale", float(self.scale))
        object.__setattr__(self, "mass", float(self.mass))

    def __hash__(self) -> int:
        return hash((self.kind, tuple(self.params.items()), self.scale, self.mass))

    def __reduce__(self) -> tuple[Any, ...]:  # for worker processes: rebuild from the description, no caches
        return (ProceduralObject, (self.kind, dict(self.params), self.scale, self.mass))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description; ``ProceduralObject(**d)`` rebuilds it."""
        return {"kind": self.kind, "params": dict(self.params), "scale": self.scale, "mass": self.mass}

    # ---- geometry

    @cached_property
    def _built(self) -> _Built:
        raw, raw_pieces = _raw_shape(self.kind, self.params)
        if self.kind == "convex_hull":
            # A random hull has no natural axes: use its principal axes, so the inertia tensor is diagonal and
            # PyBullet's body frame (its inertial frame) is the object frame.
            raw.apply_transform(raw.principal_inertia_transform)
        com = np.asarray(raw.center_mass, dtype=np.float64)
        factor = self.scale / float(raw.extents.max())
        mesh = raw.copy()
        mesh.apply_translation(-com)
        mesh.apply_scale(factor)
        pieces = tuple((v - com) * factor for v in raw_pieces) if raw_pieces else ()
        return _Built(mesh, factor, com, pieces)

    @cached_property
    def _mesh_sdf(self) -> MeshSDF:
        return MeshSDF(self._built.mesh)

    def mesh(self) -> trimesh.Trimesh:
        """A watertight mesh in the object frame (origin at the centre of mass), metres; a fresh copy."""
        return self._built.mesh.copy()

    @property
    def volume(self) -> float:
        """m^3, of the mesh."""
        return float(self._built.mesh.volume)

    def inertia(self) -> np.ndarray:
        """(3, 3) inertia tensor about the centre of mass, kg m^2, for uniform density."""
        mesh = self._built.mesh
        tensor = np.asarray(mesh.moment_inertia) * (self.mass / float(mesh.volume))
        # Every kind is built along its principal axes, so off-diagonal terms are round-off; they must be
        # exact zeros, or PyBullet rotates the body frame onto the eigenvectors of a near-isotropic tensor.
        off = ~np.eye(3, dtype=bool)
        tensor[off & (np.abs(tensor) < 1e-9 * np.trace(tensor))] = 0.0
        return tensor

    @property
    def has_analytic_sdf(self) -> bool:
        return self.kind in ANALYTIC_SDF_KINDS

    def signed_distance(
        self, points: np.ndarray, method: Literal["auto", "analytic", "mesh"] = "auto"
    ) -> np.ndarray:
        """(N,) signed distance of object-frame points, metres, negative inside.

        ``auto`` uses the analytic distance when the kind has one (it is exact for the ideal shape, which the
        mesh approximates within a fraction of a millimetre) and the mesh distance otherwise.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if method == "mesh" or (method == "auto" and not self.has_analytic_sdf):
            return self._mesh_sdf(points)
        if method not in ("auto", "analytic"):
            raise ValueError(f"method must be auto, analytic or mesh, got {method!r}")
        raw = _raw_sdf(self.kind, self.params)
        if raw is None:
            raise ValueError(f"{self.kind} has no analytic signed distance; use method='mesh'")
        built = self._built
        return raw(points / built.factor + built.com) * built.factor

    def sample_surface(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``n`` area-uniform surface points (n, 3) and outward unit normals (n, 3), object frame.

        For kinds with an analytic distance the points are moved onto the ideal surface and the normals are
        its gradient; otherwise they lie on the mesh with its face normals.
        """
        mesh = self._built.mesh
        areas = np.asarray(mesh.area_faces)
        faces = rng.choice(len(areas), size=n, p=areas / areas.sum())
        r1, r2 = rng.random(n), rng.random(n)
        s = np.sqrt(r1)[:, None]
        tri = mesh.triangles[faces]
        points = (1 - s) * tri[:, 0] + s * (1 - r2[:, None]) * tri[:, 1] + s * r2[:, None] * tri[:, 2]
        if not self.has_analytic_sdf:
            return points, np.asarray(mesh.face_normals)[faces].copy()
        normals = self._sdf_gradient(points)
        points = points - self.signed_distance(points)[:, None] * normals
        return points, normals

    def _sdf_gradient(self, points: np.ndarray) -> np.ndarray:
        h = 1e-6 * max(self.scale, 1e-3)  # central differences: exact enough, and nothing to derive by hand
        grad = np.empty_like(points)
        for axis in range(3):
            step = np.zeros(3)
            step[axis] = h
            grad[:, axis] = self.signed_distance(points + step) - self.signed_distance(points - step)
        return grad / np.linalg.norm(grad, axis=1, keepdims=True)

    # ---- URDF and PyBullet

    def _primitive_xml(self) -> str | None:
        p, f = self.params, self._built.factor
        if self.kind == "box":
            return f'<box size="{p["x"] * f:.9g} {p["y"] * f:.9g} {p["z"] * f:.9g}"/>'
        if self.kind == "sphere":
            return f'<sphere radius="{p["radius"] * f:.9g}"/>'
        if self.kind == "cylinder":
            return f'<cylinder radius="{p["radius"] * f:.9g}" length="{p["height"] * f:.9g}"/>'
        if self.kind == "capsule":
            return f'<capsule radius="{p["radius"] * f:.9g}" length="{p["length"] * f:.9g}"/>'
        return None

    def _mesh_files(self, cache_dir: Path) -> tuple[Path, Path]:
        """(collision, visual) OBJ files: convex pieces, and the full mesh."""
        built = self._built
        if built.pieces:
            hulls = [trimesh.convex.convex_hull(v) for v in built.pieces]
            collision = _obj_text([(h.vertices, h.faces) for h in hulls])
        else:
            collision = _obj_text([(built.mesh.vertices, built.mesh.faces)])
        visual = _obj_text([(built.mesh.vertices, built.mesh.faces)])
        return _cached_file(cache_dir, f"{self.kind}_collision", ".obj", collision), _cached_file(
            cache_dir, f"{self.kind}_visual", ".obj", visual
        )

    def to_urdf_text(
        self,
        cache_dir: str | Path | None = None,
        *,
        lateral_friction: float = 1.0,
        spinning_friction: float = 0.005,
        rgba: tuple[float, float, float, float] = (0.8, 0.45, 0.2, 1.0),
    ) -> str:
        """URDF for one free rigid body in the object frame.

        Box, cylinder, sphere and capsule use the URDF primitive. Other kinds use a convex mesh (a torus or
        handle as several convex pieces, so the hole stays open); the OBJ files are written atomically into
        ``cache_dir`` (default :func:`default_cache_dir`) under names derived from their content.
        """
        primitive = self._primitive_xml()
        if primitive is None:
            collision_file, visual_file = self._mesh_files(
                Path(cache_dir) if cache_dir else default_cache_dir()
            )
            collision_geom = f'<mesh filename="{collision_file}" scale="1 1 1"/>'
            visual_geom = f'<mesh filename="{visual_file}" scale="1 1 1"/>'
        else:
            collision_geom = visual_geom = primitive
        origin = -self._built.com * self._built.factor  # the primitive's centre in the object frame (~0)
        origin_xml = f'<origin xyz="{origin[0]:.9g} {origin[1]:.9g} {origin[2]:.9g}" rpy="0 0 0"/>'
        if primitive is None:
            origin_xml = '<origin xyz="0 0 0" rpy="0 0 0"/>'
        i = self.inertia()
        colour = " ".join(f"{c:.9g}" for c in rgba)
        return "\n".join(
            [
                '<?xml version="1.0"?>',
                f'<robot name="object_{self.kind}">',
                '  <link name="object">',
                "    <contact>",
                f'      <lateral_friction value="{lateral_friction:.9g}"/>',
                f'      <spinning_friction value="{spinning_friction:.9g}"/>',
                '      <rolling_friction value="0"/>',
                "      <friction_anchor/>",
                "    </contact>",
                "    <inertial>",
                '      <origin xyz="0 0 0" rpy="0 0 0"/>',
                f'      <mass value="{self.mass:.9g}"/>',
                f'      <inertia ixx="{i[0, 0]:.9g}" ixy="{i[0, 1]:.9g}" ixz="{i[0, 2]:.9g}" '
                f'iyy="{i[1, 1]:.9g}" iyz="{i[1, 2]:.9g}" izz="{i[2, 2]:.9g}"/>',
                "    </inertial>",
                "    <visual>",
                f"      {origin_xml}",
                f"      <geometry>{visual_geom}</geometry>",
                f'      <material name="object"><color rgba="{colour}"/></material>',
                "    </visual>",
                "    <collision>",
                f"      {origin_xml}",
                f"      <geometry>{collision_geom}</geometry>",
                "    </collision>",
                "  </link>",
                "</robot>",
                "",
            ]
        )

    def load_pybullet(
        self,
        client: Any,
        position: Sequence[float] = (0.0, 0.0, 0.0),
        quat_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
        *,
        cache_dir: str | Path | None = None,
        fixed_base: bool = False,
    ) -> int:
        """Load into a PyBullet client (a ``BulletClient``); returns the body id.

        The body's base frame is the object frame (centre of mass, principal axes), so
        ``getBasePositionAndOrientation`` reports exactly the pose given here.
        """
        cache = Path(cache_dir) if cache_dir else default_cache_dir()
        urdf = _cached_file(cache, f"object_{self.kind}", ".urdf", self.to_urdf_text(cache))
        return int(
            client.loadURDF(
                str(urdf),
                basePosition=list(position),
                baseOrientation=list(quat_xyzw),
                useFixedBase=fixed_base,
                flags=client.URDF_USE_INERTIA_FROM_FILE,
            )
        )


# --------------------------------------------------------------------------------------------- files


def default_cache_dir() -> Path:
    """Where generated object files go unless a caller names a folder: ``<tmp>/dexcraft_pb/objects``."""
    return Path(tempfile.gettempdir()) / "dexcraft_pb" / "objects"


def _obj_text(parts: list[tuple[np.ndarray, np.ndarray]]) -> str:
    """Wavefront OBJ with one ``o`` group per part; PyBullet turns each group into its own convex shape."""
    lines, offset = [], 1
    for k, (vertices, faces) in enumerate(parts):
        lines.append(f"o part{k}")
        lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in np.asarray(vertices)]
        lines += [f"f {a + offset} {b + offset} {c + offset}" for a, b, c in np.asarray(faces)]
        offset += len(vertices)
    return "\n".join(lines) + "\n"


def _cached_file(cache_dir: Path, stem: str, suffix: str, text: str) -> Path:
    digest = hashlib.sha256(text.encode()).hexdigest()[:20]
    path = cache_dir.resolve() / f"{stem}_{digest}{suffix}"  # absolute: URDFs name their meshes by path
    if not path.exists():  # same name, same content: a concurrent writer's file is as good as ours
        write_atomic(path, text)
    return path


# --------------------------------------------------------------------------------------------- sampling


def sample_params(kind: str, rng: np.random.Generator) -> dict[str, float]:
    """Random proportions for ``kind`` (graspable shapes: no needles, no paper-thin plates)."""
    u = rng.uniform
    if kind == "box":
        return {"x": u(0.3, 1.0), "y": u(0.3, 1.0), "z": u(0.3, 1.0)}
    if kind == "sphere":
        return {"radius": 0.5}
    if kind == "cylinder":
        return {"radius": u(0.15, 0.5), "height": u(0.4, 1.0)}
    if kind == "capsule":
        return {"radius": u(0.1, 0.3), "length": u(0.3, 1.0)}
    if kind == "cone":
        return {"radius": u(0.2, 0.5), "height": u(0.4, 1.0)}
    if kind == "torus":
        return {"major_radius": 1.0, "minor_radius": u(0.15, 0.4)}
    if kind == "handle":
        return {"arc_radius": 1.0, "tube_radius": u(0.12, 0.3), "arc_angle": u(0.5 * math.pi, 1.4 * math.pi)}
    if kind == "convex_hull":
        return {
            "seed": int(rng.integers(0, 2**31 - 1)),
            "num_points": int(rng.integers(8, 25)),
            "x": u(0.4, 1.0),
            "y": u(0.4, 1.0),
            "z": u(0.4, 1.0),
        }
    raise ValueError(f"unknown object kind {kind!r}; expected one of {', '.join(KINDS)}")


def sample_objects(
    n: int,
    rng: np.random.Generator,
    scales: Sequence[float] = DEFAULT_SCALES,
    kinds: Sequence[str] = KINDS,
    mass: float = DEFAULT_MASS,
) -> list[ProceduralObject]:
    """``n`` objects: kinds in turn (so every kind appears once n >= len(kinds)), each with random proportions
    and a scale drawn from ``scales`` (metres, largest extent). The same generator state gives the same
    list."""
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if not scales or any(s <= 0 for s in scales):
        raise ValueError(f"scales must be positive lengths in metres, got {list(scales)}")
    for kind in kinds:
        if kind not in KINDS:
            raise ValueError(f"unknown object kind {kind!r}; expected one of {', '.join(KINDS)}")
    out = []
    for i in range(n):
        kind = kinds[i % len(kinds)]
        params = sample_params(kind, rng)
        scale = float(scales[int(rng.integers(len(scales)))])
        out.append(ProceduralObject(kind, params, scale, mass))
    return out
