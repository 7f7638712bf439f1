"""Procedural objects for the built-in grasp synthesizer: kinds, proportions, meshes, surface samples, bodies.

A :class:`ProceduralObject` is a shape kind, its proportions (``params``) and a ``scale``: the largest
bounding-box extent of the object in metres (a hand grasps things of about 2-12 cm). Only the ratios of the
length parameters matter; angles are radians. Every object lives in its centre-of-mass frame: the mesh, the
signed distance, the surface samples and the PyBullet body all share that frame.

Kinds: ``box``, ``cylinder`` (axis z), ``sphere``, ``capsule`` (axis z), ``cone`` (axis z, apex up),
``torus`` (axis z), ``handle`` (a torus segment with round ends, in the xy-plane) and ``convex_hull`` (random
points in an ellipsoid, along its principal axes). All but ``convex_hull`` have an exact analytic signed
distance; every kind has the mesh one (both in :mod:`~dexcraft_pb.pretrain.sdf`, with their measured speeds).
The kinds' raw meshes are built by :mod:`~dexcraft_pb.pretrain.object_meshes`.
"""

from __future__ import annotations

import hashlib
import math
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

import numpy as np
import trimesh

from dexcraft_pb.io import write_atomic
from dexcraft_pb.pretrain.grasp_record import DEFAULT_OBJECT_MASS
from dexcraft_pb.pretrain.object_meshes import construction_mesh
from dexcraft_pb.pretrain.sdf import ANALYTIC_SDF_KINDS, NUMPY_OPS, MeshSDF, object_frame_sdf

KINDS: tuple[str, ...] = ("box", "cylinder", "sphere", "capsule", "cone", "torus", "handle", "convex_hull")
PRIMITIVE_KINDS: tuple[str, ...] = ("box", "cylinder", "sphere", "capsule")  # URDF/PyBullet has these shapes
DEFAULT_SCALES: tuple[float, ...] = (0.02, 0.04, 0.06, 0.08, 0.10, 0.12)  # metres, largest extent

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
    mass: float = DEFAULT_OBJECT_MASS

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
        raw, raw_pieces = construction_mesh(self.kind, self.params)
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
    def construction_frame(self) -> tuple[float, np.ndarray]:
        """(metres per construction unit, centre of mass in construction units).

        The object frame is the kind's construction frame (:mod:`~dexcraft_pb.pretrain.object_meshes`, where the
        analytic distances are written) shifted to the centre of mass and scaled by the first number.
        """
        return self._built.factor, self._built.com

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
        factor, com = self.construction_frame
        sdf = object_frame_sdf(self.kind, self.params, factor, com, NUMPY_OPS)
        if sdf is None:
            raise ValueError(f"{self.kind} has no analytic signed distance; use method='mesh'")
        return sdf(points)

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
    mass: float = DEFAULT_OBJECT_MASS,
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
