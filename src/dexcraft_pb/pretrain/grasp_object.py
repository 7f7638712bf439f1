"""The object a grasp holds, as a trajectory simulates it: :class:`GraspObject` (procedural or a mesh file).

Either a :class:`~dexcraft_pb.pretrain.objects.ProceduralObject` (loaded with exact primitive shapes where
PyBullet has them) or a Dexonomy object mesh re-centred on its centre of mass and written, named by content,
into a cache folder; the generator copies used meshes into the dataset folder, so a dataset is self-contained.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pybullet
import trimesh
from pybullet_utils.bullet_client import BulletClient

from dexcraft_pb.io import write_atomic
from dexcraft_pb.pretrain.grasp_record import GraspRecord
from dexcraft_pb.pretrain.objects import PRIMITIVE_KINDS, ProceduralObject
from dexcraft_pb.sim.pose import Pose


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
