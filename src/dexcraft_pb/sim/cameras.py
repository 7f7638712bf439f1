"""Simulated RGB-D cameras and the scene point cloud (DESIGN §6).

Two 128×128 cameras with a 90° vertical field of view look at the workspace (the paper's benchmark: eyes at
(0.3, 0, 0.6) and (0, 0.3, 0.6), both aimed at (-0.1, 0, 0.1)). Depth is unprojected to world points; the
segmentation mask keeps the tool(s) and the hand links and drops the table, the arm and the background; the
cloud is cropped (z ≥ 0.01 m, x ≤ 0.5 m), padded by repetition when short, and farthest-point sampled to a
fixed size. Each point carries a one-hot label [is_object, is_hand].

Farthest-point sampling uses ``fpsample`` (bucket/KD-line QuickFPS): ~2–4 ms for 4k points where an iterative
numpy or torch FPS costs 90–180 ms (reference/pybullet_grasping.md §4), with a fixed start index so the same
scene always gives the same cloud.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass

import fpsample
import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

_BODY_BITS = (1 << 24) - 1


@dataclass(frozen=True)
class CameraConfig:
    """A pinhole camera: position, aim, vertical field of view (degrees), resolution (pixels), clip planes (m)."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float] = (-0.1, 0.0, 0.1)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov_deg: float = 90.0
    width: int = 128
    height: int = 128
    near: float = 0.1  # a far-away near plane keeps depth precision (OpenGL depth error grows as z^2 / near)
    far: float = 2.0

    def view_matrix(self) -> list[float]:
        return pybullet.computeViewMatrix(list(self.eye), list(self.target), list(self.up))

    def projection_matrix(self) -> list[float]:
        return pybullet.computeProjectionMatrixFOV(self.fov_deg, self.width / self.height, self.near, self.far)


DEFAULT_CAMERAS: tuple[CameraConfig, ...] = (CameraConfig(eye=(0.3, 0.0, 0.6)), CameraConfig(eye=(0.0, 0.3, 0.6)))


@dataclass(frozen=True)
class PointCloudConfig:
    """Attributes:
    n_points: points after farthest-point sampling.
    crop_min_z: drop points below this height, m (the table surface is z = 0).
    crop_max_x: drop points beyond this x, m.
    fps_bucket_height: QuickFPS KD-tree height (bucket size 2**h).
    """

    n_points: int = 1024
    crop_min_z: float = 0.01
    crop_max_x: float = 0.5
    fps_bucket_height: int = 5


@dataclass
class CameraFrame:
    """One capture: ``rgb`` (H, W, 3) uint8 (or None), ``depth`` (H, W) OpenGL buffer, ``body``/``link`` (H, W).

    ``body`` is -1 for background; ``link`` is -1 for a body's base. ``points`` unprojects every pixel;
    ``points_at(mask)`` only the masked ones (the point cloud keeps ~10% of the pixels, so this is cheaper).
    """

    rgb: np.ndarray | None
    depth: np.ndarray
    body: np.ndarray
    link: np.ndarray
    inv_proj_view: np.ndarray

    def points_at(self, mask: np.ndarray) -> np.ndarray:
        """(M, 3) world points of the pixels where ``mask`` (H, W) is true."""
        height, width = self.depth.shape
        rows, cols = np.nonzero(mask)
        ndc = np.stack([(2.0 * cols + 1.0) / width - 1.0, 1.0 - (2.0 * rows + 1.0) / height,
                        2.0 * self.depth[rows, cols] - 1.0, np.ones(len(rows))], axis=-1)
        world = ndc @ self.inv_proj_view.T
        return world[:, :3] / world[:, 3:4]

    @property
    def points(self) -> np.ndarray:
        """(H, W, 3) world points of every pixel."""
        return self.points_at(np.ones(self.depth.shape, dtype=bool)).reshape(*self.depth.shape, 3)


def _matrix(flat: Sequence[float]) -> np.ndarray:
    return np.asarray(flat, dtype=np.float64).reshape(4, 4).T  # PyBullet matrices are column-major


def depth_to_world(depth: np.ndarray, view: Sequence[float], proj: Sequence[float]) -> np.ndarray:
    """(H, W) OpenGL depth buffer in [0, 1] -> (H, W, 3) world points, through the inverse of proj·view."""
    height, width = depth.shape
    u = (2.0 * np.arange(width) + 1.0) / width - 1.0
    v = 1.0 - (2.0 * np.arange(height) + 1.0) / height
    ndc_x, ndc_y = np.meshgrid(u, v)
    ndc = np.stack([ndc_x, ndc_y, 2.0 * depth - 1.0, np.ones_like(depth)], axis=-1).reshape(-1, 4)
    world = ndc @ np.linalg.inv(_matrix(proj) @ _matrix(view)).T
    return (world[:, :3] / world[:, 3:4]).reshape(height, width, 3)


def capture(client: BulletClient, camera: CameraConfig, rgb: bool = True) -> CameraFrame:
    """Render one camera with the CPU TinyRenderer and unproject its depth."""
    view, proj = camera.view_matrix(), camera.projection_matrix()
    _, _, color, depth, seg = client.getCameraImage(
        camera.width, camera.height, view, proj, renderer=pybullet.ER_TINY_RENDERER,
        flags=pybullet.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
    )
    seg = np.asarray(seg, dtype=np.int64).reshape(camera.height, camera.width)
    background = seg < 0
    body = np.where(background, -1, seg & _BODY_BITS)
    link = np.where(background, -1, (seg >> 24) - 1)
    image = np.asarray(color, dtype=np.uint8).reshape(camera.height, camera.width, 4)[..., :3] if rgb else None
    depth = np.asarray(depth, dtype=np.float64).reshape(camera.height, camera.width)
    inv = np.linalg.inv(_matrix(proj) @ _matrix(view))
    return CameraFrame(rgb=image, depth=depth, body=body, link=link, inv_proj_view=inv)


def scene_pointcloud(frames: Sequence[CameraFrame], object_bodies: Collection[int], hand_body: int,
                     hand_links: Collection[int], config: PointCloudConfig | None = None) -> tuple[np.ndarray,
                                                                                                   np.ndarray]:
    """Tool and hand points of the captured frames, sampled to a fixed size.

    Returns:
        points (N, 3) float32 world metres and labels (N, 2) float32 one-hot [is_object, is_hand]. When no
        point survives the masks, both are zeros (a policy then sees an empty scene rather than a crash).
    """
    config = config or PointCloudConfig()
    objects = np.asarray(sorted(object_bodies), dtype=np.int64)
    links = np.asarray(sorted(hand_links), dtype=np.int64)
    kept_points, kept_labels = [], []
    for frame in frames:
        is_object = np.isin(frame.body, objects)
        is_hand = (frame.body == hand_body) & np.isin(frame.link, links)
        segmented = is_object | is_hand
        points = frame.points_at(segmented)
        keep = (points[:, 2] >= config.crop_min_z) & (points[:, 0] <= config.crop_max_x)
        kept_points.append(points[keep])
        kept_labels.append(np.stack([is_object[segmented][keep], is_hand[segmented][keep]], axis=-1))
    points = np.concatenate(kept_points).astype(np.float32)
    labels = np.concatenate(kept_labels).astype(np.float32)
    n = config.n_points
    if len(points) == 0:
        return np.zeros((n, 3), np.float32), np.zeros((n, 2), np.float32)
    if len(points) <= n:
        # Pad by repetition (deterministic) so every observation has the same shape.
        index = np.resize(np.arange(len(points)), n)
    else:
        index = fpsample.bucket_fps_kdline_sampling(points, n, h=config.fps_bucket_height, start_idx=0)
    return points[index], labels[index]
