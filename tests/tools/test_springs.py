"""Return springs, fingertip presses and physical stops, measured in simulation."""

from __future__ import annotations

import numpy as np
import pybullet
import pytest
from pybullet_utils.bullet_client import BulletClient
from scipy.spatial.transform import Rotation

from dexcraft_pb.sim.pose import Pose
from dexcraft_pb.tools import TOOL_NAMES, ToolSpec, load_tool

from .physics import make_probe, press, record, step

# Fingertip-sized pushes (brief: 0.15-0.3 N·m or about 5 N); the hard press is what a stalled LEAP finger
# at 0.95 N·m per joint can reach (about 18 N at the spray trigger pad).
FINGER_TORQUE, FINGER_FORCE = 0.2, 5.0
HARD_TORQUE, HARD_FORCE = 0.5, 15.0

# Six axis-aligned orientations: gravity along every tool axis, both ways.
ORIENTATIONS = [
    (0, 0, 0),
    (np.pi, 0, 0),
    (np.pi / 2, 0, 0),
    (-np.pi / 2, 0, 0),
    (0, np.pi / 2, 0),
    (0, -np.pi / 2, 0),
]


def _rest_tolerance(spec: ToolSpec) -> float:
    return 0.01 if spec.joint_type == "revolute" else 5e-4


def _pose(rpy: tuple[float, float, float]) -> Pose:
    quat = Rotation.from_euler("xyz", rpy).as_quat()
    return Pose((0.0, 0.0, 0.5), tuple(float(v) for v in quat))


@pytest.mark.parametrize("name", TOOL_NAMES)
@pytest.mark.parametrize("rpy", ORIENTATIONS, ids=["up", "down", "roll+", "roll-", "pitch+", "pitch-"])
def test_spring_returns_from_far_end_within_1s(client: BulletClient, name: str, rpy: tuple) -> None:
    tool = load_tool(client, name, _pose(rpy), fixed_base=True, joint_position=None)
    spec = tool.spec
    tool.reset(tool.pose(), joint_position=spec.pressed_end)
    step(client, 1.0)
    assert tool.joint_position() == pytest.approx(spec.rest, abs=_rest_tolerance(spec))


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_fingertip_press_triggers_and_release_returns(client: BulletClient, name: str) -> None:
    tool = load_tool(client, name, _pose((0.0, 0.0, 0.0)), fixed_base=True)
    spec = tool.spec
    probe = make_probe(client, tool)
    press(client, probe, tool, FINGER_TORQUE if spec.joint_type == "revolute" else FINGER_FORCE)
    trace = record(client, tool, 1.5)
    assert spec.is_triggered(trace[-1]), f"{name}: q = {trace[-1]:.4f} after 1.5 s of pressing"
    client.removeBody(probe)
    step(client, 1.0)
    assert tool.joint_position() == pytest.approx(spec.rest, abs=_rest_tolerance(spec))
    assert not tool.is_triggered()


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_hard_press_is_held_by_the_stop(client: BulletClient, name: str) -> None:
    tool = load_tool(client, name, _pose((0.0, 0.0, 0.0)), fixed_base=True)
    spec = tool.spec
    probe = make_probe(client, tool, tip_mass=0.05)  # the thumb tip, the heaviest LEAP fingertip
    press(client, probe, tool, HARD_TORQUE if spec.joint_type == "revolute" else HARD_FORCE)
    trace = np.asarray(record(client, tool, 1.5))
    overrun = 0.05 if spec.joint_type == "revolute" else 0.002
    assert trace.max() <= spec.upper + overrun
    assert trace.min() >= spec.lower - overrun


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_apply_spring_restores_the_motor(client: BulletClient, name: str) -> None:
    """After something else drove the joint motor, ``apply_spring`` puts the spring back."""
    tool = load_tool(client, name, _pose((0.0, 0.0, 0.0)), fixed_base=True)
    spec = tool.spec
    client.setJointMotorControl2(tool.body_id, tool.joint_index, pybullet.VELOCITY_CONTROL, force=0.0)
    tool.reset(tool.pose(), joint_position=spec.pressed_end)
    tool.apply_spring()
    step(client, 1.0)
    assert tool.joint_position() == pytest.approx(spec.rest, abs=_rest_tolerance(spec))
