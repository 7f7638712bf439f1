"""Rotary 3-D position encoding and the Act3D-style observation encoder."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from learning.modules.act3d_encoder import Act3DEncoder, Act3DEncoderConfig
from learning.modules.rotary3d import RotaryPositionEncoding3D, apply_rotary

B, TO, N, DS = 2, 2, 48, 9


def _rotate(rope: RotaryPositionEncoding3D, x: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
    cos, sin = rope(xyz)
    return apply_rotary(x, cos, sin)


@pytest.mark.parametrize("dim", [6, 16, 20, 24])
def test_rotary_logits_depend_only_on_relative_position(dim: int) -> None:
    g = torch.Generator().manual_seed(0)
    rope = RotaryPositionEncoding3D(dim).double()
    q = torch.randn(64, dim, generator=g, dtype=torch.float64)
    k = torch.randn(64, dim, generator=g, dtype=torch.float64)
    p = torch.rand(64, 3, generator=g, dtype=torch.float64)
    p2 = torch.rand(64, 3, generator=g, dtype=torch.float64)
    shift = torch.tensor([0.37, -1.2, 0.05], dtype=torch.float64)

    logits = (_rotate(rope, q, p) * _rotate(rope, k, p2)).sum(-1)
    shifted = (_rotate(rope, q, p + shift) * _rotate(rope, k, p2 + shift)).sum(-1)
    # <R(p) q, R(p') k> = <q, R(p' - p) k>: only the offset matters.
    relative = (q * _rotate(rope, k, p2 - p)).sum(-1)
    torch.testing.assert_close(shifted, logits, rtol=0, atol=1e-9)
    torch.testing.assert_close(relative, logits, rtol=0, atol=1e-9)
    # Rotations keep the norm, and a different offset changes the logits.
    torch.testing.assert_close(_rotate(rope, q, p).norm(dim=-1), q.norm(dim=-1))
    moved = (_rotate(rope, q, p) * _rotate(rope, k, p2 + 0.1)).sum(-1)
    assert not torch.allclose(moved, logits)


def test_rotary_channel_layout() -> None:
    rope = RotaryPositionEncoding3D(20)
    assert rope.pairs_per_axis == 3 and rope.rotated_dim == 18
    cos, sin = rope(torch.zeros(5, 4, 3))
    assert cos.shape == sin.shape == (5, 4, 9)
    x = torch.randn(5, 4, 20)
    torch.testing.assert_close(apply_rotary(x, cos, sin), x)  # zero angle is the identity
    with pytest.raises(ValueError):
        RotaryPositionEncoding3D(4)


def _config(**kw: object) -> Act3DEncoderConfig:
    base = Act3DEncoderConfig(
        state_dim=DS,
        num_keypoints=16,
        embed_dim=24,
        num_heads=2,
        scene_layers=1,
        goal_layers=1,
        point_mlp_dims=(24,),
        out_dim=32,
        state_mlp_dims=(16, 16),
    )
    return replace(base, **kw)


def _inputs(k: int, seed: int = 0, point_feature_dim: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    out = {
        "pointcloud": torch.rand(B, TO, N, 3, generator=g),
        "hand_kp": torch.rand(B, TO, k, 3, generator=g),
        "goal_hand_kp": torch.rand(B, k, 3, generator=g),
        "state": torch.randn(B, TO, DS, generator=g),
    }
    if point_feature_dim:
        out["point_features"] = torch.rand(B, TO, N, point_feature_dim, generator=g)
    return out


def test_encoder_output_shape_and_goal_layouts() -> None:
    torch.manual_seed(0)
    enc = Act3DEncoder(_config())
    x = _inputs(16)
    out = enc(**x)
    assert enc.feature_dim == 32 + 16
    assert out.shape == (B, TO * enc.feature_dim)
    assert torch.isfinite(out).all()
    # A goal given per step equals the shared goal broadcast over steps.
    per_step = dict(x, goal_hand_kp=x["goal_hand_kp"].unsqueeze(1).expand(B, TO, 16, 3))
    torch.testing.assert_close(enc(**per_step), out)
    # The goal is actually used.
    assert not torch.allclose(enc(**dict(x, goal_hand_kp=x["goal_hand_kp"] + 0.05)), out)


def test_condition_size_does_not_grow_with_keypoints() -> None:
    enc5, enc16 = Act3DEncoder(_config(num_keypoints=5)), Act3DEncoder(_config(num_keypoints=16))
    out5, out16 = enc5(**_inputs(5)), enc16(**_inputs(16))
    assert enc5.feature_dim == enc16.feature_dim
    assert out5.shape == out16.shape == (B, TO * enc16.feature_dim)


def test_zero_goal_feeds_zeros_for_the_goal() -> None:
    torch.manual_seed(0)
    with_goal = Act3DEncoder(_config())
    zero_goal = Act3DEncoder(_config(zero_goal=True))
    zero_goal.load_state_dict(with_goal.state_dict())
    x = _inputs(16)
    zeros = dict(x, goal_hand_kp=torch.zeros_like(x["goal_hand_kp"]))
    out = zero_goal(**x)
    torch.testing.assert_close(out, with_goal(**zeros))
    assert not torch.allclose(out, with_goal(**x))
    # Whatever goal is passed, the zero_goal encoder gives the same condition.
    torch.testing.assert_close(zero_goal(**dict(x, goal_hand_kp=x["goal_hand_kp"] * 3.0)), out)


def test_point_features_are_consumed_and_checked() -> None:
    enc = Act3DEncoder(_config(point_feature_dim=2))
    x = _inputs(16, point_feature_dim=2)
    out = enc(**x)
    assert out.shape == (B, TO * enc.feature_dim)
    flipped = dict(x, point_features=1.0 - x["point_features"])
    assert not torch.allclose(enc(**flipped), out)
    with pytest.raises(ValueError, match="point_features"):
        enc(**{k: v for k, v in x.items() if k != "point_features"})


@pytest.mark.parametrize(
    ("key", "shape"),
    [
        ("pointcloud", (B, TO, N, 6)),
        ("hand_kp", (B, TO, 5, 3)),
        ("goal_hand_kp", (B, 7, 3)),
        ("state", (B, TO, DS + 1)),
    ],
)
def test_encoder_rejects_bad_shapes(key: str, shape: tuple[int, ...]) -> None:
    enc = Act3DEncoder(_config())
    x = _inputs(16)
    x[key] = torch.zeros(shape)
    with pytest.raises(ValueError, match=key):
        enc(**x)


def test_encoder_gradients_reach_every_parameter() -> None:
    enc = Act3DEncoder(_config(point_feature_dim=2))
    enc(**_inputs(16, point_feature_dim=2)).square().sum().backward()
    missing = [n for n, p in enc.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not missing
