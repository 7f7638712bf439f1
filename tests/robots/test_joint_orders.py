from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dexcraft_pb.robots import joint_orders as jo
from dexcraft_pb.robots.adapter import canonical_mask, leap_to_shadow, shadow_to_leap
from learning.cli.main import main

PAPER_LEAP_ORDER = ["1", "5", "9", "12", "0", "4", "8", "13", "2", "6", "10", "14", "3", "7", "11", "15"]
PAPER_SLOTS = [1, 5, 9, 18, 0, 4, 8, 17, 2, 6, 10, 20, 3, 7, 11, 21]


def test_leap_order_is_the_papers():
    assert list(jo.LEAP_JOINT_ORDER) == PAPER_LEAP_ORDER
    assert list(jo.ARM_HAND_JOINT_ORDER[6:]) == PAPER_LEAP_ORDER


def test_shadow_order_is_dexonomys():
    fingers = [f"{f}J{j}" for f in ("FF", "MF", "RF") for j in (4, 3, 2, 1)]
    expected = fingers + [f"LFJ{j}" for j in (5, 4, 3, 2, 1)] + [f"THJ{j}" for j in (5, 4, 3, 2, 1)]
    assert list(jo.SHADOW_JOINT_ORDER) == expected


def test_slots_map_semantically_matching_joints():
    # LEAP MCP-flex -> Shadow J3, MCP-side -> J4, PIP -> J2, DIP -> J1 for index/middle/ring.
    for finger, leap_ids in (("FF", (0, 4, 8, 12)), ("MF", (1, 5, 9, 13)), ("RF", (2, 6, 10, 14))):
        names = [jo.SHADOW_JOINT_ORDER[jo.LEAP_TO_SHADOW_SLOTS[i]] for i in leap_ids]
        assert names == [f"{finger}J3", f"{finger}J4", f"{finger}J2", f"{finger}J1"]


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_adapter_slots_zeros_and_round_trip(backend):
    rng = np.random.default_rng(0)
    leap = rng.normal(size=(5, 3, 22))
    x = torch.tensor(leap) if backend == "torch" else leap
    canon = leap_to_shadow(x)
    canon_np = np.asarray(canon)
    assert canon_np.shape == (5, 3, 28)
    np.testing.assert_array_equal(canon_np[..., :6], leap[..., :6])
    for i, slot in enumerate(PAPER_SLOTS):
        np.testing.assert_array_equal(canon_np[..., 6 + slot], leap[..., 6 + i])
    unused = [s for s in range(22) if s not in PAPER_SLOTS]
    assert np.all(canon_np[..., [6 + s for s in unused]] == 0)
    np.testing.assert_array_equal(np.asarray(shadow_to_leap(canon)), leap)
    assert canonical_mask().sum() == 22


def test_adapter_rejects_wrong_width():
    with pytest.raises(ValueError, match="last dimension 22"):
        leap_to_shadow(np.zeros(21))
    with pytest.raises(ValueError, match="last dimension 28"):
        shadow_to_leap(np.zeros(22))


def test_robots_info_json(capsys):
    assert main(["robots", "info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["leap_joint_order"] == PAPER_LEAP_ORDER
    assert info["shadow_joint_order"] == list(jo.SHADOW_JOINT_ORDER)
    assert info["leap_to_shadow_slots"] == PAPER_SLOTS
    assert len(info["keypoints"]["leap"]) == len(info["keypoints"]["shadow"]) == 16
    assert info["keypoints"]["leap"][0] == "palm_lower"
