"""Tool descriptions as data: determinism, joint contract, masses, inertials, spring sizes, variants."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from dexcraft_pb.sim.urdf import robot_to_urdf, shapes_aabb
from dexcraft_pb.tools import TOOL_NAMES, resolve_spec, tool_params, urdf_file
from dexcraft_pb.tools.spec import lever_arm

# The paper benchmark's thresholds (reference/dexcraft_benchmark.md §1), adapted to these joint ranges.
EXPECTED = {
    "spray_bottle": ("revolute", ">=", 0.3),
    "lighter": ("revolute", ">=", 0.5),
    "dispenser": ("prismatic", ">=", 0.015),
    "pliers": ("revolute", "<=", 0.05),
    "stapler": ("revolute", "<=", 0.05),
    "pen": ("prismatic", ">=", 0.005),
}


def test_six_tools_in_paper_order() -> None:
    assert TOOL_NAMES == ("spray_bottle", "lighter", "dispenser", "pliers", "stapler", "pen")
    with pytest.raises(ValueError, match="unknown tool"):
        tool_params("hammer")


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_build_is_deterministic(name: str) -> None:
    first = robot_to_urdf(tool_params(name).build())
    second = robot_to_urdf(tool_params(name).build())
    assert first == second
    assert tool_params(name).spec() == tool_params(name).spec()


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_functional_joint_contract(name: str) -> None:
    spec = resolve_spec(name)
    joint_type, direction, threshold = EXPECTED[name]
    joint = spec.params.build().joint(spec.joint_name)
    assert joint.type == spec.joint_type == joint_type
    assert (spec.direction, spec.threshold) == (direction, threshold)
    assert (joint.lower, joint.upper) == (spec.lower, spec.upper)
    assert spec.lower < spec.threshold < spec.upper
    # Rest is the end of the range away from the threshold; the spring pulls there.
    assert spec.rest == (spec.lower if direction == ">=" else spec.upper)
    assert spec.spring.target == spec.rest
    assert not spec.is_triggered(spec.rest)
    assert spec.is_triggered(spec.pressed_end)
    # A finger needs travel past the threshold before the stop: at least 10 % of the range.
    assert abs(spec.pressed_end - spec.threshold) >= 0.1 * (spec.upper - spec.lower)


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_spring_is_finger_sized(name: str) -> None:
    spec = resolve_spec(name)
    if spec.joint_type == "revolute":
        assert 0.01 <= spec.spring.max_force <= 0.1  # N·m: what a 0.95 N·m LEAP index overcomes
    else:
        assert 0.5 <= spec.spring.max_force <= 5.0  # N
    assert spec.spring.position_gain == pytest.approx(0.1)
    assert spec.spring.max_joint_velocity == pytest.approx(3.0)


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_spring_beats_gravity_on_moving_part(name: str) -> None:
    """In any orientation the spring must out-pull the moving part's weight, or the tool opens by itself."""
    spec = resolve_spec(name)
    joint = spec.params.build().joint(spec.joint_name)
    link = spec.params.build().link(spec.moving_link)
    lo, hi = shapes_aabb(link.shapes)
    com = np.asarray(link.com) if link.com is not None else (np.asarray(lo) + np.asarray(hi)) / 2
    arm = lever_arm(joint, tuple(com)) if spec.joint_type == "revolute" else 1.0
    assert spec.spring.max_force >= 1.5 * link.mass * 9.81 * arm


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_mass_within_documented_range(name: str) -> None:
    spec = resolve_spec(name)
    low, high = spec.mass_range
    assert low <= spec.mass <= high
    assert spec.mass == pytest.approx(sum(link.mass for link in spec.params.build().links))


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_every_link_has_an_inertial(name: str) -> None:
    root = ET.fromstring(robot_to_urdf(tool_params(name).build()))
    links = root.findall("link")
    assert len(links) == 2
    for link in links:
        inertial = link.find("inertial")
        assert inertial is not None, link.get("name")
        mass = float(inertial.find("mass").get("value"))  # type: ignore[union-attr]
        assert 0.0 < mass < 1.0  # never the 1 kg default
        inertia = inertial.find("inertia")
        assert inertia is not None
        assert all(float(inertia.get(k)) > 0.0 for k in ("ixx", "iyy", "izz"))  # type: ignore[arg-type]
        assert link.find("collision") is not None


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_variant_is_a_parameter_change(name: str, tmp_path: object) -> None:
    params = tool_params(name)
    field = next(f.name for f in dataclasses.fields(params) if f.name.endswith("mass"))
    variant = dataclasses.replace(params, **{field: getattr(params, field) * 1.1})
    assert variant.spec().mass > params.spec().mass
    # Content-hashed cache names: the variant gets its own file, the default keeps the same one.
    assert urdf_file(variant.build(), tmp_path) != urdf_file(params.build(), tmp_path)  # type: ignore[arg-type]
    assert urdf_file(params.build(), tmp_path) == urdf_file(tool_params(name).build(), tmp_path)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", TOOL_NAMES)
def test_rest_pose_sits_on_the_table(name: str) -> None:
    spec = resolve_spec(name)
    pose = spec.rest_pose((-0.1, 0.0), yaw=0.4)
    assert pose.p == (-0.1, 0.0, spec.rest_half_height)
    assert np.linalg.norm(pose.q_xyzw) == pytest.approx(1.0)
