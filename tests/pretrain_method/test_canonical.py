"""The canonical hand space: LEAP round trip, zero padding, arm slots, and one network for both hands' batches."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from dexcraft_pb.demos.dataset import DemoDataset
from dexcraft_pb.robots.canonical import (
    ARM_SLOTS,
    CANONICAL_STATE_DIM,
    action_to_canonical,
    canonical_to_leap_action,
    joint_state_to_canonical,
    loss_mask,
)
from dexcraft_pb.robots.joint_orders import EEF_DIM, LEAP_TO_SHADOW_SLOTS, SHADOW_JOINT_ORDER
from learning.data.canonical import CanonicalDemoWindows, PretrainWindows
from learning.data.keys import POLICY_STATE_KEYS
from learning.data.windows import state_vector
from learning.policies.hp_pretrain.low import CanonicalDiffusionConfig, CanonicalDiffusionPolicy

UNUSED = sorted(set(range(len(SHADOW_JOINT_ORDER))) - set(LEAP_TO_SHADOW_SLOTS))


def test_leap_round_trip_is_exact_and_pads_with_zeros() -> None:
    leap = torch.randn(5, 3, 22, dtype=torch.float64)
    canonical = action_to_canonical(leap, "leap")
    assert canonical.shape == (5, 3, 28)
    assert torch.equal(canonical_to_leap_action(canonical), leap)
    assert torch.equal(canonical[..., :EEF_DIM], leap[..., :EEF_DIM])
    assert [SHADOW_JOINT_ORDER[u] for u in UNUSED] == ["LFJ5", "LFJ4", "LFJ3", "LFJ2", "LFJ1", "THJ3"]
    assert not canonical[..., [EEF_DIM + u for u in UNUSED]].any()
    # Table 9 by name: LEAP 3 (thumb CMC) -> THJ4, LEAP 15 (thumb IP) -> THJ1
    assert torch.equal(canonical[..., EEF_DIM + SHADOW_JOINT_ORDER.index("THJ4")], leap[..., EEF_DIM + 3])
    assert torch.equal(canonical[..., EEF_DIM + SHADOW_JOINT_ORDER.index("THJ1")], leap[..., EEF_DIM + 15])
    numpy_leap = np.random.default_rng(0).normal(size=(4, 22)).astype(np.float32)
    assert np.array_equal(canonical_to_leap_action(action_to_canonical(numpy_leap, "leap")), numpy_leap)
    assert loss_mask("leap").sum() == 22 and loss_mask("shadow").all()


def test_states_zero_the_arm_slots_for_both_hands() -> None:
    leap = torch.randn(2, 22)
    shadow = torch.randn(2, 28)
    for state, hand in ((leap, "leap"), (shadow, "shadow")):
        canonical = joint_state_to_canonical(state, hand)
        assert canonical.shape == (2, 28)
        assert not canonical[:, ARM_SLOTS].any()
    assert torch.equal(joint_state_to_canonical(shadow, "shadow")[:, 6:], shadow[:, 6:])
    assert shadow[:, :6].any()  # the input was not modified in place
    assert torch.equal(joint_state_to_canonical(leap, "leap")[:, 6:], action_to_canonical(leap, "leap")[:, 6:])


def test_a_g2d_batch_and_a_leap_batch_feed_the_same_network(g2d: Path, g2d_held_out: Path,
                                                           leap_demos: Path) -> None:
    torch.manual_seed(0)
    config = CanonicalDiffusionConfig(hand="shadow")
    g2d_batch = PretrainWindows([g2d, g2d_held_out], batch_size=3).sample()  # mixed folders, one re-rendered
    leap_batch = CanonicalDemoWindows(DemoDataset(leap_demos), batch_size=3).sample()
    shapes = [{k: tuple(v.shape) for k, v in b.items(include_nested=True, leaves_only=True)}
              for b in (g2d_batch, leap_batch)]
    assert shapes[0] == shapes[1]
    assert shapes[0][("obs", "qpos")] == (3, 2, 28) and shapes[0]["action"] == (3, 16, 28)
    assert state_vector(g2d_batch["obs"]).shape[-1] == CANONICAL_STATE_DIM
    assert not leap_batch["action"][..., [EEF_DIM + u for u in UNUSED]].any()
    for batch in (g2d_batch, leap_batch):
        assert not torch.cat([batch["obs"][k][..., ARM_SLOTS] for k in POLICY_STATE_KEYS[:3]]).any()
    policy = CanonicalDiffusionPolicy(config)
    for batch in (g2d_batch, leap_batch):
        assert torch.isfinite(policy.compute_loss(batch))


def test_pretrain_windows_are_seeded_and_pad_like_demo_windows(g2d: Path) -> None:
    windows = PretrainWindows([g2d], batch_size=64)
    torch.manual_seed(1)
    a = windows.sample()
    torch.manual_seed(1)
    b = windows.sample()
    assert (a == b).all()
    # past the end the action is a zero hold, flagged; the current observation is never padding
    past = a["is_pad"][:, 1:]
    assert not a["action"][:, 1:][past].any()
    assert not a["is_pad"][:, 1].any()
