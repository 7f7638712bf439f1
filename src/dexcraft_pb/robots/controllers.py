"""Controller configurations and the action conventions shared by every robot.

Actions are in physical units, not normalized: the first 6 entries are an end-effector delta — translation
(m) along the world axes and roll, pitch, yaw (rad) about the world axes through the TCP — and the rest are
joint-target deltas (rad). Each part is clipped to its per-control-step bound (±0.1 by default).
``normalize_action`` / ``denormalize_action`` map to and from [-1, 1] by those bounds, for policies that want
normalized outputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from dexcraft_pb.errors import ActionError
from dexcraft_pb.robots.joint_orders import EEF_DIM


@dataclass(frozen=True)
class EEFDeltaConfig:
    """Attributes:
    max_translation: per-step bound of each translation entry, m.
    max_rotation: per-step bound of each roll/pitch/yaw entry, rad.
    """

    max_translation: float = 0.1
    max_rotation: float = 0.1


@dataclass(frozen=True)
class JointDeltaConfig:
    """Attributes:
    max_delta: per-step bound of each hand joint-target delta, rad.
    """

    max_delta: float = 0.1


@dataclass(frozen=True)
class HandMotorConfig:
    """Finger position motors (reference/pybullet_grasping.md: force-capped, soft enough not to throw objects).

    Attributes:
        force: torque cap per joint, N·m (the grip force equals this cap when targets lie beyond contact).
        position_gain: PyBullet positionGain.
        velocity_gain: PyBullet velocityGain.
    """

    force: float = 0.95
    position_gain: float = 0.3
    velocity_gain: float = 1.0


def real_array(values: np.ndarray | list[float], what: str = "action") -> np.ndarray:
    """``values`` as a numpy array of real numbers (bool, int or float), or an ActionError: a complex array would
    lose its imaginary part silently in the float conversion, and strings or objects are no actions at all."""
    try:
        arr = np.asarray(values)
    except (ValueError, TypeError) as err:  # ragged nested lists
        raise ActionError(f"{what} is not an array of numbers ({err})") from None
    if arr.dtype.kind not in "biuf":
        raise ActionError(f"{what} must hold real numbers, got dtype {arr.dtype}")
    return arr


def check_action(action: np.ndarray | list[float], dim: int, layout: str) -> np.ndarray:
    """``action`` as a float64 array of shape (dim,), or an ActionError naming the expected shape.

    Actions are float32 quantities: they are rounded to float32 first, so an action replayed from a stored
    (float32) dataset or produced by a float32 policy drives the simulation exactly like the original.
    """
    arr = real_array(action, f"action [{layout}]").astype(np.float32).astype(np.float64)
    if arr.shape != (dim,):
        raise ActionError(f"action must have shape ({dim},) [{layout}], got {tuple(arr.shape)}")
    if not np.all(np.isfinite(arr)):
        raise ActionError(f"action of shape ({dim},) [{layout}] contains NaN or inf")
    return arr


def action_bounds(n_joints: int, eef: EEFDeltaConfig, joints: JointDeltaConfig) -> np.ndarray:
    """Per-entry clip bound of an action (EEF_DIM + n_joints,)."""
    return np.concatenate([
        np.full(3, eef.max_translation), np.full(3, eef.max_rotation), np.full(n_joints, joints.max_delta),
    ])


def normalize_action(action: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Physical units -> [-1, 1] (clipped)."""
    return np.clip(np.asarray(action) / bounds, -1.0, 1.0)


def denormalize_action(action: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """[-1, 1] -> physical units."""
    return np.clip(np.asarray(action), -1.0, 1.0) * bounds


def apply_eef_delta(pose: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """A 4×4 TCP pose moved by a 6-D delta: translate along world axes, rotate about world axes at the TCP."""
    out = pose.copy()
    out[:3, 3] = pose[:3, 3] + delta[:3]
    out[:3, :3] = Rotation.from_euler("xyz", delta[3:EEF_DIM]).as_matrix() @ pose[:3, :3]
    return out
