"""Tools resting on the table (world z = 0) as the tasks spawn them stay put."""

from __future__ import annotations

import numpy as np
import pytest
from pybullet_utils.bullet_client import BulletClient
from scipy.spatial.transform import Rotation

from dexcraft_pb.sim.pose import Pose
from dexcraft_pb.tools import TOOL_NAMES, load_fixture, load_tool, resolve_spec, support_for

from .physics import add_table, step

MAX_DRIFT_M = 0.005
MAX_TILT_RAD = np.radians(5.0)


def _settle(client: BulletClient, name: str, pose: Pose, with_support: bool) -> tuple[float, float, float]:
    """(drift m, rotation rad, final joint position) over 2 s for a free tool placed at ``pose``."""
    add_table(client)
    support = support_for(name) if with_support else None
    if support is not None:
        pose = Pose((pose.p[0], pose.p[1], pose.p[2] + support.tool_lift), pose.q_xyzw)
        load_fixture(client, support.fixture, support.world_pose(pose))
    tool = load_tool(client, name, pose)
    start = tool.pose()
    step(client, 2.0)
    end = tool.pose()
    drift = float(np.linalg.norm(np.subtract(end.p, start.p)))
    turn = float((Rotation.from_quat(end.q_xyzw) * Rotation.from_quat(start.q_xyzw).inv()).magnitude())
    return drift, turn, tool.joint_position()


@pytest.mark.parametrize("name", TOOL_NAMES)
@pytest.mark.parametrize("yaw", [0.0, 0.5])
def test_tool_at_spawn_is_stable(client: BulletClient, name: str, yaw: float) -> None:
    """Spawned as the tasks do: on the table at (-0.1, 0), pliers on their block, the pen in its stand."""
    spec = resolve_spec(name)
    drift, turn, q = _settle(client, name, spec.rest_pose((-0.1, 0.0), yaw=yaw), with_support=True)
    assert drift < MAX_DRIFT_M
    assert turn < MAX_TILT_RAD
    assert q == pytest.approx(spec.rest, abs=0.01 if spec.joint_type == "revolute" else 5e-4)


@pytest.mark.parametrize("name", ["spray_bottle", "lighter", "dispenser", "pliers", "stapler"])
def test_tool_on_bare_table_is_stable(client: BulletClient, name: str) -> None:
    """Without fixtures too (the pen alone stands on its 2.5 mm tip and falls, like a real pen)."""
    spec = resolve_spec(name)
    drift, turn, _ = _settle(client, name, spec.rest_pose((-0.1, 0.0)), with_support=False)
    assert drift < MAX_DRIFT_M
    assert turn < MAX_TILT_RAD


def test_stapler_upright_is_stable(client: BulletClient) -> None:
    spec = resolve_spec("stapler")
    height = spec.params.height  # type: ignore[attr-defined]
    drift, turn, q = _settle(client, "stapler", Pose((-0.1, 0.0, height / 2)), with_support=False)
    assert drift < MAX_DRIFT_M
    assert turn < MAX_TILT_RAD
    assert q == pytest.approx(spec.rest, abs=0.01)  # the spring holds the arm up against its weight
