"""Signed distances of the procedural objects, one home for numpy and torch users: analytic, mesh and sampled.

Metres, negative inside, in the object frame (the centre-of-mass frame of
:class:`~dexcraft_pb.pretrain.objects.ProceduralObject`).

- Analytic (every kind but ``convex_hull``, :data:`ANALYTIC_SDF_KINDS`): each formula is written once
  (:func:`analytic_sdf`, in the kind's construction frame) over :class:`ArrayOps`, and runs on numpy arrays
  (:data:`NUMPY_OPS`: exact, for ``ProceduralObject.signed_distance`` and surface sampling) or torch tensors
  (:func:`torch_ops`: norms clamped so the gradient stays finite at the origin, for the grasp optimiser).
- :class:`MeshSDF`: exact distance to any watertight triangle mesh (numpy).
- :func:`torch_sdf`: an object's differentiable distance for the synthesizer: analytic where the kind has one,
  the hull's face planes for ``convex_hull``, a sampled-surface nearest-point distance
  (:func:`sampled_surface_sdf`) for anything else; :func:`sdf_normals` takes its gradient directions.

Measured speed (one core, Xeon CI-class machine, 1e4 points uniform in a cube 1.5x the object's extent;
near-surface points are about 2x faster for the mesh method):

- analytic, numpy: 1e7-4e7 points/s. This is what an optimiser should call.
- :class:`MeshSDF`: 5e3-1.5e5 points/s (slowest for meshes with long sliver faces such as trimesh's cylinder and
  capsule sides; fastest for small convex hulls), after 2-9 ms of set-up. Exact: trimesh's point-to-triangle
  closest points over the faces a KD-tree cannot rule out, signs from angle-weighted pseudo-normals, and the
  face planes alone for points inside a convex mesh.
- trimesh itself: ``trimesh.proximity.signed_distance`` needs the ``rtree`` package, which the pinned stack
  does not include; its brute-force ``closest_point_naive`` gives 1e3-1.4e4 points/s, unsigned.

torch is imported only by the torch functions, so numpy users do not load it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh
from scipy.spatial import cKDTree

if TYPE_CHECKING:
    import torch

    from dexcraft_pb.pretrain.objects import ProceduralObject

# The kinds :func:`analytic_sdf` has a formula for (in the order of ``objects.KINDS``).
ANALYTIC_SDF_KINDS: tuple[str, ...] = ("box", "cylinder", "sphere", "capsule", "cone", "torus", "handle")

SdfFn = Callable[[np.ndarray], np.ndarray]
TorchSDF = Callable[["torch.Tensor"], "torch.Tensor"]


# --------------------------------------------------------------------------------------------- array libraries


@dataclass(frozen=True)
class ArrayOps:
    """The operations the analytic distances are written in, bound to one array library.

    Attributes:
        constant: an array from Python numbers or a numpy array (torch: its default dtype for numbers).
        like: a constant in the dtype of the points.
        norm: Euclidean norm over the last axis.
        hypot: sqrt(a^2 + b^2).
        relu: max(v, 0); negative_part: min(v, 0).
        max_last: the largest entry along the last axis; stack_last: stack along a new last axis.
        clip_unit: clip into [0, 1].
    """

    constant: Callable[[Any], Any]
    like: Callable[[Any, Any], Any]
    norm: Callable[[Any], Any]
    hypot: Callable[[Any, Any], Any]
    relu: Callable[[Any], Any]
    negative_part: Callable[[Any], Any]
    max_last: Callable[[Any], Any]
    stack_last: Callable[[Sequence[Any]], Any]
    clip_unit: Callable[[Any], Any]
    minimum: Callable[[Any, Any], Any]
    where: Callable[[Any, Any, Any], Any]
    abs: Callable[[Any], Any]
    atan2: Callable[[Any, Any], Any]


NUMPY_OPS = ArrayOps(
    constant=np.array,
    like=lambda value, _points: value,
    norm=lambda v: np.linalg.norm(v, axis=-1),
    hypot=np.hypot,
    relu=lambda v: np.maximum(v, 0.0),
    negative_part=lambda v: np.minimum(v, 0.0),
    max_last=lambda v: v.max(axis=-1),
    stack_last=lambda values: np.stack(values, -1),
    clip_unit=lambda v: np.clip(v, 0.0, 1.0),
    minimum=np.minimum,
    where=np.where,
    abs=np.abs,
    atan2=np.arctan2,
)


def torch_norm(v: torch.Tensor) -> torch.Tensor:
    """Euclidean norm over the last axis, with a finite gradient at the origin (where the norm has none)."""
    return (v * v).sum(-1).clamp(min=1e-18).sqrt()


def torch_hypot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """sqrt(a^2 + b^2) with a finite gradient at 0."""
    return (a * a + b * b).clamp(min=1e-18).sqrt()


def torch_ops() -> ArrayOps:
    """The torch binding of :class:`ArrayOps` (differentiable; norms clamped as :func:`torch_norm`)."""
    import torch

    return ArrayOps(
        constant=torch.tensor,
        like=lambda value, points: value.to(points.dtype),
        norm=torch_norm,
        hypot=torch_hypot,
        relu=torch.relu,
        negative_part=lambda v: torch.clamp(v, max=0.0),
        max_last=lambda v: v.max(-1).values,
        stack_last=lambda values: torch.stack(values, -1),
        clip_unit=lambda v: torch.clamp(v, 0.0, 1.0),
        minimum=torch.minimum,
        where=torch.where,
        abs=torch.abs,
        atan2=torch.atan2,
    )


# --------------------------------------------------------------------------------------------- analytic SDFs


def _segment_2d_distance(ops: ArrayOps, px: Any, pz: Any, a: tuple[float, float], b: tuple[float, float]) -> Any:
    ax, az = a
    dx, dz = b[0] - ax, b[1] - az
    t = ops.clip_unit(((px - ax) * dx + (pz - az) * dz) / (dx * dx + dz * dz))
    return ops.hypot(px - ax - t * dx, pz - az - t * dz)


def analytic_sdf(kind: str, p: Mapping[str, float], ops: ArrayOps = NUMPY_OPS) -> Callable[[Any], Any] | None:
    """Exact signed distance of (..., 3) points in the kind's construction frame (the frame
    ``objects`` builds the shape in), negative inside; None for a kind without a formula."""
    if kind == "box":
        half = ops.constant([p["x"], p["y"], p["z"]]) / 2

        def box(x: Any) -> Any:
            q = ops.abs(x) - ops.like(half, x)
            return ops.norm(ops.relu(q)) + ops.negative_part(ops.max_last(q))

        return box
    if kind == "sphere":
        return lambda x: ops.norm(x) - p["radius"]
    if kind == "cylinder":
        r, hh = p["radius"], p["height"] / 2

        def cylinder(x: Any) -> Any:
            d = ops.stack_last([ops.hypot(x[..., 0], x[..., 1]) - r, ops.abs(x[..., 2]) - hh])
            return ops.negative_part(ops.max_last(d)) + ops.norm(ops.relu(d))

        return cylinder
    if kind == "capsule":
        r, hl = p["radius"], p["length"] / 2
        return lambda x: ops.hypot(ops.hypot(x[..., 0], x[..., 1]), ops.relu(ops.abs(x[..., 2]) - hl)) - r
    if kind == "cone":
        r, h = p["radius"], p["height"]

        def cone(x: Any) -> Any:
            rho, z = ops.hypot(x[..., 0], x[..., 1]), x[..., 2]
            dist = ops.minimum(_segment_2d_distance(ops, rho, z, (0.0, 0.0), (r, 0.0)),
                               _segment_2d_distance(ops, rho, z, (r, 0.0), (0.0, h)))
            inside = (z >= 0.0) & (z <= h) & (rho <= r * (1.0 - z / h))
            return ops.where(inside, -dist, dist)

        return cone
    if kind == "torus":
        big, small = p["major_radius"], p["minor_radius"]
        return lambda x: ops.hypot(ops.hypot(x[..., 0], x[..., 1]) - big, x[..., 2]) - small
    if kind == "handle":
        big, small, half = p["arc_radius"], p["tube_radius"], p["arc_angle"] / 2
        ends = ops.constant([[math.cos(half), math.sin(half), 0.0], [math.cos(half), -math.sin(half), 0.0]]) * big

        def handle(x: Any) -> Any:
            # nearest point of the arc: straight out from the axis when within the arc's angles, else an end
            rho = ops.hypot(x[..., 0], x[..., 1])
            on_arc = ops.abs(ops.atan2(x[..., 1], x[..., 0])) <= half
            to_arc = ops.hypot(rho - big, x[..., 2])
            e = ops.like(ends, x)
            to_end = ops.minimum(ops.norm(x - e[0]), ops.norm(x - e[1]))
            return ops.where(on_arc, to_arc, to_end) - small

        return handle
    return None


def object_frame_sdf(kind: str, params: Mapping[str, float], factor: float, com: np.ndarray,
                     ops: ArrayOps = NUMPY_OPS) -> Callable[[Any], Any] | None:
    """:func:`analytic_sdf` in the object frame: the construction frame shifted to the centre of mass ``com``
    (construction units) and scaled by ``factor`` (metres per construction unit)."""
    raw = analytic_sdf(kind, params, ops)
    if raw is None:
        return None
    centre = ops.constant(com)

    def sdf(x: Any) -> Any:
        return raw(x / factor + ops.like(centre, x)) * factor

    return sdf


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


# --------------------------------------------------------------------------------------------- torch, per object


def sampled_surface_sdf(obj: ProceduralObject, n_points: int = 4096, seed: int = 0) -> TorchSDF:
    """Signed distance to the nearest of ``n_points`` surface samples, the sign from that sample's normal.

    Approximate (within about the sample spacing near the surface) but works for any object.
    """
    import torch

    points, normals = obj.sample_surface(n_points, np.random.default_rng(seed))
    pts = torch.as_tensor(points, dtype=torch.float64)
    nrm = torch.as_tensor(normals, dtype=torch.float64)

    def sdf(x: torch.Tensor) -> torch.Tensor:
        flat = x.reshape(-1, 3)
        p, n = pts.to(x.dtype), nrm.to(x.dtype)
        nearest = torch.cdist(flat.detach(), p).argmin(dim=1)
        offset = flat - p[nearest]
        sign = torch.sign((offset * n[nearest]).sum(-1))
        return (sign * torch_norm(offset)).reshape(x.shape[:-1])

    return sdf


def torch_sdf(obj: ProceduralObject) -> TorchSDF:
    """A differentiable signed distance of ``obj`` in its object frame: (..., 3) points -> (...), metres.

    Exact for the analytic kinds; for ``convex_hull`` the largest face-plane distance of the hull (exact inside
    and on the faces, a slight underestimate off the edges outside); otherwise :func:`sampled_surface_sdf`.
    """
    import torch

    factor, com = obj.construction_frame
    analytic = object_frame_sdf(obj.kind, obj.params, factor, com, torch_ops())
    if analytic is not None:
        return analytic
    if obj.kind == "convex_hull":
        mesh = obj.mesh()
        normals = torch.tensor(np.array(mesh.face_normals))
        offsets = torch.tensor(np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles[:, 0]))

        def planes(x: torch.Tensor) -> torch.Tensor:
            return (x @ normals.to(x.dtype).T - offsets.to(x.dtype)).max(-1).values

        return planes
    return sampled_surface_sdf(obj)


def sdf_normals(sdf: TorchSDF, x: torch.Tensor, step: float = 1e-4) -> torch.Tensor:
    """Unit outward normals (gradient directions) at points (..., 3), by central differences.

    Differences rather than autograd: they stay differentiable with respect to ``x`` for the force-closure
    term without second-order graphs, and they work for every distance function here.
    """
    import torch

    eye = torch.eye(3, dtype=x.dtype) * step
    grads = [(sdf(x + eye[i]) - sdf(x - eye[i])) for i in range(3)]
    g = torch.stack(grads, -1)
    return g / torch_norm(g)[..., None]
