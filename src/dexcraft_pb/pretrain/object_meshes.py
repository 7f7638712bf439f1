"""Meshes of the procedural object kinds in each kind's construction frame (before centring and scaling).

:func:`construction_mesh` builds the watertight mesh of a kind from its proportions, plus the vertex sets of its
convex pieces where one hull is not enough (a torus or a handle, so the hole stays open in PyBullet).
:class:`~dexcraft_pb.pretrain.objects.ProceduralObject` centres and scales the result into its object frame; the
analytic distances of :mod:`~dexcraft_pb.pretrain.sdf` are written in the same construction frame.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import trimesh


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


def construction_mesh(kind: str, p: Mapping[str, float]) -> tuple[trimesh.Trimesh, list[np.ndarray] | None]:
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
