from __future__ import annotations

import numpy as np
import pybullet
import pytest

from dexcraft_pb.robots.joint_orders import LEAP_KEYPOINT_LINKS
from dexcraft_pb.robots.xarm6_leap import XArm6Leap
from dexcraft_pb.sim import cameras
from dexcraft_pb.sim.cameras import (
    DEFAULT_CAMERAS,
    CameraConfig,
    PointCloudConfig,
    capture,
    capture_pointcloud,
    cloud_window,
    depth_to_world,
    link_boxes,
    scene_pointcloud,
)

BOX_HALF = (0.03, 0.02, 0.05)
BOX_CENTRE = (-0.1, 0.0, 0.05)


def _scene(client):
    table_shape = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[0.6, 0.6, 0.01])
    client.createMultiBody(0.0, table_shape, table_shape, [-0.2, 0.0, -0.01])
    box_shape = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=BOX_HALF)
    box_visual = client.createVisualShape(pybullet.GEOM_BOX, halfExtents=BOX_HALF)
    box = client.createMultiBody(0.0, box_shape, box_visual, BOX_CENTRE)
    robot = XArm6Leap(client)
    first_hand_link = robot.link_id("palm_lower")
    hand_links = {index for index in robot.link_index.values() if index >= first_hand_link}
    return robot, box, hand_links


def test_depth_unprojection_hits_a_known_plane(client):
    shape = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[2, 2, 0.01])
    client.createMultiBody(0.0, shape, shape, [0.0, 0.0, -0.01])
    frame = capture(client, CameraConfig(eye=(0.0, 0.0, 1.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0)))
    assert np.abs(frame.points[..., 2]).max() < 2e-3  # every pixel lies on the z = 0 surface
    assert depth_to_world(np.full((4, 4), 0.5), CameraConfig((1, 0, 1)).view_matrix(),
                          CameraConfig((1, 0, 1)).projection_matrix()).shape == (4, 4, 3)


@pytest.mark.parametrize("path", ["frames", "window"])
def test_pointcloud_keeps_tool_and_hand_only_and_covers_the_tool(client, path):
    robot, box, hand_links = _scene(client)
    if path == "frames":
        frames = [capture(client, cam) for cam in DEFAULT_CAMERAS]
        points, labels = scene_pointcloud(frames, {box}, robot.body, hand_links)
    else:
        points, labels = capture_pointcloud(client, DEFAULT_CAMERAS, {box}, robot.body, hand_links)
    assert points.shape == (1024, 3) and labels.shape == (1024, 2)
    assert np.all(labels.sum(-1) == 1)  # every point is the tool or the hand: no table, arm or background
    obj = points[labels[:, 0] == 1]
    lo, hi = np.array(BOX_CENTRE) - BOX_HALF, np.array(BOX_CENTRE) + BOX_HALF
    # On the tool's known geometry, within about half a pixel footprint (~4.5 mm at 0.6 m, 128 px, 90°).
    assert np.all(obj >= lo - 6e-3) and np.all(obj <= hi + 6e-3)
    assert len(obj) > 60
    # The visible faces are covered: the object points span the box's width, depth and height.
    span = obj.max(0) - obj.min(0)
    assert np.all(span > 0.8 * (hi - lo) - np.array([0, 0, 0.01]))
    hand = points[labels[:, 1] == 1]
    palm = np.array(robot.link_pose("palm_lower").p)
    assert len(hand) > 50 and np.linalg.norm(hand - palm, axis=1).max() < 0.25
    kp = robot.link_positions(LEAP_KEYPOINT_LINKS)
    assert np.linalg.norm(hand.mean(0) - kp.mean(0)) < 0.08


def test_pointcloud_is_deterministic_and_pads_small_scenes(client):
    robot, box, hand_links = _scene(client)
    frames = [capture(client, cam, rgb=False) for cam in DEFAULT_CAMERAS]
    a = scene_pointcloud(frames, {box}, robot.body, hand_links)
    b = scene_pointcloud(frames, {box}, robot.body, hand_links)
    np.testing.assert_array_equal(a[0], b[0])
    small = scene_pointcloud(frames, {box}, robot.body, set(), PointCloudConfig(n_points=50_000))
    assert small[0].shape == (50_000, 3) and np.all(small[1][:, 0] == 1)
    empty = scene_pointcloud(frames, {9999}, robot.body, set())
    assert np.all(empty[0] == 0) and np.all(empty[1] == 0)


@pytest.mark.parametrize("camera", DEFAULT_CAMERAS)
def test_rgb_is_uint8_image(client, camera):
    _scene(client)
    frame = capture(client, camera)
    assert frame.rgb.shape == (128, 128, 3) and frame.rgb.dtype == np.uint8 and frame.rgb.std() > 5


def test_window_render_is_the_full_render_cropped(client):
    _scene(client)
    for camera in DEFAULT_CAMERAS:
        full = capture(client, camera, rgb=False)
        for window in [(40, 90, 30, 100), (10, 37, 77, 128), (5, 6, 5, 9)]:
            part = capture(client, camera, rgb=False, window=window)
            rows, cols = slice(window[0], window[1]), slice(window[2], window[3])
            assert part.depth.shape == (window[1] - window[0], window[3] - window[2])
            np.testing.assert_array_equal(part.body, full.body[rows, cols])
            np.testing.assert_array_equal(part.link, full.link[rows, cols])
            np.testing.assert_allclose(part.depth, full.depth[rows, cols], rtol=0, atol=1e-6)
            np.testing.assert_allclose(part.points, full.points[rows, cols], rtol=0, atol=1e-5)


def _padded(config=None):
    return config or PointCloudConfig(n_points=50_000)  # no sampling: the clouds keep every pixel, in order


def test_windowed_cloud_is_the_full_cloud(client):
    robot, box, hand_links = _scene(client)
    frames = [capture(client, cam, rgb=False) for cam in DEFAULT_CAMERAS]
    full = scene_pointcloud(frames, {box}, robot.body, hand_links, _padded())
    windowed = capture_pointcloud(client, DEFAULT_CAMERAS, {box}, robot.body, hand_links, _padded())
    unwindowed = capture_pointcloud(client, DEFAULT_CAMERAS, {box}, robot.body, hand_links,
                                    PointCloudConfig(n_points=50_000, window=False))
    np.testing.assert_array_equal(windowed[1], full[1])
    np.testing.assert_allclose(windowed[0], full[0], rtol=0, atol=1e-5)
    np.testing.assert_array_equal(unwindowed[0], full[0])
    boxes = link_boxes(client, {box}, robot.body, hand_links)
    for camera in DEFAULT_CAMERAS:
        row0, row1, col0, col1 = cloud_window(camera, boxes, 0.01)
        assert (row1 - row0) * (col1 - col0) < 0.5 * camera.width * camera.height  # the point of the window


def test_window_that_cuts_the_scene_falls_back_to_the_full_image(client, monkeypatch):
    robot, box, hand_links = _scene(client)
    full = scene_pointcloud([capture(client, cam, rgb=False) for cam in DEFAULT_CAMERAS], {box}, robot.body,
                            hand_links, _padded())
    centre = np.array(BOX_CENTRE)
    # Boxes that hold only the middle of the tool: its other pixels touch the window's edge.
    monkeypatch.setattr(cameras, "link_boxes", lambda *args: np.array([[centre - 0.005, centre + 0.005]]))
    cut = capture_pointcloud(client, DEFAULT_CAMERAS, {box}, robot.body, hand_links, _padded())
    np.testing.assert_array_equal(cut[0], full[0])


def test_cloud_window_edge_cases():
    camera = DEFAULT_CAMERAS[0]
    behind = np.array([[[0.5, -0.1, 0.7], [0.6, 0.1, 0.8]]])  # above and behind the camera
    assert cloud_window(camera, behind) == (0, camera.height, 0, camera.width)
    outside = np.array([[[-0.1, 3.0, 0.0], [0.0, 3.1, 0.1]]])  # far to the side, out of view
    assert cloud_window(camera, outside) is None
    assert cloud_window(camera, np.zeros((0, 2, 3))) is None


def test_pointcloud_observations_are_bitwise_repeatable(client):
    robot, box, hand_links = _scene(client)
    a = capture_pointcloud(client, DEFAULT_CAMERAS, {box}, robot.body, hand_links)
    b = capture_pointcloud(client, DEFAULT_CAMERAS, {box}, robot.body, hand_links)
    assert a[0].dtype == np.float32 and a[0].shape == (1024, 3) and a[1].shape == (1024, 2)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
