"""Task-specific grasp geometry of the experts, checked against the simulated hand and the tools: the pliers
pinch, the stapler's open hand around the stapler, the pen's grasp angles and its planning."""

from __future__ import annotations

import numpy as np
import pytest
from pybullet_utils.bullet_client import BulletClient

from dexcraft_pb.experts.pen import GRASP_ANGLES_DEG, PenExpert
from dexcraft_pb.experts.pen import grasp_in_tool as pen_grasp_in_tool
from dexcraft_pb.experts.pliers import PINCH_DEPTH, PINCH_Y, PRESHAPE, THUMB_PAD_FACE_X
from dexcraft_pb.experts.stapler import OPEN
from dexcraft_pb.experts.stapler import grasp_in_tool as stapler_grasp_in_tool
from dexcraft_pb.registration import make
from dexcraft_pb.robots.leap_fingers import TIP_LINKS, leap_finger
from dexcraft_pb.robots.xarm6_leap import XArm6Leap
from dexcraft_pb.tools.registry import resolve_spec


def _pads_in_palm(robot: XArm6Leap, fingers: tuple[str, ...]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per finger, its pad centre and outward normal (the tip link's -x) in the palm frame, as simulated."""
    palm_inv = np.linalg.inv(robot.tcp_pose().matrix())
    pads = {}
    for finger in fingers:
        frame = palm_inv @ robot.link_pose(TIP_LINKS[finger]).matrix()
        centre = frame[:3, :3] @ leap_finger(finger).pad_centre_local + frame[:3, 3]
        pads[finger] = (centre, frame[:3, :3] @ np.array([-1.0, 0.0, 0.0]))
    return pads


def test_pliers_pinch_geometry_matches_the_hand(client: BulletClient) -> None:
    # The grasp pose is computed from constants measured on the pre-shaped hand; they must match the URDF.
    robot = XArm6Leap(client)
    q = robot.joint_positions()
    q[6:] = PRESHAPE
    robot.reset_joints(q)  # a kinematics check on a scratch scene, not an episode
    pads = _pads_in_palm(robot, ("thumb", "index"))
    thumb_centre, thumb_normal = pads["thumb"]
    np.testing.assert_allclose(thumb_normal, [1.0, 0.0, 0.0], atol=0.02)  # thumb pad faces the index
    assert thumb_centre[0] + leap_finger("thumb").pad_radius == pytest.approx(THUMB_PAD_FACE_X, abs=1e-3)
    for centre, _ in pads.values():
        assert centre[1] == pytest.approx(PINCH_Y, abs=2e-3)
        assert -centre[2] == pytest.approx(PINCH_DEPTH, abs=3e-3)
    np.testing.assert_allclose(pads["index"][1], [-1.0, 0.0, 0.0], atol=0.1)


def test_stapler_open_hand_straddles_the_stapler(client: BulletClient) -> None:
    # Pre-shaped at the grasp pose, the thumb pad must sit just outside the arm's top face and the index pad just
    # outside the base's bottom face (tool z), with nothing inside the stapler.
    params = resolve_spec("stapler").params
    half_height = params.height / 2
    robot = XArm6Leap(client)
    q = robot.joint_positions()
    q[6:] = OPEN
    robot.reset_joints(q)  # a kinematics check on a scratch scene, not an episode
    palm_in_tool = stapler_grasp_in_tool()  # maps palm coordinates to stapler coordinates
    centres = {finger: palm_in_tool[:3, :3] @ centre + palm_in_tool[:3, 3]
               for finger, (centre, _) in _pads_in_palm(robot, ("thumb", "index")).items()}
    thumb, index = centres["thumb"], centres["index"]
    pad_radius = leap_finger("thumb").pad_radius
    # Arm top above the thumb, with the arm open: the hinge axis, then along the arm tilted by the rest angle.
    hinge_x = -params.length / 2 + params.hinge_x
    hinge_z = params.hinge_height - half_height
    along = (thumb[0] - hinge_x) / np.cos(params.open_angle)
    arm_top = hinge_z + along * np.sin(params.open_angle) + params.arm_above * np.cos(params.open_angle)
    assert 0.002 < thumb[2] - pad_radius - arm_top < 0.015  # just above the arm top
    assert 0.002 < -half_height - (index[2] + pad_radius) < 0.015  # just below the base bottom
    assert abs(thumb[0] - index[0]) < 0.005  # the pinch is straight across the stapler's height
    assert abs(thumb[1]) < 0.01 and abs(index[1]) < 0.01  # about mid-width


def test_pen_plan_picks_an_allowed_grasp_angle_and_leaves_the_scene_untouched() -> None:
    with make("pen") as env:
        env.reset(seed=3)
        before = (env.tool.pose(), env.robot.joint_positions())
        expert = PenExpert(env)
        expert.reset()  # plans: arm IK and disc checks only, no simulation
        assert round(np.degrees(expert.grasp_angle)) in {round(a) for a in GRASP_ANGLES_DEG}
        assert env.tool.pose() == before[0]
        np.testing.assert_array_equal(env.robot.joint_positions(), before[1])


def test_pen_grasp_keeps_the_pen_axis_along_palm_y() -> None:
    for angle in np.radians(GRASP_ANGLES_DEG):
        palm_in_tool = pen_grasp_in_tool(angle)
        # The palm's y axis (index on top) runs along the pen axis, so the index adduction clicks along it.
        np.testing.assert_allclose(palm_in_tool[:3, 1], [0.0, 0.0, 1.0], atol=1e-12)
