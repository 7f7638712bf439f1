"""Loading tools into PyBullet: joints by name, masses and inertias from file, frames, cache, clearances."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pybullet
import pytest
from pybullet_utils.bullet_client import BulletClient

from dexcraft_pb.sim.pose import Pose
from dexcraft_pb.tools import TOOL_NAMES, load_tool, resolve_spec, tool_params, urdf_file

PYBULLET_JOINT_TYPES = {"revolute": pybullet.JOINT_REVOLUTE, "prismatic": pybullet.JOINT_PRISMATIC}
TILTED = Pose((0.2, -0.1, 0.4), (0.1, -0.2, 0.3, 0.927))


def _unit(pose: Pose) -> Pose:
    q = np.asarray(pose.q_xyzw) / np.linalg.norm(pose.q_xyzw)
    return Pose(pose.p, tuple(float(v) for v in q))


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_loads_with_named_functional_joint(client: BulletClient, name: str) -> None:
    tool = load_tool(client, name, Pose((-0.1, 0.0, 0.3)))
    spec = tool.spec
    info = client.getJointInfo(tool.body_id, tool.joint_index)
    assert info[1].decode() == spec.joint_name
    assert info[2] == PYBULLET_JOINT_TYPES[spec.joint_type]
    assert (info[8], info[9]) == pytest.approx((spec.lower, spec.upper))
    assert info[12].decode() == spec.moving_link
    assert set(tool.link_ids) == {link.name for link in spec.params.build().links}
    assert tool.joint_position() == pytest.approx(spec.rest)


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_masses_and_inertias_come_from_the_file(client: BulletClient, name: str) -> None:
    tool = load_tool(client, name, Pose((0.0, 0.0, 0.3)))
    robot = tool.spec.params.build()
    for link in robot.links:
        mass, _, inertia = client.getDynamicsInfo(tool.body_id, tool.link_ids[link.name])[:3]
        assert mass == pytest.approx(link.mass)
        assert min(inertia) > 0.0
        assert max(inertia) < 1e-2  # a 1 kg default link would show up here
    low, high = tool.spec.mass_range
    assert low <= tool.total_mass() <= high


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_pose_is_the_tool_frame(client: BulletClient, name: str) -> None:
    """``pose()`` returns the URDF base frame that was asked for, not PyBullet's centre-of-mass frame."""
    pose = _unit(TILTED)
    tool = load_tool(client, name, pose, fixed_base=True)
    got = tool.pose()
    assert got.p == pytest.approx(pose.p, abs=1e-6)
    assert abs(float(np.dot(got.q_xyzw, pose.q_xyzw))) == pytest.approx(1.0, abs=1e-6)
    moved = Pose((0.0, 0.1, 0.2))
    tool.reset(moved, joint_position=tool.spec.threshold)
    assert tool.pose().p == pytest.approx(moved.p, abs=1e-6)
    assert tool.joint_position() == pytest.approx(tool.spec.threshold)
    assert tool.is_triggered() == tool.spec.is_triggered(tool.spec.threshold)


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_functional_point_is_on_the_moving_part(client: BulletClient, name: str) -> None:
    tool = load_tool(client, name, _unit(TILTED), fixed_base=True)
    point, direction = tool.functional_point_world()
    assert np.linalg.norm(direction) == pytest.approx(1.0)
    # Matches the spec's tool-frame point at rest, mapped through the tool pose.
    expected = tool.pose().matrix() @ np.array([*tool.spec.functional_point, 1.0])
    assert point == pytest.approx(expected[:3], abs=1e-6)
    # A probe sphere 1 mm outside the surface, on the push side, is 1 mm from the moving link.
    radius = 0.001
    shape = client.createCollisionShape(pybullet.GEOM_SPHERE, radius=radius)
    marker = client.createMultiBody(0.0, shape, basePosition=(point - direction * 2 * radius).tolist())
    closest = client.getClosestPoints(marker, tool.body_id, 0.01, linkIndexB=tool.joint_index)
    assert min(c[8] for c in closest) == pytest.approx(radius, abs=2e-4)


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_parts_never_touch_over_the_joint_range(client: BulletClient, name: str) -> None:
    tool = load_tool(client, name, Pose((0.0, 0.0, 0.5)), fixed_base=True)
    spec = tool.spec
    for q in np.linspace(spec.lower, spec.upper, 31):
        client.resetJointState(tool.body_id, tool.joint_index, float(q))
        near = client.getClosestPoints(tool.body_id, tool.body_id, 0.0, -1, tool.joint_index)
        assert not near, f"{name}: parts touch at q = {q:.4f}"


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_physical_stop_just_past_the_pressed_end(client: BulletClient, name: str) -> None:
    """The far end of the range has real geometry behind it (the lighter's lid meets its case at about pi)."""
    tool = load_tool(client, name, Pose((0.0, 0.0, 0.5)), fixed_base=True)
    spec = tool.spec
    sign = 1.0 if spec.direction == ">=" else -1.0
    margin = {"revolute": 0.05, "prismatic": 0.002}[spec.joint_type]
    if name == "lighter":
        margin = np.pi - spec.upper + 0.02
    client.resetJointState(tool.body_id, tool.joint_index, spec.pressed_end + sign * margin)
    assert client.getClosestPoints(tool.body_id, tool.body_id, 0.0, -1, tool.joint_index)


def test_urdf_cache_is_content_hashed(tmp_path: os.PathLike[str]) -> None:
    robot = tool_params("lighter").build()
    path = urdf_file(robot, tmp_path)
    assert path.name.startswith("lighter-") and path.suffix == ".urdf"
    stamp = path.stat().st_mtime_ns
    assert urdf_file(robot, tmp_path) == path
    assert path.stat().st_mtime_ns == stamp  # found, not rewritten
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no temporary files left behind


def test_spec_and_params_load_the_same_tool(client: BulletClient) -> None:
    spec = resolve_spec("pen")
    by_spec = load_tool(client, spec, Pose((0.0, 0.0, 0.2)))
    by_params = load_tool(client, tool_params("pen"), Pose((0.2, 0.0, 0.2)))
    assert by_spec.spec == by_params.spec
    files = {client.getBodyInfo(b.body_id)[1] for b in (by_spec, by_params)}
    assert files == {b"pen"}


def test_unwritable_default_cache_falls_back_to_temp(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from dexcraft_pb.tools import loader

    locked = tmp_path / "read_only_home"
    real_write = loader.write_atomic

    def write(path: Path, text: str) -> Path:
        if locked in Path(path).parents:
            raise PermissionError(13, "read-only", str(path))
        return real_write(path, text)

    monkeypatch.setattr(loader, "write_atomic", write)
    monkeypatch.setattr(loader.tempfile, "gettempdir", lambda: str(tmp_path / "tmp"))
    monkeypatch.setenv("DEXCRAFT_PB_CACHE", str(locked))
    path = urdf_file(tool_params("pen").build())
    assert path.is_file() and (tmp_path / "tmp") in path.parents
    with pytest.raises(PermissionError):  # an explicit folder is never silently replaced
        urdf_file(tool_params("pen").build(), locked)
