"""PointNet++ MSG backbone: point ops against brute force, layer identities, presets, determinism."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from torch import Tensor

from learning.bench import bench_high_level
from learning.modules import (
    DenseGMMHead,
    DenseGMMNet,
    PointNet2Config,
    PointNet2MSG,
    ball_query,
    ball_query_from_sq_distances,
    farthest_point_sample,
    index_points,
    three_nn_interpolate,
)
from learning.modules.pointnet2 import _ScaleBranch


def tiny_config(**overrides) -> PointNet2Config:
    """A 2-layer backbone small enough for unit tests (a few ms per forward)."""
    cfg = PointNet2Config(
        centroids=(32, 8),
        radii=((0.05, 0.1), (0.2, 0.4)),
        neighbours=((8, 16), (8, 8)),
        sa_mlps=(((8, 16), (8, 16)), ((32,), (32,))),
        fp_dims=((32,), (32,)),
        head_dims=(16,),
        normalize_offsets=True,
    )
    return dataclasses.replace(cfg, **overrides)


def labelled_cloud(batch: int, num_scene: int, num_hand: int, seed: int = 0) -> tuple[Tensor, Tensor]:
    """``B,N,3`` points in a 0.3 m cube and their one-hot [scene, hand] labels ``B,N,2``."""
    g = torch.Generator().manual_seed(seed)
    xyz = torch.rand(batch, num_scene + num_hand, 3, generator=g) * 0.3
    labels = torch.zeros(batch, num_scene + num_hand, 2)
    labels[:, :num_scene, 0] = 1.0
    labels[:, num_scene:, 1] = 1.0
    return xyz, labels


def coverage_radius(xyz: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Largest distance from any point to its nearest selected point: ``B,N,3`` and ``B,S`` -> ``B``."""
    return torch.cdist(xyz, index_points(xyz, idx)).min(dim=-1).values.max(dim=-1).values


# ---- farthest point sampling ---------------------------------------------------------------------
def test_fps_distinct_deterministic_start_and_batch_independent():
    xyz, _ = labelled_cloud(3, 200, 0)
    idx = farthest_point_sample(xyz, 64)
    assert idx.shape == (3, 64) and idx.dtype == torch.long
    assert (idx[:, 0] == 0).all()
    for b in range(3):
        assert idx[b].unique().numel() == 64
        assert torch.equal(idx[b], farthest_point_sample(xyz[b : b + 1], 64)[0])
    assert (farthest_point_sample(xyz, 8, start_index=5)[:, 0] == 5).all()
    assert torch.equal(idx, farthest_point_sample(xyz, 64))


def test_fps_covers_cloud_better_than_random_subsets():
    xyz, _ = labelled_cloud(2, 500, 0, seed=1)
    fps_cover = coverage_radius(xyz, farthest_point_sample(xyz, 32))
    g = torch.Generator().manual_seed(2)
    for _ in range(10):
        random_idx = torch.stack([torch.randperm(500, generator=g)[:32] for _ in range(2)])
        assert (fps_cover < coverage_radius(xyz, random_idx)).all()


def test_fps_each_pick_is_farthest_from_previous_picks():
    xyz, _ = labelled_cloud(1, 60, 0, seed=3)
    idx = farthest_point_sample(xyz, 10)[0]
    for i in range(1, 10):
        d = torch.cdist(xyz[0], xyz[0, idx[:i]]).min(dim=-1).values
        assert d[idx[i]] == pytest.approx(d.max().item(), rel=1e-5)


def test_fps_rejects_too_many_samples():
    with pytest.raises(ValueError):
        farthest_point_sample(torch.rand(1, 10, 3), 11)


# ---- ball query ----------------------------------------------------------------------------------
def test_ball_query_respects_radius_and_matches_brute_force():
    xyz, _ = labelled_cloud(2, 150, 0, seed=4)
    centroids = index_points(xyz, farthest_point_sample(xyz, 20))
    radius, k = 0.06, 8
    idx = ball_query(xyz, centroids, radius, k)
    assert idx.shape == (2, 20, k)
    d = torch.cdist(centroids, xyz)
    assert (torch.gather(d, 2, idx) <= radius + 1e-6).all()
    for b in range(2):
        for s in range(20):
            inside = torch.nonzero(d[b, s] <= radius).flatten().tolist()
            expected = inside[:k] + [inside[0]] * max(0, k - len(inside))  # first k in index order, padded
            assert idx[b, s].tolist() == expected


def test_ball_query_empty_ball_falls_back_to_nearest_point():
    xyz = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.5, 0.0]]])
    centroids = torch.tensor([[[0.0, 0.45, 0.0], [0.9, 0.0, 0.0]]])
    idx = ball_query(xyz, centroids, radius=0.01, k=2)
    assert idx.tolist() == [[[2, 2], [1, 1]]]
    # k larger than the cloud is clamped
    assert ball_query_from_sq_distances(torch.zeros(1, 1, 3), 0.1, 10).shape == (1, 1, 3)


# ---- interpolation and layers --------------------------------------------------------------------
def test_three_nn_interpolate_brute_force_and_exact_at_sources():
    g = torch.Generator().manual_seed(5)
    src, dst = torch.rand(2, 12, 3, generator=g), torch.rand(2, 30, 3, generator=g)
    feats = torch.randn(2, 12, 4, generator=g, dtype=torch.float64).float()
    out = three_nn_interpolate(dst, src, feats)
    d2 = torch.cdist(dst, src).square()
    for b in range(2):
        for n in range(30):
            nn_d2, nn_i = d2[b, n].topk(3, largest=False)
            w = 1.0 / (nn_d2 + 1e-8)
            expected = (feats[b, nn_i] * (w / w.sum()).unsqueeze(-1)).sum(0)
            torch.testing.assert_close(out[b, n], expected, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(three_nn_interpolate(src, src, feats), feats, rtol=1e-4, atol=1e-5)
    single = three_nn_interpolate(dst, src[:, :1], feats[:, :1])
    torch.testing.assert_close(single, feats[:, :1].expand(-1, 30, -1))


@pytest.mark.parametrize("normalize", [False, True])
def test_scale_branch_projection_first_equals_naive_grouping(normalize):
    torch.manual_seed(0)
    xyz, labels = labelled_cloud(2, 60, 4, seed=6)
    feats = torch.cat([labels, torch.randn(2, 64, 3)], dim=-1)
    radius = 0.08
    branch = _ScaleBranch(5, radius, 8, (16, 8), offset_scale=radius if normalize else 1.0)
    centroids = xyz[:, :10]
    sq = torch.cdist(centroids, xyz).square()
    out = branch(xyz, feats, centroids, sq)
    # Naive PointNet++ grouping: concat [features, offset / scale] for every neighbour, then the first layer.
    idx = ball_query_from_sq_distances(sq, radius, 8)
    offsets = (index_points(xyz, idx) - centroids.unsqueeze(2)) / branch.offset_scale
    grouped = torch.cat([index_points(feats, idx), offsets], dim=-1)
    h = branch.first(grouped)
    h = torch.relu(branch.first_norm(h.reshape(-1, 16))).view(2, 10, 8, 16)
    naive = branch.rest(h).max(dim=2).values
    torch.testing.assert_close(out, naive, rtol=1e-4, atol=1e-5)


# ---- network and presets -------------------------------------------------------------------------
def test_laptop_preset_forward_shapes_and_gradients():
    cfg = PointNet2Config.laptop()
    net = PointNet2MSG(cfg)
    xyz, labels = labelled_cloud(2, 1024, 16)
    out = net(xyz, labels)
    assert out.shape == (2, 1040, cfg.out_dim)
    out.square().mean().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in net.parameters())


def test_paper_preset_matches_table_and_runs_on_1040_points():
    cfg = PointNet2Config.paper()
    assert cfg.centroids == (1024, 512, 256, 128, 64, 16)
    assert cfg.radii[0] == (0.025, 0.05) and cfg.radii[-1] == (0.8, 1.6)
    assert all(r == (16, 32) for r in cfg.neighbours)
    assert [tuple(scale[-1] for scale in layer) for layer in cfg.sa_mlps] == [
        (32, 64), (128, 128), (256, 256), (512, 512), (512, 512), (512, 512)
    ]  # fmt: skip
    assert [dims[-1] for dims in cfg.fp_dims] == [512, 512, 256, 256, 128, 128]
    assert cfg.head_dims == (128,)
    net = DenseGMMNet(PointNet2MSG(cfg), DenseGMMHead(cfg.out_dim, 16)).eval()
    # 8.34 M in the reference implementation (its 1x1 convolutions before batch norm carry biases)
    assert 8.2e6 < sum(p.numel() for p in net.parameters()) < 8.45e6
    xyz, labels = labelled_cloud(1, 1024, 16)
    with torch.no_grad():
        means, logits = net(xyz, labels)
    assert means.shape == (1, 1040, 16, 3) and logits.shape == (1, 1040)


def test_fewer_points_than_centroids_uses_all_points():
    net = PointNet2MSG(tiny_config(centroids=(64, 8)))
    xyz, labels = labelled_cloud(1, 20, 4)
    assert net(xyz, labels).shape == (1, 24, 16)


def test_translation_moves_means_and_keeps_logits():
    """Features only see relative offsets, so shifting the cloud shifts every mean and keeps the weights."""
    torch.manual_seed(0)
    net = DenseGMMNet(PointNet2MSG(tiny_config()), DenseGMMHead(16, 5)).eval()
    xyz, labels = labelled_cloud(2, 100, 5)
    shift = torch.tensor([0.4, -0.2, 0.7])
    with torch.no_grad():
        m0, l0 = net(xyz, labels)
        m1, l1 = net(xyz + shift, labels)
    torch.testing.assert_close(m1, m0 + shift, rtol=0, atol=1e-4)
    torch.testing.assert_close(l1, l0, rtol=0, atol=1e-4)


def test_seeded_construction_and_forward_are_deterministic():
    xyz, labels = labelled_cloud(2, 120, 16, seed=7)
    outs = []
    for _ in range(2):
        torch.manual_seed(123)
        net = PointNet2MSG(tiny_config())
        outs.append(net(xyz, labels))
    assert torch.equal(outs[0], outs[1])
    torch.manual_seed(124)
    assert not torch.equal(outs[0], PointNet2MSG(tiny_config())(xyz, labels))


def test_seeded_golden_output():
    """Regression guard: seed 0, tiny config, fixed input -> fixed output statistics (BN in train mode)."""
    torch.manual_seed(0)
    net = PointNet2MSG(tiny_config())
    xyz, labels = labelled_cloud(2, 100, 16, seed=0)
    with torch.no_grad():
        out = net(xyz, labels)
    row_norms = out[0, [0, 50, 100, 115]].norm(dim=-1).tolist()
    got = [out.mean().item(), out.std().item(), *row_norms]
    assert got == pytest.approx(GOLDEN, rel=1e-3)


GOLDEN = [0.389382, 0.601485, 3.038667, 2.940250, 2.514033, 2.632141]


def test_config_validation():
    with pytest.raises(ValueError):
        tiny_config(centroids=(32,))
    with pytest.raises(ValueError):
        PointNet2MSG(tiny_config())(torch.rand(1, 10, 3), torch.rand(1, 10, 3))


def test_bench_high_level_reports_figures():
    threads = torch.get_num_threads()
    rng_state = torch.get_rng_state()
    out = bench_high_level(tiny_config(), batch=1, threads=1, num_scene=100, repeats=1, train_batches=(2,))
    assert out["ms_per_forward"] > 0 and out["params"] > 0 and out["num_points"] == 116
    assert out["train_samples_per_s_b2"] > 0
    assert torch.get_num_threads() == threads
    assert torch.equal(torch.get_rng_state(), rng_state)
