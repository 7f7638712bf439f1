"""The GraspXL converter: GraspXL's released Allegro trajectory files as a G2D-Pretrain folder (appendix C.2).

What the format is, as far as it is documented publicly (GraspXL ``docs/DATASET.md``, its ``allegro_demo``
environment and the GraspXL_visualization viewer; /work/shared/reference/baselines_sources.md §1-2):

- ``allegro_dataset_{1,2}/{small,medium,large}/<objaverse_id>/allegro_<n>.npy``: a dict pickled in a 0-d object
  array. It is read here with the project's numpy-only unpickler (:func:`~dexcraft_pb.pretrain.dexonomy.
  read_npy_dict`), never with ``allow_pickle=True``.
- ``right_hand/trans`` (T, 3) wrist position, m; ``right_hand/rot`` (T, 3) wrist axis-angle; ``right_hand/pose``
  (T, 22): six zeros (virtual slide/rotation joints), then Allegro ``joint_0.0 ... joint_15.0``.
- ``<objaverse_id>/trans``, ``/rot`` (T, 3): object pose (p_world = R(rot) p_mesh + trans); ``/angle`` unused.
- 100 Hz, world z-up; the wrist is Allegro's ``base_link``; the object rests on a table (its lowest vertex at
  z = 0.5 m at frame 0 in the examples); meshes ``object_dataset/<size>/<id>/<id>.obj`` in metres.

Not documented, so refused with one line: MANO files (another ``pose`` width), LEAP files (their joint order
is not published), files with other or missing keys, and the Shadow data (no release). Also undocumented: the
object masses (the replay is kinematic, so a nominal :data:`OBJECT_MASS` is recorded), contact labels (so
``grasp`` is derived from the object's rise) and grasp types (GraspXL has none: ``grasp_type`` is 0, named
``graspxl`` in the logs).

Conversion, per file (our choices, where the sources say nothing):

1. Frames: every :data:`STRIDE`-th 100 Hz frame, i.e. the project's 20 Hz (160 frames -> 32 steps).
2. World: shifted so that the table top (the object's lowest vertex at frame 0) is at :data:`TABLE_TOP_Z` and
   the object starts above :data:`OBJECT_XY`, in the middle of G2D-Pretrain's object workspace.
3. Hand: retargeted to the canonical Shadow space. Joints: the Allegro hand numbers its 16 joints as LEAP does
   (same finger order: index, middle, ring, thumb; joint 0/4/8 abduction, 1/5/9 MCP, ...), so ``joint_k.0``
   goes to the Shadow slot the paper's Table 9 gives LEAP joint ``k``
   (``robots.joint_orders.LEAP_TO_SHADOW_SLOTS``); the Allegro values are clipped to Allegro's URDF limits
   (``joint_12.0`` exceeds them in the data), copied without sign or offset change, then coupled and clipped
   as the Shadow hand holds targets; the little finger, THJ3 and unmapped slots stay 0. This is a semantic
   copy, not a fingertip-matching retarget: axes and zeros of the two hands differ. Wrist: the Shadow root is
   Allegro's ``base_link`` turned +90 degrees about its z axis (both hands have the fingers along +z; Allegro's
   palm faces +x with the index finger at +y, Shadow's faces -y with the index at +x) and moved
   :data:`KNUCKLE_HEIGHT` down the finger axis (Allegro's knuckles lie near its base_link origin, Shadow's
   0.095 m above its root).
4. Keys: what the recorder stores (``pretrain.recorder``), from the kinematic replay: ``qpos`` (palm pose +
   joints), ``qvel`` (backward differences), ``prev_target`` (the frame's own state: a replayed target is
   reached), ``action`` (the palm and joint change to the next frame, as the recorder computes it, clipped to
   the Shadow hand's per-step bounds; the last step holds), ``hand_kp`` by Shadow FK. Stages: LIFT from the
   first frame the object is :data:`LIFT_RISE` above its start (``grasp`` is true there), CLOSE from the first
   frame the fingers have made :data:`CLOSE_FRACTION` of their joint travel up to the lift, APPROACH before.
   Point clouds are re-rendered at load time from the stored object mesh, as for every G2D folder.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.keys import PretrainStage
from dexcraft_pb.pretrain.attempt import AttemptOutcome
from dexcraft_pb.pretrain.dexonomy import GraspFileError, read_npy_dict
from dexcraft_pb.pretrain.grasp_object import GraspObject
from dexcraft_pb.pretrain.grasp_record import NUM_SHADOW_JOINTS
from dexcraft_pb.pretrain.motion import canonical_quat
from dexcraft_pb.pretrain.recorder import hand_keypoints
from dexcraft_pb.pretrain.storage import PretrainStore
from dexcraft_pb.pretrain.tasks import AttemptResult
from dexcraft_pb.robots.controllers import EEFDeltaConfig, JointDeltaConfig, action_bounds
from dexcraft_pb.robots.joint_orders import LEAP_JOINT_ORDER, LEAP_TO_SHADOW_SLOTS, SHADOW_JOINT_ORDER
from dexcraft_pb.robots.shadow_floating import ROOT_TO_PALM, couple_targets

SOURCE = "graspxl"
HAND_KEY = "right_hand"
POSE_WIDTH = 22  # 6 virtual wrist joints (zeros) + 16 Allegro joints
VIRTUAL_JOINTS = 6
SOURCE_RATE_HZ = 100
STRIDE = 5  # 100 Hz -> 20 Hz
MIN_FRAMES = 2 * STRIDE
TABLE_TOP_Z = 0.13  # m: the middle of G2D-Pretrain's pedestal heights (SceneConfig.support_height)
OBJECT_XY = (-0.2, 0.0)  # m: the middle of SceneConfig's object range
KNUCKLE_HEIGHT = 0.095  # m: Shadow knuckles above its root (shadow_hand.urdf FFJ4 origin)
ROOT_TURN = Rotation.from_euler("z", 90.0, degrees=True)  # Allegro base_link -> Shadow root orientation
LIFT_RISE = 0.005  # m
CLOSE_FRACTION = 0.2
OBJECT_MASS = 0.1  # kg, nominal: GraspXL publishes no masses and the replay is kinematic
GRASP_TYPE_NAME = "graspxl"
# Allegro URDF limits (joint_0.0 ... joint_15.0; GraspXL's allegro_low_friction.urdf, dex-urdf alike).
ALLEGRO_LOWER = np.array([-0.47, -0.196, -0.174, -0.227] * 3 + [0.263, -0.105, -0.189, -0.162])
ALLEGRO_UPPER = np.array([0.47, 1.61, 1.709, 1.618] * 3 + [1.396, 1.163, 1.644, 1.719])


class GraspXLFormatError(DexcraftError):
    """A file outside the documented GraspXL Allegro format (the message names the file and the problem)."""


def allegro_to_shadow_slots() -> tuple[int, ...]:
    """Shadow joint slot (of 22) of each Allegro joint ``joint_k.0``, k = 0..15: LEAP joint k's (Table 9)."""
    by_leap_name = dict(zip(LEAP_JOINT_ORDER, LEAP_TO_SHADOW_SLOTS, strict=True))
    return tuple(by_leap_name[str(k)] for k in range(16))


def read_graspxl(path: str | Path) -> dict[str, Any]:
    """One file as ``{"object_id", "hand_trans", "hand_rot", "allegro", "object_trans", "object_rot"}`` (float64,
    T frames), or one :class:`GraspXLFormatError` line saying what is outside the documented format."""
    path = Path(path)
    if path.name.startswith("leap_"):
        raise GraspXLFormatError(f"{path}: a LEAP-hand GraspXL file; its joint order is not documented (only the "
                                 "Allegro files are read)")
    try:
        data = read_npy_dict(path)
    except GraspFileError as err:
        raise GraspXLFormatError(f"{path}: not a readable GraspXL file ({err.problem})") from None
    keys = {str(k) for k in data}
    needed = {f"{HAND_KEY}/{name}" for name in ("trans", "rot", "pose")}
    if not needed <= keys:
        raise GraspXLFormatError(f"{path}: not a GraspXL trajectory (missing {', '.join(sorted(needed - keys))})")
    objects = sorted({k.rsplit("/", 1)[0] for k in keys if "/" in k} - {HAND_KEY})
    if len(objects) != 1 or not {f"{objects[0]}/trans", f"{objects[0]}/rot"} <= keys:
        raise GraspXLFormatError(f"{path}: expected one object with /trans and /rot, found {objects or 'none'}")
    extra = keys - needed - {f"{objects[0]}/{n}" for n in ("trans", "rot", "angle")}
    if extra:
        raise GraspXLFormatError(f"{path}: undocumented keys {', '.join(sorted(extra))}")
    arrays = {}
    for name, key in (("hand_trans", "trans"), ("hand_rot", "rot"), ("pose", "pose")):
        arrays[name] = _array(data[f"{HAND_KEY}/{key}"], path, f"{HAND_KEY}/{key}")
    for name, key in (("object_trans", "trans"), ("object_rot", "rot")):
        arrays[name] = _array(data[f"{objects[0]}/{key}"], path, f"{objects[0]}/{key}")
    frames = len(arrays["hand_trans"])
    pose = arrays.pop("pose")
    if pose.shape[1:] != (POSE_WIDTH,):
        raise GraspXLFormatError(f"{path}: {HAND_KEY}/pose has {pose.shape[1:]} values per frame; only the Allegro "
                                 f"layout ({POSE_WIDTH}: 6 virtual + 16 joints) is documented")
    for name, value in arrays.items():
        if value.shape != (frames, 3):
            raise GraspXLFormatError(f"{path}: {name} has shape {value.shape}, expected ({frames}, 3)")
    if len(pose) != frames or frames < MIN_FRAMES:
        raise GraspXLFormatError(f"{path}: {len(pose)} pose and {frames} wrist frames (at least {MIN_FRAMES}, "
                                 "equal counts)")
    return {"object_id": objects[0], **arrays, "allegro": pose[:, VIRTUAL_JOINTS:]}


def _array(value: Any, path: Path, key: str) -> np.ndarray:
    arr = np.asarray(value)
    if arr.ndim != 2 or not np.issubdtype(arr.dtype, np.floating) or not np.all(np.isfinite(arr)):
        raise GraspXLFormatError(f"{path}: {key} is not a finite (T, D) float array")
    return arr.astype(np.float64)


def graspxl_files(src: str | Path) -> list[Path]:
    """The ``.npy`` files of ``src`` (a file or a folder searched recursively), sorted by path."""
    src = Path(src)
    if src.is_file():
        return [src]
    if not src.is_dir():
        raise DexcraftError(f"{src}: no such GraspXL file or folder")
    files = sorted(src.rglob("*.npy"))
    if not files:
        raise DexcraftError(f"{src}: holds no .npy files")
    return files


def _mesh_index(objects: str | Path) -> dict[str, Path]:
    root = Path(objects)
    if not root.is_dir():
        raise DexcraftError(f"--objects {root}: no such folder")
    index: dict[str, Path] = {}
    for path in sorted(root.rglob("*.obj")):
        index.setdefault(path.stem, path)
    return index


def convert_trajectory(data: dict[str, Any], obj: GraspObject, fk: Any, bounds: np.ndarray,
                       lower: np.ndarray, upper: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """(steps, info) of one read file (:func:`read_graspxl`) and its object, in the recorder's keys."""
    idx = np.arange(0, len(data["hand_trans"]), STRIDE)
    hand_rot = Rotation.from_rotvec(data["hand_rot"][idx])
    obj_rot = Rotation.from_rotvec(data["object_rot"][idx])
    # The mesh frame of the file -> our centre-of-mass frame (GraspObject re-centred the mesh).
    com = obj.com_in_record[:3, 3]
    lowest = float(np.min(obj_rot[0].apply(obj.mesh.vertices + com)[:, 2]) + data["object_trans"][idx[0], 2])
    shift = np.array([OBJECT_XY[0] - data["object_trans"][idx[0], 0], OBJECT_XY[1] - data["object_trans"][idx[0], 1],
                      TABLE_TOP_Z - lowest])
    obj_pos = data["object_trans"][idx] + obj_rot.apply(com) + shift
    root_rot = hand_rot * ROOT_TURN
    root_pos = data["hand_trans"][idx] + shift - hand_rot.apply([0.0, 0.0, KNUCKLE_HEIGHT])
    allegro = np.clip(data["allegro"][idx], ALLEGRO_LOWER, ALLEGRO_UPPER)
    joints = np.zeros((len(idx), NUM_SHADOW_JOINTS))
    joints[:, list(allegro_to_shadow_slots())] = allegro
    joints = np.clip(np.stack([couple_targets(q) for q in joints]), lower, upper)
    palm_rot = root_rot * Rotation.from_quat(ROOT_TO_PALM.q_xyzw)
    palm_pos = root_pos + root_rot.apply(ROOT_TO_PALM.p)
    n = len(idx)
    dt = STRIDE / SOURCE_RATE_HZ

    action = np.zeros((n, 6 + NUM_SHADOW_JOINTS))
    action[:-1, :3] = np.diff(palm_pos, axis=0)
    action[:-1, 3:6] = (palm_rot[1:] * palm_rot[:-1].inv()).as_euler("xyz")
    action[:-1, 6:] = np.diff(joints, axis=0)
    clipped = int(np.any(np.abs(action) > bounds + 1e-9, axis=1).sum())
    action = np.clip(action, -bounds, bounds)
    qvel = np.zeros((n, 6 + NUM_SHADOW_JOINTS))
    qvel[1:, :3] = np.diff(palm_pos, axis=0) / dt
    qvel[1:, 3:6] = (palm_rot[1:] * palm_rot[:-1].inv()).as_rotvec() / dt
    qvel[1:, 6:] = np.diff(joints, axis=0) / dt
    qpos = np.concatenate([palm_pos, palm_rot.as_rotvec(), joints], axis=1)
    palm_quat = np.stack([canonical_quat(q) for q in palm_rot.as_quat()])
    obj_quat = np.stack([canonical_quat(q) for q in obj_rot.as_quat()])
    tool_pose = np.concatenate([obj_pos, obj_quat], axis=1)

    rise = obj_pos[:, 2] - obj_pos[0, 2]
    lift = int(np.argmax(rise > LIFT_RISE)) if np.any(rise > LIFT_RISE) else n
    travel = np.abs(joints - joints[0]).sum(1)
    reach = travel[min(lift, n - 1)]
    close = int(np.argmax(travel >= CLOSE_FRACTION * reach)) if reach > 0 else lift
    close = min(max(close, 1), lift)
    stage = np.full(n, int(PretrainStage.APPROACH), dtype=np.int64)
    stage[close:] = int(PretrainStage.CLOSE)
    stage[lift:] = int(PretrainStage.LIFT)
    root_pose = np.concatenate([root_pos, root_rot.as_quat()], axis=1)
    success = np.zeros(n, dtype=bool)
    success[-1] = True
    steps = {
        "qpos": qpos, "qvel": qvel, "prev_target": qpos.copy(),
        "eef_pose": np.concatenate([palm_pos, palm_quat], axis=1), "tool_pose": tool_pose,
        "action": action,
    }
    steps = {k: v.astype(np.float32) for k, v in steps.items()}
    steps.update({
        "stage": stage, "grasp": np.arange(n) >= lift,
        "hand_kp": hand_keypoints(fk, root_pose, joints),
        "goal_pose": np.tile(tool_pose[-1], (n, 1)).astype(np.float32),
        "align": np.zeros(n, dtype=bool), "trigger": np.zeros(n, dtype=bool), "success": success,
        "joint_position": np.zeros(n, dtype=np.float32), "grasp_type": np.zeros(n, dtype=np.int64),
    })
    info = {"grasp_type": GRASP_TYPE_NAME, "grasp_type_id": 0, "object": dict(obj.spec),
            "stage_steps": [close, lift - close, n - lift], "clipped_steps": clipped, "length": n,
            "subgoal_frames": [int(np.nonzero(stage > s)[0][0]) if np.any(stage > s) else n - 1
                               for s in sorted(set(stage.tolist()))]}
    return steps, info


def convert_graspxl(src: str | Path, objects: str | Path, out: str | Path, num: int | None = None,
                    shard_size: int = 256, progress: bool = True) -> dict[str, Any]:
    """Convert GraspXL Allegro files under ``src`` (meshes under ``objects``) into the G2D folder ``out``.

    Every file is read and its mesh found before anything is written: one bad file stops the run with one line.
    A rerun with the same input resumes where the last stopped (the folder's attempts log).
    """
    from dexcraft_pb.pretrain.objects import default_cache_dir
    from dexcraft_pb.pretrain.placement import kinematic_hand
    from dexcraft_pb.robots.keypoints import shadow_keypoints
    from dexcraft_pb.sim.client import make_client

    root = Path(src)
    files = graspxl_files(root)[:num]
    meshes = _mesh_index(objects)
    read = []
    for path in files:
        data = read_graspxl(path)
        if data["object_id"] not in meshes:
            raise DexcraftError(f"{path}: no mesh {data['object_id']}.obj under --objects {objects}")
        read.append(data)
    base = root if root.is_dir() else root.parent
    names = [str(p.resolve().relative_to(base.resolve())) for p in files]
    identity = {"source": SOURCE, "source_path": str(root.resolve()), "num_source_grasps": len(files), "seed": 0,
                "approach_only": False, "store_pointcloud": False, "shard_size": int(shard_size), "group_size": 1,
                "conversion": {"stride": STRIDE, "source_rate_hz": SOURCE_RATE_HZ, "table_top_z": TABLE_TOP_Z,
                               "object_xy": list(OBJECT_XY), "knuckle_height": KNUCKLE_HEIGHT,
                               "lift_rise": LIFT_RISE, "close_fraction": CLOSE_FRACTION}}
    store = PretrainStore(out, identity, len(files))
    client = make_client()
    converted = clipped = 0
    try:
        hand = kinematic_hand(client)
        lower, upper = np.asarray(hand.lower), np.asarray(hand.upper)
        fk = shadow_keypoints()
        bounds = action_bounds(len(SHADOW_JOINT_ORDER), EEFDeltaConfig(), JointDeltaConfig())
        cache = default_cache_dir() / "meshes"
        todo = range(store.num_attempts, len(files))
        if progress:
            from tqdm import tqdm

            todo = tqdm(todo, total=len(files), initial=store.num_attempts, unit="traj", desc="GraspXL",
                        file=sys.stderr, dynamic_ncols=True)
        for i in todo:
            obj = GraspObject.from_mesh(meshes[read[i]["object_id"]], (1.0, 1.0, 1.0), OBJECT_MASS, cache)
            steps, info = convert_trajectory(read[i], obj, fk, bounds, lower, upper)
            info["graspxl"] = {"file": names[i], "object_id": read[i]["object_id"]}
            clipped += info["clipped_steps"]
            store.add(AttemptResult(i, 0, names[i], AttemptOutcome(True, "", steps, info), str(obj.mesh_file)))
            converted += 1
    finally:
        client.disconnect()
        store.close()
    return {"out": str(out), "num_trajectories": store.num_accepted, "converted": converted,
            "clipped_steps": clipped}
