"""Observation and trajectory keys with their per-step shapes and dtypes: the data contract (DESIGN §6).

Defined once here, on the simulation side, so the env, the demo writer and the learning code all import the
same names; ``learning.data.keys`` re-exports these and adds learning-only keys.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Final

import numpy as np

from dexcraft_pb.robots.joint_orders import LEAP_ACTION_DIM

N_POINTS: Final[int] = 1024
N_KEYPOINTS: Final[int] = 16
N_CAMERAS: Final[int] = 2
IMAGE_SIZE: Final[int] = 128


class Stage(IntEnum):
    """The stage of a tool-use episode, stored per step under ``stage`` in LEAP demos (paper §4).

    GRASP: reaching and closing the hand on the tool; ALIGN: carrying the held tool to its goal pose; TRIGGER:
    pressing the tool's joint past its threshold while aligned. ``stage_name`` gives the lower-case names that
    stage-rate dicts, JSON files and the report use.
    """

    GRASP = 0
    ALIGN = 1
    TRIGGER = 2


class PretrainStage(IntEnum):
    """The stage of a G2D-Pretrain grasp trajectory (floating Shadow hand), stored under ``stage`` in its shards.

    APPROACH: the open hand moves to the pre-grasp; CLOSE: the fingers squeeze to the grasp; LIFT: the held
    object is lifted and carried. A separate enum because the same key means another sequence here.
    """

    APPROACH = 0
    CLOSE = 1
    LIFT = 2


def stage_name(stage: int) -> str:
    """``"grasp"``, ``"align"`` or ``"trigger"`` for a tool-task stage id."""
    return Stage(stage).name.lower()


# The tool-task stage names in stage order, as the keys of every ``stage_rates`` dict.
STAGE_NAMES: Final[tuple[str, ...]] = tuple(s.name.lower() for s in Stage)
N_STAGES: Final[int] = len(Stage)


@dataclass(frozen=True)
class KeySpec:
    name: str
    shape: tuple[int, ...]
    dtype: np.dtype
    doc: str


def _spec(name: str, shape: tuple[int, ...], dtype: type, doc: str) -> KeySpec:
    return KeySpec(name, shape, np.dtype(dtype), doc)


QPOS = "qpos"
QVEL = "qvel"
PREV_TARGET = "prev_target"
EEF_POSE = "eef_pose"
HAND_KP = "hand_kp"
POINTCLOUD = "pointcloud"
POINT_LABELS = "point_labels"
RGB = "rgb"
GOAL_HAND_KP = "goal_hand_kp"
ACTION = "action"
STAGE = "stage"
TOOL_POSE = "tool_pose"  # the tool's (a G2D object's) pose per step: xyz + quaternion xyzw
SUCCESS = "success"
# The task's per-step boolean signals (``DexToolTask.evaluate``), stored in every demo step: one per stage, named
# after it (its condition holds in this state: the tool grasped, on the goal pose, triggered), then success.
SIGNAL_KEYS: Final[tuple[str, ...]] = (*STAGE_NAMES, SUCCESS)
# "held": grasped (the paper's grasp signal) with the tool off its support, touching nothing but the hand. Not a
# stage of the task (the paper's stages stay grasp, align, trigger) but a rate that evaluations report beside them,
# because a tool can be pinched where it lies and never lifted.
HELD = "held"
# The rates an evaluation reports per episode ("reached at some step"), in the order they happen.
STAGE_RATE_NAMES: Final[tuple[str, ...]] = (STAGE_NAMES[0], HELD, *STAGE_NAMES[1:])

STATE_KEYS: Final[dict[str, KeySpec]] = {
    QPOS: _spec(QPOS, (LEAP_ACTION_DIM,), np.float32, "joint positions: 6 arm + 16 LEAP (paper order), rad"),
    QVEL: _spec(QVEL, (LEAP_ACTION_DIM,), np.float32, "joint velocities, rad/s"),
    PREV_TARGET: _spec(PREV_TARGET, (LEAP_ACTION_DIM,), np.float32, "previous joint targets, rad"),
    EEF_POSE: _spec(EEF_POSE, (7,), np.float32, "TCP (palm_lower) pose: xyz m + quaternion xyzw"),
    HAND_KP: _spec(HAND_KP, (N_KEYPOINTS, 3), np.float32, "16 hand keypoints (link origins), world m"),
}
POINTCLOUD_KEYS: Final[dict[str, KeySpec]] = {
    POINTCLOUD: _spec(POINTCLOUD, (N_POINTS, 3), np.float32, "tool + hand points, world m (table, arm dropped)"),
    POINT_LABELS: _spec(POINT_LABELS, (N_POINTS, 2), np.float32, "per-point one-hot [is_object, is_hand]"),
}
RGB_KEYS: Final[dict[str, KeySpec]] = {
    RGB: _spec(RGB, (N_CAMERAS, 3, IMAGE_SIZE, IMAGE_SIZE), np.uint8, "two camera images, channels first"),
}
OBS_MODES: Final[dict[str, tuple[dict[str, KeySpec], ...]]] = {
    "state": (STATE_KEYS,),
    "pointcloud": (STATE_KEYS, POINTCLOUD_KEYS),
    "rgb": (STATE_KEYS, RGB_KEYS),
    "all": (STATE_KEYS, POINTCLOUD_KEYS, RGB_KEYS),
}


def observation_keys(obs_mode: str) -> dict[str, KeySpec]:
    """Every key an observation of ``obs_mode`` carries."""
    from dexcraft_pb.errors import UnknownNameError

    if obs_mode not in OBS_MODES:
        raise UnknownNameError(f"unknown observation mode {obs_mode!r}; modes: {', '.join(OBS_MODES)}")
    out: dict[str, KeySpec] = {}
    for group in OBS_MODES[obs_mode]:
        out.update(group)
    return out
