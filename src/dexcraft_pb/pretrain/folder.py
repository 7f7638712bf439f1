"""The G2D-Pretrain dataset folder: its layout, file names, metadata and key documentation (the format, once).

Dataset folder::

    DIR/pretrain.json        format, version, the generation settings (source, seed, configs), counts, key docs
    DIR/attempts.jsonl       one line per attempt, in attempt order: accepted or the rejection reason
    DIR/runs.jsonl           one line per run: wall time, workers, CPU seconds, trajectories per core-hour
    DIR/objects/             mesh objects, re-centred and named by content (clouds are re-rendered from them)
    DIR/shard_00000/         a demo-dataset folder (``dexcraft_pb.demos.dataset``): meta.json + traj_000000/...
    DIR/shard_00001/ ...

Every shard is an ordinary demo dataset (``DemoDataset(shard)`` reads it; ``hand`` is ``"shadow"``); accepted
trajectory k lives in shard ``k // shard_size``. The parent process writes the folder
(:class:`~dexcraft_pb.pretrain.storage.PretrainStore`); :class:`~dexcraft_pb.pretrain.reader.PretrainDataset`
reads the whole folder and adds the point clouds.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.keys import PretrainStage

FORMAT = "dexcraft-g2d-pretrain"
VERSION = 1
META_FILE = "pretrain.json"
ATTEMPTS_FILE = "attempts.jsonl"
RUNS_FILE = "runs.jsonl"
OBJECTS_DIR = "objects"
SHARD_PREFIX = "shard_"
TASK_NAME = "g2d_pretrain"

# Documentation written into pretrain.json, so a folder explains itself.
KEY_DOCS: dict[str, str] = {
    "action": "(28) palm delta xyz m + roll/pitch/yaw rad (world axes), then 22 Shadow joint-target deltas",
    "qpos": "(28) palm xyz m + palm rotation vector rad (world), then 22 measured Shadow joints rad",
    "qvel": "(28) palm linear m/s + angular rad/s (world), then 22 joint velocities rad/s",
    "prev_target": "(28) commanded palm target xyz + rotation vector, then 22 joint targets, before the action",
    "eef_pose": "(7) palm xyz + quaternion xyzw (w >= 0)",
    "tool_pose": "(7) object centre-of-mass frame xyz + quaternion xyzw (w >= 0)",
    "goal_pose": "(7) where the object ends if it stays in the hand (approach-only: its start pose)",
    "hand_kp": "(16, 3) Shadow keypoints (link origins), world m",
    "goal_hand_kp": "(16, 3) hand_kp at the end frame of the step's stage",
    "stage": f"dexcraft_pb.keys.PretrainStage: {PretrainStage.APPROACH:d} APPROACH (to the open pre-grasp), "
             f"{PretrainStage.CLOSE:d} CLOSE (to the end of the squeeze), {PretrainStage.LIFT:d} LIFT (lift and carry)",
    "grasp": ">= 2 fingers touch the object",
    "align/trigger": "always False (no tool operation in pretraining)",
    "success": "True on the last frame (only accepted trajectories are stored)",
    "joint_position": "0 (rigid objects)",
    "grasp_type": "GRASP-taxonomy id of the grasp",
    "pointcloud/point_labels": "not stored unless store_pointcloud; PretrainDataset re-renders them",
}


class GenerationError(DexcraftError):
    """Bad generation input (unknown source, missing path, a folder made with other settings)."""


def read_pretrain_meta(root: str | Path) -> dict[str, Any]:
    """The folder's ``pretrain.json``, checked for format and version (a clear error for anything else)."""
    root = Path(root)
    path = root / META_FILE
    if not root.is_dir():
        raise DexcraftError(f"{root}: no such dataset folder")
    if not path.is_file():
        raise DexcraftError(f"{root}: not a G2D-Pretrain folder (no {META_FILE})")
    try:
        meta = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        raise DexcraftError(f"{path}: unreadable metadata") from None
    if not isinstance(meta, dict):
        raise DexcraftError(f"{path}: not G2D-Pretrain metadata (a JSON {type(meta).__name__}, not an object)")
    if meta.get("format") != FORMAT:
        raise DexcraftError(f"{root}: not a G2D-Pretrain folder (format {meta.get('format')!r})")
    if meta.get("version") != VERSION:
        raise DexcraftError(f"{root}: G2D-Pretrain version {meta.get('version')!r}, this reader knows {VERSION}")
    _check_meta_fields(path, meta)
    return meta


def _check_meta_fields(path: Path, meta: dict[str, Any]) -> None:
    """The fields the reader and the statistics read have the types they expect."""
    shards, count, generation = meta.get("shards"), meta.get("num_trajectories"), meta.get("generation")
    if not (isinstance(shards, list) and all(isinstance(name, str) and name.startswith(SHARD_PREFIX)
                                             and "/" not in name for name in shards)):
        raise DexcraftError(f"{path}: shards must be a list of {SHARD_PREFIX}* folder names, got {shards!r}")
    if not (isinstance(count, int) and not isinstance(count, bool) and count >= 0):
        raise DexcraftError(f"{path}: num_trajectories must be an integer >= 0, got {count!r}")
    if not (isinstance(generation, dict) and isinstance(generation.get("source"), str)
            and isinstance(generation.get("approach_only"), bool)):
        raise DexcraftError(f"{path}: generation must be an object with its source and approach_only, got "
                            f"{generation!r}")
    if not isinstance(meta.get("pointcloud"), str):
        raise DexcraftError(f"{path}: pointcloud must be a string, got {meta.get('pointcloud')!r}")


def shard_name(index: int) -> str:
    """The folder name of shard ``index``."""
    return f"{SHARD_PREFIX}{index:05d}"
