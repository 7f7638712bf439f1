"""Fixtures: stated sizes, where the reference objects sit, and ghosts that have nothing to collide with."""

from __future__ import annotations

import numpy as np
import pybullet
import pytest
from pybullet_utils.bullet_client import BulletClient

from dexcraft_pb.sim.pose import Pose
from dexcraft_pb.sim.urdf import robot_to_urdf
from dexcraft_pb.tools import (
    TOOL_NAMES,
    Cloth,
    PenStand,
    PliersBlock,
    ghost_robot,
    load_fixture,
    load_ghost,
    load_tool,
    reference_for,
    resolve_spec,
    support_for,
    tool_params,
)

from .physics import add_table, step


def _extent(client: BulletClient, body: int) -> np.ndarray:
    """Full extents of a body of axis-aligned boxes, from the collision shapes PyBullet actually built."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for shape in client.getCollisionShapeData(body, -1):
        assert shape[2] == pybullet.GEOM_BOX
        half, centre = np.asarray(shape[3]) / 2, np.asarray(shape[5])
        lo, hi = np.minimum(lo, centre - half), np.maximum(hi, centre + half)
    return hi - lo


@pytest.mark.parametrize(
    ("fixture", "size"),
    [(PliersBlock(), (0.04, 0.04, 0.03)), (PenStand(), (0.06, 0.06, 0.05)), (Cloth(), (0.003, 0.16, 0.16))],
    ids=["pliers_block", "pen_stand", "cloth"],
)
def test_fixture_has_stated_size(client: BulletClient, fixture: object, size: tuple) -> None:
    body = load_fixture(client, fixture, Pose((0.0, 0.0, 0.5)))  # type: ignore[arg-type]
    assert _extent(client, body) == pytest.approx(size, abs=1e-9)
    assert fixture.size == pytest.approx(size)  # type: ignore[attr-defined]


def test_pen_stand_is_a_tube_the_pen_fits(client: BulletClient) -> None:
    placement = support_for("pen")
    assert placement is not None
    stand = placement.fixture
    assert isinstance(stand, PenStand)
    pen = resolve_spec("pen")
    pose = pen.rest_pose((-0.1, 0.0))
    stand_id = load_fixture(client, stand, placement.world_pose(pose))
    assert client.getBasePositionAndOrientation(stand_id)[0][2] == pytest.approx(stand.height / 2)
    tool = load_tool(client, pen, pose)
    assert not client.getClosestPoints(stand_id, tool.body_id, 0.0)
    # Straight down the hole: nothing between the stand's top and the table.
    hit = client.rayTest((-0.1, 0.0, stand.height + 0.01), (-0.1, 0.0, 0.001))[0]
    assert hit[0] in (-1, tool.body_id)


def test_pliers_block_sits_on_the_table_under_the_pliers() -> None:
    placement = support_for("pliers")
    assert placement is not None
    block = placement.fixture
    assert isinstance(block, PliersBlock)
    pose = resolve_spec("pliers").rest_pose((-0.1, 0.0))
    raised = Pose((pose.p[0], pose.p[1], pose.p[2] + placement.tool_lift))
    centre = placement.world_pose(raised).p
    assert centre[2] == pytest.approx(block.size[2] / 2)  # bottom on z = 0, not sunk into the table
    assert placement.tool_lift == pytest.approx(block.size[2])
    assert support_for("lighter") is None


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_reference_object_is_where_the_task_says(client: BulletClient, name: str) -> None:
    """Rays from the marker centre hit the tool where the paper puts the reference object."""
    placement = reference_for(name)
    goal = Pose((-0.1, 0.0, 0.3))
    marker = placement.fixture
    # Markers inside a closing gap are drawn only, so the jaws / the arm can reach the threshold.
    assert marker.collide == (name not in ("pliers", "stapler"))  # type: ignore[union-attr]
    tool = load_tool(client, name, goal, fixed_base=True)
    centre = np.asarray(placement.world_pose(goal).p)
    links = {v: k for k, v in tool.link_ids.items()}

    def first_link(direction: tuple[float, float, float]) -> str | None:
        hit = client.rayTest(centre.tolist(), (centre + 0.3 * np.asarray(direction)).tolist())[0]
        return links[hit[1]] if hit[0] == tool.body_id else None

    if name in ("spray_bottle", "lighter", "dispenser"):
        assert placement.offset.p[0] > 0.05  # in front of the tool (+x)
        assert (
            first_link(tuple(-np.asarray(placement.offset.p) / np.linalg.norm(placement.offset.p)))
            is not None
        )
    elif name == "pen":
        assert first_link((0.0, 0.0, 1.0)) == "barrel"  # just below the tip
    elif name == "pliers":
        assert first_link((0.0, 1.0, 0.0)) == "fixed_half"  # between the jaws
        assert first_link((0.0, -1.0, 0.0)) == "moving_half"
    elif name == "stapler":
        assert first_link((0.0, 0.0, 1.0)) == "arm"  # between the arm and the base
        assert first_link((0.0, 0.0, -1.0)) == "base"


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_ghost_has_no_collision_shapes(client: BulletClient, name: str) -> None:
    text = robot_to_urdf(ghost_robot(tool_params(name).build()))
    assert "<collision>" not in text and "<visual>" in text
    ghost = load_ghost(client, name, Pose((0.0, 0.0, 0.3)), joint_position=resolve_spec(name).threshold)
    for link in range(-1, client.getNumJoints(ghost.body_id)):
        assert client.getCollisionShapeData(ghost.body_id, link) == ()
    colours = {tuple(v[7]) for v in client.getVisualShapeData(ghost.body_id)}
    assert all(a < 1.0 and g > r and g > b for r, g, b, a in colours)  # translucent green
    # A tool at the same pose overlaps the ghost and still feels nothing; the ghost holds its joint.
    tool = load_tool(client, name, Pose((0.0, 0.0, 0.3)), fixed_base=True)
    step(client, 0.5)
    assert not client.getContactPoints(ghost.body_id)
    assert not client.getClosestPoints(ghost.body_id, tool.body_id, 0.01)
    assert ghost.joint_position() == pytest.approx(ghost.spec.threshold, abs=1e-3)
    ghost.place(Pose((0.1, 0.0, 0.4)))
    assert ghost.pose().p == pytest.approx((0.1, 0.0, 0.4), abs=1e-6)
    assert ghost.joint_position() == pytest.approx(ghost.spec.rest)


@pytest.mark.parametrize("name", ["pliers", "pen"])
def test_support_fixture_rests_on_the_table(client: BulletClient, name: str) -> None:
    add_table(client)
    placement = support_for(name)
    assert placement is not None
    spec = resolve_spec(name)
    pose = spec.rest_pose((-0.1, 0.0), yaw=0.3)
    pose = Pose((pose.p[0], pose.p[1], pose.p[2] + placement.tool_lift), pose.q_xyzw)
    body = load_fixture(client, placement.fixture, placement.world_pose(pose))
    start = np.asarray(client.getBasePositionAndOrientation(body)[0])
    step(client, 1.0)
    assert np.linalg.norm(np.asarray(client.getBasePositionAndOrientation(body)[0]) - start) < 1e-3
    assert client.getBodyInfo(body)[1].decode() == placement.fixture.name
