"""Simulated RGB-D cameras and the scene point cloud (DESIGN §6).

Two 128×128 cameras with a 90° vertical field of view look at the workspace (the paper's benchmark: eyes at
(0.3, 0, 0.6) and (0, 0.3, 0.6), both aimed at (-0.1, 0, 0.1)). Depth is unprojected to world points; the
segmentation mask keeps the tool(s) and the hand links and drops the table, the arm and the background; the
cloud is cropped (z ≥ 0.01 m, x ≤ 0.5 m), padded by repetition when short, and farthest-point sampled to a
fixed size. Each point carries a one-hot label [is_object, is_hand].

Speed (the cloud is rendered at every 20 Hz step): :func:`capture_pointcloud` renders, per camera, only the
pixel window of the 128×128 image that can hold the tool and the hand (their link AABBs, grown by a margin,
projected into the image), through an off-axis projection that keeps the full image's pixel grid. The window's
pixels are the full render's pixels (same segmentation, depth within one float32 ulp), so the cloud keeps the
128×128 sampling density, at less than half the TinyRenderer cost. The density matters: the tool and the hand
cover only ~400-2000 of the 2×16384 pixels (a pen ~20), so the cloud is usually padded, and a 64×64 render would
leave a quarter of the points. Depth-only renders pass ``shadow=0`` (PyBullet's default, but the setting sticks
per client, and a shadow pass costs ~40% more). Farthest-point sampling uses ``fpsample`` (bucket/KD-line
QuickFPS) from a fixed start index, so the same scene always gives the same cloud.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import fpsample
import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

_BODY_BITS = (1 << 24) - 1
_SEG_FLAGS = pybullet.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX

_CORNERS = np.array([[(k >> axis) & 1 for axis in range(3)] for k in range(8)], dtype=bool)  # of a box
Window = tuple[int, int, int, int]  # (row0, row1, col0, col1): rows row0..row1-1, columns col0..col1-1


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
    fps_bucket_height: QuickFPS KD-tree height (bucket size 2**h); 3 is the fastest for 1-3k points, with the
        same coverage as exact FPS (the sample differs from height to height but not from run to run).
    window: render only the image window that can hold the tool and the hand (same pixels, less work).
    window_margin: growth of each link box before it is projected, m (covers drawn-only parts such as pins).
    """

    n_points: int = 1024
    crop_min_z: float = 0.01
    crop_max_x: float = 0.5
    fps_bucket_height: int = 3
    window: bool = True
    window_margin: float = 0.01


@dataclass(frozen=True)
class _Geometry:
    view: tuple[float, ...]
    proj: np.ndarray  # (4, 4) projection, column-vector convention
    proj_view: np.ndarray  # (4, 4)
    inv_proj_view: np.ndarray  # (4, 4)
    rays: np.ndarray  # (H, W, 4): inv_proj_view @ [ndc_x, ndc_y, 0, 1] of every pixel centre


def _matrix(flat: Sequence[float]) -> np.ndarray:
    return np.asarray(flat, dtype=np.float64).reshape(4, 4).T  # PyBullet matrices are column-major


def _pixel_ndc(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """NDC x of every column and NDC y of every row (pixel centres; row 0 is the top of the image)."""
    return (2.0 * np.arange(width) + 1.0) / width - 1.0, 1.0 - (2.0 * np.arange(height) + 1.0) / height


@functools.lru_cache(maxsize=64)
def _geometry(camera: CameraConfig) -> _Geometry:
    """Matrices and per-pixel unprojection rays of a camera, computed once (arrays are read-only)."""
    view = tuple(camera.view_matrix())
    proj = _matrix(camera.projection_matrix())
    proj_view = proj @ _matrix(view)
    inv = np.linalg.inv(proj_view)
    u, v = _pixel_ndc(camera.height, camera.width)
    rays = u[None, :, None] * inv[:, 0] + v[:, None, None] * inv[:, 1] + inv[:, 3]
    for array in (proj, proj_view, inv, rays):
        array.setflags(write=False)
    return _Geometry(view=view, proj=proj, proj_view=proj_view, inv_proj_view=inv, rays=rays)


@dataclass
class CameraFrame:
    """One capture: ``rgb`` (H, W, 3) uint8 (or None), ``depth`` (H, W) OpenGL buffer, ``body``/``link`` (H, W).

    ``body`` is -1 for background; ``link`` is -1 for a body's base. ``points`` unprojects every pixel;
    ``points_at(mask)`` only the masked ones (the point cloud keeps ~5% of the pixels, so this is cheaper).
    A windowed capture holds only the pixels of ``window`` (rows row0..row1-1, columns col0..col1-1) of the
    camera's full image; its arrays have the window's shape and the pixels outside it are unknown.
    """

    rgb: np.ndarray | None
    depth: np.ndarray
    body: np.ndarray
    link: np.ndarray
    inv_proj_view: np.ndarray
    window: Window | None = None  # None: the arrays are the whole image
    rays: np.ndarray | None = None  # (H, W, 4) per-pixel rays of the whole image (see _geometry)

    def points_at(self, mask: np.ndarray) -> np.ndarray:
        """(M, 3) world points of the pixels where ``mask`` (same shape as ``depth``) is true."""
        rows, cols = np.nonzero(mask)
        z = 2.0 * self.depth[rows, cols].astype(np.float64) - 1.0
        if self.window is not None:
            rows, cols = rows + self.window[0], cols + self.window[2]
        if self.rays is not None:
            world = self.rays[rows, cols] + z[:, None] * self.inv_proj_view[:, 2]
        else:
            if self.window is not None:
                raise ValueError("a windowed frame needs its camera's rays to unproject")
            height, width = self.depth.shape
            ndc = np.stack([(2.0 * cols + 1.0) / width - 1.0, 1.0 - (2.0 * rows + 1.0) / height, z,
                            np.ones(len(rows))], axis=-1)
            world = ndc @ self.inv_proj_view.T
        return world[:, :3] / world[:, 3:4]

    @property
    def points(self) -> np.ndarray:
        """(h, w, 3) world points of every pixel (of the window, for a windowed frame)."""
        return self.points_at(np.ones(self.depth.shape, dtype=bool)).reshape(*self.depth.shape, 3)


def depth_to_world(depth: np.ndarray, view: Sequence[float], proj: Sequence[float]) -> np.ndarray:
    """(H, W) OpenGL depth buffer in [0, 1] -> (H, W, 3) world points, through the inverse of proj·view."""
    height, width = depth.shape
    u, v = _pixel_ndc(height, width)
    ndc_x, ndc_y = np.meshgrid(u, v)
    ndc = np.stack([ndc_x, ndc_y, 2.0 * depth - 1.0, np.ones_like(depth)], axis=-1).reshape(-1, 4)
    world = ndc @ np.linalg.inv(_matrix(proj) @ _matrix(view)).T
    return (world[:, :3] / world[:, 3:4]).reshape(height, width, 3)


def window_projection(camera: CameraConfig, window: Window) -> np.ndarray:
    """(4, 4) off-axis projection that renders ``window`` of the camera's image on a window-sized canvas.

    It is the camera's projection followed by an affine map of NDC x, y (depth untouched), so pixel (i, j) of
    the window sees exactly what pixel (row0 + i, col0 + j) of the full image sees.
    """
    row0, row1, col0, col1 = window
    width, height = camera.width, camera.height
    crop = np.eye(4)
    crop[0, 0], crop[0, 3] = width / (col1 - col0), (width - col0 - col1) / (col1 - col0)
    crop[1, 1], crop[1, 3] = height / (row1 - row0), (row0 + row1 - height) / (row1 - row0)
    return crop @ _geometry(camera).proj


def _decode(seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    background = seg < 0
    body = np.where(background, -1, seg & _BODY_BITS)
    link = np.where(background, -1, (seg >> 24) - 1)
    return body, link


def capture(client: BulletClient, camera: CameraConfig, rgb: bool = True, window: Window | None = None
            ) -> CameraFrame:
    """Render one camera with the CPU TinyRenderer (only ``window`` of its image when given).

    ``depth`` is the float32 buffer PyBullet returns. Without ``rgb`` the render asks for no shadow pass
    (PyBullet's default, but a client keeps the last setting it was given): a shadow changes the colour image
    only and costs ~40% more.
    """
    geometry = _geometry(camera)
    if window is None or window == (0, camera.height, 0, camera.width):
        width, height, proj, window = camera.width, camera.height, camera.projection_matrix(), None
    else:
        height, width = window[1] - window[0], window[3] - window[2]
        proj = window_projection(camera, window).T.reshape(-1).tolist()
    options = {} if rgb else {"shadow": 0}
    _, _, color, depth, seg = client.getCameraImage(width, height, geometry.view, proj,
                                                    renderer=pybullet.ER_TINY_RENDERER, flags=_SEG_FLAGS,
                                                    **options)
    body, link = _decode(np.asarray(seg, dtype=np.int32).reshape(height, width))
    image = np.asarray(color, dtype=np.uint8).reshape(height, width, 4)[..., :3] if rgb else None
    depth = np.asarray(depth, dtype=np.float32).reshape(height, width)
    return CameraFrame(rgb=image, depth=depth, body=body, link=link, inv_proj_view=geometry.inv_proj_view,
                       window=window, rays=geometry.rays)


def _segment(frame: CameraFrame, objects: Sequence[int], hand_body: int, link_table: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """(is_object, is_hand) masks of a frame; ``link_table[link + 1]`` says whether a hand link is kept."""
    body = frame.body
    if len(objects) <= 4:
        is_object = np.zeros(body.shape, dtype=bool)
        for obj in objects:
            is_object |= body == obj
    else:
        is_object = np.isin(body, objects)
    is_hand = body == hand_body
    if is_hand.any():
        index = frame.link[is_hand] + 1
        kept = index < len(link_table)
        kept[kept] = link_table[index[kept]]
        is_hand[is_hand] = kept
    return is_object, is_hand


def _link_table(hand_links: Collection[int]) -> np.ndarray:
    links = np.asarray(sorted(hand_links), dtype=np.int64)
    table = np.zeros(int(links.max(initial=-1)) + 2, dtype=bool)
    table[links + 1] = True
    return table


def scene_pointcloud(frames: Sequence[CameraFrame], object_bodies: Collection[int], hand_body: int,
                     hand_links: Collection[int], config: PointCloudConfig | None = None) -> tuple[np.ndarray,
                                                                                                   np.ndarray]:
    """Tool and hand points of the captured frames, sampled to a fixed size.

    Returns:
        points (N, 3) float32 world metres and labels (N, 2) float32 one-hot [is_object, is_hand]. When no
        point survives the masks, both are zeros (a policy then sees an empty scene rather than a crash).
    """
    objects = sorted(object_bodies)
    link_table = _link_table(hand_links)
    masks = [_segment(frame, objects, hand_body, link_table) for frame in frames]
    return _cloud(frames, masks, config or PointCloudConfig())


def _cloud(frames: Sequence[CameraFrame], masks: Sequence[tuple[np.ndarray, np.ndarray]],
           config: PointCloudConfig) -> tuple[np.ndarray, np.ndarray]:
    kept_points, kept_labels = [], []
    for frame, (is_object, is_hand) in zip(frames, masks, strict=True):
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


def link_boxes(client: BulletClient, object_bodies: Collection[int], hand_body: int,
               hand_links: Collection[int]) -> np.ndarray:
    """(N, 2, 3) world AABBs (min, max) of every link of the objects and of the kept hand links."""
    boxes = [client.getAABB(body, link) for body in sorted(object_bodies)
             for link in range(-1, client.getNumJoints(body))]
    boxes += [client.getAABB(hand_body, link) for link in sorted(hand_links)]
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 2, 3)


def _corners(boxes: np.ndarray, margin: float) -> np.ndarray:
    """(8N, 4) homogeneous corners of the boxes (N, 2, 3) grown by ``margin``."""
    lo = boxes[:, 0] - margin
    corners = lo[:, None, :] + _CORNERS[None] * (boxes[:, 1] + margin - lo)[:, None, :]
    return np.concatenate([corners.reshape(-1, 3), np.ones((corners.shape[0] * 8, 1))], axis=1)


def _window_of(camera: CameraConfig, corners: np.ndarray) -> Window | None:
    if len(corners) == 0:
        return None
    clip = corners @ _geometry(camera).proj_view[[0, 1, 3]].T
    if clip[:, 2].min() <= camera.near:  # a corner at or behind the near plane: its projection is unbounded
        return (0, camera.height, 0, camera.width)
    x = (clip[:, 0] / clip[:, 2] + 1.0) * (camera.width / 2.0)
    y = (1.0 - clip[:, 1] / clip[:, 2]) * (camera.height / 2.0)
    col0, col1 = max(math.floor(x.min()) - 1, 0), min(math.ceil(x.max()) + 1, camera.width)
    row0, row1 = max(math.floor(y.min()) - 1, 0), min(math.ceil(y.max()) + 1, camera.height)
    if col1 <= col0 or row1 <= row0:
        return None
    return (row0, row1, col0, col1)


def cloud_window(camera: CameraConfig, boxes: np.ndarray, margin: float = 0.0) -> Window | None:
    """The pixel window of ``camera`` that holds every box (N, 2, 3) grown by ``margin`` m, plus one pixel.

    Returns the full image when a box reaches behind the near plane, and None when no box is in view.
    """
    return _window_of(camera, _corners(boxes, margin))


def _empty_frame(camera: CameraConfig) -> CameraFrame:
    geometry = _geometry(camera)
    empty = np.zeros((0, 0), dtype=np.int32)
    return CameraFrame(rgb=None, depth=np.zeros((0, 0), np.float32), body=empty, link=empty,
                       inv_proj_view=geometry.inv_proj_view, window=(0, 0, 0, 0), rays=geometry.rays)


def _cut_at_border(frame: CameraFrame, camera: CameraConfig, mask: np.ndarray) -> bool:
    """Whether kept pixels touch an edge of the window that is not an edge of the image (something was cut)."""
    if frame.window is None or mask.size == 0:
        return False
    row0, row1, col0, col1 = frame.window
    return bool((row0 > 0 and mask[0].any()) or (row1 < camera.height and mask[-1].any())
                or (col0 > 0 and mask[:, 0].any()) or (col1 < camera.width and mask[:, -1].any()))


def capture_pointcloud(client: BulletClient, cameras: Sequence[CameraConfig], object_bodies: Collection[int],
                       hand_body: int, hand_links: Collection[int], config: PointCloudConfig | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Render the cameras (depth and segmentation only) and return the cloud of :func:`scene_pointcloud`.

    With ``config.window`` each camera renders only the window that can hold the objects and the hand (see
    :func:`cloud_window`); should a kept pixel touch the window's edge anyway (a drawn-only part reaching out of
    the grown link boxes), that camera is rendered whole, so the cloud is always the full image's cloud.
    """
    config = config or PointCloudConfig()
    objects = sorted(object_bodies)
    link_table = _link_table(hand_links)
    corners = _corners(link_boxes(client, objects, hand_body, hand_links), config.window_margin) \
        if config.window else None
    frames, masks = [], []
    for camera in cameras:
        window = _window_of(camera, corners) if corners is not None else None
        if corners is not None and window is None:
            frame = _empty_frame(camera)
        else:
            frame = capture(client, camera, rgb=False, window=window)
        mask = _segment(frame, objects, hand_body, link_table)
        if _cut_at_border(frame, camera, mask[0] | mask[1]):
            frame = capture(client, camera, rgb=False)
            mask = _segment(frame, objects, hand_body, link_table)
        frames.append(frame)
        masks.append(mask)
    return _cloud(frames, masks, config)
