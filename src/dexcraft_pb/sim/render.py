"""Offscreen rendering with PyBullet's TinyRenderer (CPU, no display needed)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient


def render_rgb(client: BulletClient, eye: Sequence[float], target: Sequence[float], width: int = 480,
               height: int = 360, fov_deg: float = 50.0, up: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """(H, W, 3) uint8 image from a pinhole camera at ``eye`` looking at ``target``."""
    view = client.computeViewMatrix(list(eye), list(target), list(up))
    proj = client.computeProjectionMatrixFOV(fov_deg, width / height, 0.01, 5.0)
    _, _, rgba, _, _ = client.getCameraImage(width, height, view, proj, renderer=pybullet.ER_TINY_RENDERER,
                                             flags=pybullet.ER_NO_SEGMENTATION_MASK)
    return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3]
