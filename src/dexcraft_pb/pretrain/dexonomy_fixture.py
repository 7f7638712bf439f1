"""A writer of small Dexonomy-format datasets: test and demo fixtures that :mod:`~dexcraft_pb.pretrain.dexonomy` reads.

The grasps are plausible, not physical (random palm orientation facing the object, fingers closing over the
pregrasp rows); they exercise the file layouts, not the physics filter.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from dexcraft_pb.io import write_atomic
from dexcraft_pb.pretrain.grasp_record import NUM_SHADOW_JOINTS, SHADOW_JOINT_LIMITS
from dexcraft_pb.pretrain.grasp_types import GRASP_TYPES
from dexcraft_pb.sim.pose import quat_wxyz_to_xyzw


def _random_quat_wxyz(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def _fixture_hand(
    rng: np.random.Generator, object_centre: np.ndarray, k_pregrasp: int
) -> dict[str, np.ndarray]:
    """Plausible pregrasp/grasp/squeeze qpos: palm (root -y) facing the object, fingers closing over time."""
    lo, hi = np.array(SHADOW_JOINT_LIMITS).T
    quat_wxyz = _random_quat_wxyz(rng)
    rot = Rotation.from_quat(quat_wxyz_to_xyzw(quat_wxyz)).as_matrix()
    palm_normal = -rot[:, 1]  # palm contact side of the root frame, in world
    grasp_joints = lo + (hi - lo) * rng.uniform(0.3, 0.6, size=NUM_SHADOW_JOINTS)
    squeeze_joints = np.clip(grasp_joints + 0.05 * (hi - lo), lo, hi)
    open_joints = lo + (hi - lo) * 0.1
    grasp_pos = object_centre - 0.06 * palm_normal - 0.05 * rot[:, 2]
    rows = []
    for i in range(k_pregrasp):  # farthest first, as Dexonomy stores them
        t = i / max(k_pregrasp, 1)
        pos = grasp_pos - (0.04 * (1.0 - t)) * palm_normal
        joints = open_joints + t * (grasp_joints - open_joints)
        rows.append(np.concatenate([pos, quat_wxyz, joints]))
    grasp = np.concatenate([grasp_pos, quat_wxyz, grasp_joints])
    squeeze = np.concatenate([grasp_pos, quat_wxyz, squeeze_joints])
    as32 = np.float32
    return {
        "pregrasp_qpos": np.array(rows, dtype=as32),
        "grasp_qpos": grasp.astype(as32)[None],
        "squeeze_qpos": squeeze.astype(as32)[None],
    }


def write_dexonomy_fixture(
    directory: str | os.PathLike[str], n: int = 4, seed: int = 0, version: int = 2
) -> list[Path]:
    """Write a tiny Dexonomy-format dataset and return its grasp files (sorted).

    Layout (paths in the files are relative, as in Dexonomy's releases)::

        directory/object/fixture_cylinder/mesh/simplified.obj              unit-size mesh (trimesh)
        directory/object/fixture_cylinder/scene_cfg/floating/scale008.npy  scene cfg dict
        directory/grasp/<tmpl_name>/fixture_cylinder/floating/scale008_<i>.npy

    Grasp types cycle through the 31 the paper uses. ``version=1`` writes the legacy layout instead (inline
    scene cfg, unbatched qpos, legacy key names).
    """
    if version not in (1, 2):
        raise ValueError(f"version must be 1 or 2, got {version}")
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    root = Path(directory)
    rng = np.random.default_rng(seed)
    obj_id, scale = "fixture_cylinder", 0.08
    mesh = trimesh.creation.cylinder(radius=0.3, height=1.0, sections=32)
    mesh_path = root / "object" / obj_id / "mesh" / "simplified.obj"
    write_atomic(mesh_path, trimesh.exchange.obj.export_obj(mesh, include_normals=False))
    scene_rel = Path("object") / obj_id / "scene_cfg" / "floating" / f"scale{round(scale * 100):03d}.npy"
    scene_entry = {
        "type": "rigid_object" if version == 2 else "rigid_mesh",
        "file_path": os.path.relpath(mesh_path, (root / scene_rel).parent),
        "scale": np.full(3, scale),
        "pose": np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]),
    }
    scene_cfg: dict[str, Any] = {"scene": {obj_id: scene_entry}, "scene_id": f"floating_{obj_id}_scale008"}
    if version == 2:
        scene_cfg["task"] = {"type": "force_closure", "obj_name": obj_id}
        (root / scene_rel).parent.mkdir(parents=True, exist_ok=True)
        np.save(root / scene_rel, scene_cfg, allow_pickle=True)
    else:
        scene_entry["file_path"] = str(mesh_path.relative_to(root))  # legacy: relative to the dataset root
        scene_cfg["interest_obj_name"] = obj_id

    paper_types = [gt for gt in GRASP_TYPES if gt.in_g2d_pretrain]
    obj_pose = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], dtype=np.float32)
    paths = []
    for i in range(n):
        gt = paper_types[i % len(paper_types)]
        hand = _fixture_hand(rng, obj_pose[:3].astype(np.float64), k_pregrasp=int(rng.integers(2, 6)))
        n_contacts = 3
        contacts = np.concatenate(
            [rng.normal(scale=0.02, size=(n_contacts, 3)), np.tile([0, 0, 1.0], (3, 1))], 1
        )
        cbody = ["rh_ffdistal", "rh_mfdistal", "rh_thdistal"]
        if version == 2:
            record: dict[str, Any] = {
                "hand_name": "shadow",
                "tmpl_name": gt.name,
                "scene_path": str(scene_rel),
                "obj_pose": obj_pose,
                "obj_scale": np.full(3, scale, dtype=np.float32),
                "hand_cbody": cbody,
                "required_cbody": [[b] for b in cbody],
                "hand_cpn_w": contacts.astype(np.float32),
                "obj_cpn_w": contacts.astype(np.float32),
                "ext_center": np.zeros(3, dtype=np.float32),
                "ext_wrench": np.ones(6, dtype=np.float32),
                "n_evo": 1,
                "ho_c": {
                    "bn1": cbody,
                    "pos": contacts[:, :3].astype(np.float32),
                    "normal": contacts[:, 3:].astype(np.float32),
                    "dist": np.zeros(n_contacts, dtype=np.float32),
                    "wrench": np.zeros((n_contacts, 6), dtype=np.float32),
                },
                **hand,
            }
        else:
            record = {
                "hand_type": "shadow",
                "hand_template_name": gt.name,
                "evolution_num": 1,
                "hand_worldframe_contacts": contacts.astype(np.float32),
                "hand_contact_body_names": cbody,
                "necessary_contact_body_names": [[b] for b in cbody],
                "obj_worldframe_contacts": contacts.astype(np.float32),
                "obj_gravity_center": np.zeros(3, dtype=np.float32),
                "scene_cfg": scene_cfg,
                "grasp_qpos": hand["grasp_qpos"][0],
                "squeeze_qpos": hand["squeeze_qpos"][0],
                "pregrasp_qpos": hand["pregrasp_qpos"][0],
            }
        out = root / "grasp" / gt.name / obj_id / "floating" / f"scale008_{i:03d}.npy"
        out.parent.mkdir(parents=True, exist_ok=True)
        np.save(out, record, allow_pickle=True)
        paths.append(out)
    return sorted(paths)
