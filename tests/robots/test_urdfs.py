from __future__ import annotations

import pybullet
import pytest
import pytorch_kinematics as pk

from dexcraft_pb import urdf_dir
from dexcraft_pb.robots.keypoints import kinematic_urdf_text
from dexcraft_pb.robots.urdf_gen import render_all

from .reference_limits import LEAP_LIMITS, SHADOW_LIMITS, XARM6_LIMITS

EXPECTED_LIMITS = {
    "leap_hand.urdf": LEAP_LIMITS,
    "xarm6_leap.urdf": {**XARM6_LIMITS, **LEAP_LIMITS},
    "shadow_hand.urdf": SHADOW_LIMITS,
}


def test_committed_urdfs_are_up_to_date():
    for name, text in render_all().items():
        committed = (urdf_dir() / name).read_text()
        assert committed == text, f"urdf/{name} is stale: run `python scripts/build_urdfs.py`"


@pytest.mark.parametrize("name", sorted(EXPECTED_LIMITS))
def test_urdf_loads_in_pybullet_with_reference_limits(client, name):
    body = client.loadURDF(str(urdf_dir() / name), useFixedBase=True, flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
    limits = {}
    for i in range(client.getNumJoints(body)):
        info = client.getJointInfo(body, i)
        if info[2] != pybullet.JOINT_FIXED:
            limits[info[1].decode()] = (info[8], info[9])
        # Every link has its own inertial: none falls back to PyBullet's 1 kg default.
        mass = client.getDynamicsInfo(body, i)[0]
        assert 0.0 < mass < 1.0 or info[12].decode() in ("link1", "link2", "link3", "link4", "link5"), info[12]
    expected = EXPECTED_LIMITS[name]
    assert set(limits) == set(expected)
    for joint, (lo, hi) in expected.items():
        assert limits[joint] == pytest.approx((lo, hi), abs=1e-6), joint


@pytest.mark.parametrize("name", sorted(EXPECTED_LIMITS))
def test_urdf_loads_in_pytorch_kinematics(name):
    chain = pk.build_chain_from_urdf(kinematic_urdf_text(urdf_dir() / name))
    names = chain.get_joint_parameter_names()
    assert set(names) == set(EXPECTED_LIMITS[name])
    low, high = chain.get_joint_limits()
    for joint, lo, hi in zip(names, low, high, strict=True):
        assert (lo, hi) == pytest.approx(EXPECTED_LIMITS[name][joint], abs=1e-6)


def test_hand_masses_are_realistic(client):
    body = client.loadURDF(str(urdf_dir() / "leap_hand.urdf"), useFixedBase=False,
                           flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
    total = client.getDynamicsInfo(body, -1)[0] + sum(
        client.getDynamicsInfo(body, i)[0] for i in range(client.getNumJoints(body)))
    assert 0.74 < total < 0.76  # the real LEAP hand is about 0.75 kg (a fixed base would report mass 0)
