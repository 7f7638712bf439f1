"""Dense GMM head, its NLL, sampling, the high-level loss, and learning a toy sub-goal task."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from learning.modules import (
    DenseGMMHead,
    DenseGMMNet,
    PointNet2Config,
    PointNet2MSG,
    gmm_nll,
    mode_subgoal,
    sample_subgoal,
)
from learning.objectives import PAPER_SIGMAS, GMMNLLLoss, high_level_gmm_loss


# ---- NLL against explicit formulas ---------------------------------------------------------------
def numpy_mixture_nll(means, logits, target, sigma, uniform=False):
    """-log sum_i pi_i N(t; mu_i, sigma^2 I), written out term by term (float64, no log-sum-exp)."""
    means, logits, target = (np.asarray(a, dtype=np.float64) for a in (means, logits, target))
    out = []
    for b in range(means.shape[0]):
        w = np.ones(means.shape[1]) if uniform else np.exp(logits[b])
        w = w / w.sum()
        dim = target[b].size
        density = 0.0
        for i in range(means.shape[1]):
            sq = np.sum((target[b] - means[b, i]) ** 2)
            density += w[i] * (2 * np.pi * sigma**2) ** (-dim / 2) * np.exp(-sq / (2 * sigma**2))
        out.append(-np.log(density))
    return np.array(out)


@pytest.mark.parametrize("uniform", [False, True])
@pytest.mark.parametrize("sigma", [0.1, 0.25])
def test_gmm_nll_matches_hand_computed_three_component_mixture(uniform, sigma):
    g = torch.Generator().manual_seed(0)
    means = 0.1 * torch.randn(2, 3, 2, 3, generator=g, dtype=torch.float64)  # B=2, N=3 components, K=2
    logits = torch.tensor([[0.3, -1.0, 2.0], [0.0, 0.5, -0.5]], dtype=torch.float64)
    target = 0.1 * torch.randn(2, 2, 3, generator=g, dtype=torch.float64)
    got = gmm_nll(means, logits, target, sigma, uniform_weights=uniform)
    expected = numpy_mixture_nll(means, logits, target, sigma, uniform)
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-10)


def test_gmm_nll_two_components_closed_form():
    # K=1 keypoint, D=3; components at distance 0 and 0.3 from the target, weights 0.25 / 0.75.
    means = torch.tensor([[[[0.0, 0.0, 0.0]], [[0.3, 0.0, 0.0]]]], dtype=torch.float64)
    logits = torch.log(torch.tensor([[0.25, 0.75]], dtype=torch.float64))
    target = torch.zeros(1, 1, 3, dtype=torch.float64)
    s = 0.2
    norm = (2 * math.pi * s * s) ** -1.5
    expected = -math.log(0.25 * norm + 0.75 * norm * math.exp(-(0.3**2) / (2 * s * s)))
    assert gmm_nll(means, logits, target, s).item() == pytest.approx(expected, rel=1e-12)


def test_gmm_nll_is_stable_when_every_component_is_far():
    means = torch.zeros(1, 4, 16, 3, requires_grad=True)
    logits = torch.tensor([[0.0, 1.0, 2.0, 3.0]], requires_grad=True)
    target = torch.ones(1, 16, 3)  # 48 coordinates 1 m away: exp(-0.5 * 48 / 1e-4) underflows to 0
    nll = gmm_nll(means, logits, target, 0.01)
    # all components are equidistant, so the weights sum out: NLL = -log N(t; mu, sigma^2 I)
    expected = 0.5 * 48 / 1e-4 + 48 * math.log(0.01) + 24 * math.log(2 * math.pi)
    assert nll.item() == pytest.approx(expected, rel=1e-6)
    nll.sum().backward()
    assert torch.isfinite(means.grad).all() and torch.isfinite(logits.grad).all()


def test_gmm_nll_mask_removes_components():
    g = torch.Generator().manual_seed(1)
    means, logits, target = (
        torch.randn(2, 5, 3, 3, generator=g),
        torch.randn(2, 5, generator=g),
        torch.randn(2, 3, 3),
    )
    mask = torch.tensor([[True, True, False, True, False]] * 2)
    keep = [0, 1, 3]
    torch.testing.assert_close(
        gmm_nll(means, logits, target, 0.5, mask=mask), gmm_nll(means[:, keep], logits[:, keep], target, 0.5)
    )


def test_gmm_nll_rejects_bad_shapes():
    with pytest.raises(ValueError):
        gmm_nll(torch.zeros(1, 4, 16, 3), torch.zeros(1, 4), torch.zeros(1, 5, 3), 0.1)


# ---- sampling and mode ---------------------------------------------------------------------------
def component_means(batch: int, num: int, k: int = 2) -> torch.Tensor:
    """``B,N,K,3`` means where every coordinate of component i equals i (so a draw identifies its index)."""
    return torch.arange(num, dtype=torch.float32).view(1, num, 1, 1).expand(batch, num, k, 3).clone()


def test_sample_frequencies_match_softmax_weights():
    draws = 20000
    logits = torch.tensor([0.0, 1.0, 2.0, -1.0]).expand(draws, 4)
    means = component_means(draws, 4)
    picks = sample_subgoal(means, logits, generator=torch.Generator().manual_seed(0))
    assert picks.shape == (draws, 2, 3)
    index = picks[:, 0, 0].long()
    freq = torch.bincount(index, minlength=4).float() / draws
    torch.testing.assert_close(freq, torch.softmax(logits[0], dim=0), rtol=0, atol=0.015)  # ~4 std
    # no extra noise: every draw is exactly one component's mean
    assert torch.equal(picks, means[torch.arange(draws), index])
    again = sample_subgoal(means, logits, generator=torch.Generator().manual_seed(0))
    assert torch.equal(picks, again)


def test_sample_respects_mask():
    logits = torch.tensor([[5.0, 0.0, 0.0]]).expand(500, 3)
    mask = torch.tensor([False, True, True]).expand(500, 3)
    picks = sample_subgoal(component_means(500, 3), logits, torch.Generator().manual_seed(1), mask=mask)
    assert set(picks[:, 0, 0].tolist()) <= {1.0, 2.0}


def test_mode_returns_argmax_component_mean():
    g = torch.Generator().manual_seed(2)
    means, logits = torch.randn(3, 7, 5, 3, generator=g), torch.randn(3, 7, generator=g)
    best = logits.argmax(dim=1)
    torch.testing.assert_close(mode_subgoal(means, logits), means[torch.arange(3), best])
    mask = torch.ones(3, 7, dtype=torch.bool)
    mask[torch.arange(3), best] = False
    second = logits.masked_fill(~mask, -torch.inf).argmax(dim=1)
    torch.testing.assert_close(mode_subgoal(means, logits, mask=mask), means[torch.arange(3), second])


@pytest.mark.parametrize("k", [16, 5])
def test_head_shapes_and_initial_means_at_anchors(k):
    torch.manual_seed(0)
    head = DenseGMMHead(32, num_keypoints=k)
    xyz, feats = torch.rand(2, 50, 3), torch.randn(2, 50, 32)
    means, logits = head(xyz, feats)
    assert means.shape == (2, 50, k, 3) and logits.shape == (2, 50)
    assert (means - xyz.unsqueeze(2)).abs().max() < 0.1  # small init: components start on their points


# ---- loss ----------------------------------------------------------------------------------------
def test_loss_is_sum_over_sigmas_plus_uniform_term_batch_mean():
    g = torch.Generator().manual_seed(3)
    means, logits, target = (
        0.1 * torch.randn(4, 6, 5, 3, generator=g),
        torch.randn(4, 6, generator=g),
        torch.zeros(4, 5, 3),
    )
    expected = sum(
        (nll + 0.1 * gmm_nll(means, logits, target, s, uniform_weights=True)).mean()
        for s in PAPER_SIGMAS
        for nll in [gmm_nll(means, logits, target, s)]
    )
    assert PAPER_SIGMAS == (0.01, 0.05, 0.1, 0.25, 0.5)
    torch.testing.assert_close(high_level_gmm_loss(means, logits, target), expected)
    torch.testing.assert_close(GMMNLLLoss()(means, logits, target), expected)
    custom = GMMNLLLoss(sigmas=(0.2,), uniform_weight=0.0)(means, logits, target)
    torch.testing.assert_close(custom, gmm_nll(means, logits, target, 0.2).mean())


# ---- learning a toy sub-goal task ----------------------------------------------------------------
BOX_SIZE_M = (0.12, 0.06, 0.04)


def keypoint_template(k: int) -> torch.Tensor:
    """``K,3`` sub-goal keypoints in the box frame: a curved row 5-9 cm above the box."""
    t = torch.linspace(0.0, 1.0, k)
    return torch.stack([0.08 * t - 0.04, 0.03 * torch.sin(6.0 * t), 0.05 + 0.04 * t], dim=-1)


def toy_batch(batch: int, num_scene: int, k: int, g: torch.Generator):
    """Random boxes on a table; the target keypoints are the template moved by the box pose.

    Returns ``xyz B,N,3`` (box-surface points then the current hand keypoints), one-hot labels ``B,N,2`` and
    the target ``B,K,3``. Yaw is in (-45, 45) degrees, so the box's 180-degree symmetry is not ambiguous.
    """
    size = torch.tensor(BOX_SIZE_M)
    a, b, c = BOX_SIZE_M
    face_area = torch.tensor([b * c, b * c, a * c, a * c, a * b, a * b])
    face = torch.multinomial(face_area.expand(batch, 6), num_scene, replacement=True, generator=g)
    u = torch.rand(batch, num_scene, 3, generator=g) - 0.5
    sign = (face % 2).float() - 0.5
    u.scatter_(2, (face // 2).unsqueeze(-1), sign.unsqueeze(-1))  # put each sample on its face
    yaw = (torch.rand(batch, generator=g) - 0.5) * (math.pi / 2)
    cos, sin, zero, one = torch.cos(yaw), torch.sin(yaw), torch.zeros(batch), torch.ones(batch)
    rot = torch.stack([cos, -sin, zero, sin, cos, zero, zero, zero, one], dim=-1).view(batch, 3, 3)
    centre_xy = (torch.rand(batch, 2, generator=g) - 0.5) * 0.2
    centre = torch.cat([centre_xy, torch.full((batch, 1), c / 2)], dim=1)
    scene = (u * size) @ rot.transpose(1, 2) + centre.unsqueeze(1)
    template = keypoint_template(k)
    target = template @ rot.transpose(1, 2) + centre.unsqueeze(1)
    hand_offset = torch.cat(
        [(torch.rand(batch, 2, generator=g) - 0.5) * 0.3, 0.15 + 0.05 * torch.rand(batch, 1, generator=g)], 1
    )
    hand = template + hand_offset.unsqueeze(1)
    labels = torch.zeros(batch, num_scene + k, 2)
    labels[:, :num_scene, 0] = 1.0
    labels[:, num_scene:, 1] = 1.0
    return torch.cat([scene, hand], dim=1), labels, target


def small_test_config() -> PointNet2Config:
    return PointNet2Config(
        centroids=(64, 16, 4),
        radii=((0.025, 0.05), (0.1, 0.2), (0.3, 0.6)),
        neighbours=((8, 16), (8, 16), (4, 4)),
        sa_mlps=(((16, 16), (16, 16)), ((32, 32), (32, 32)), ((64,), (64,))),
        fp_dims=((64,), (32,), (32,)),
        head_dims=(32,),
        normalize_offsets=True,
    )


def train_toy(cfg: PointNet2Config, steps: int, batch: int, num_scene: int, k: int, lr: float, fixed: bool):
    """AdamW + cosine decay on fresh (with ``fixed``: one repeated) toy batches -> (net, losses)."""
    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    net = DenseGMMNet(PointNet2MSG(cfg), DenseGMMHead(cfg.out_dim, k))
    opt = torch.optim.AdamW(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    loss_fn = GMMNLLLoss()
    data = toy_batch(batch, num_scene, k, g) if fixed else None
    losses = []
    for _ in range(steps):
        xyz, labels, target = data if fixed else toy_batch(batch, num_scene, k, g)
        means, logits = net(xyz, labels)
        loss = loss_fn(means, logits, target)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        losses.append(loss.item())
    return net, losses


def test_laptop_preset_loss_drops_clearly_on_a_fixed_batch():
    _, losses = train_toy(PointNet2Config.laptop(), steps=30, batch=8, num_scene=96, k=5, lr=3e-3, fixed=True)
    first, last = np.mean(losses[:3]), np.mean(losses[-3:])
    # The loss includes the Gaussian normalisers (negative for small sigmas), so compare the drop to the
    # scale of the start value rather than asking for a ratio.
    assert last < first - 0.5 * abs(first), (first, last)


def held_out_keypoint_error_m(net: DenseGMMNet, num_scene: int, k: int) -> float:
    """Mean keypoint error (metres) of the mixture's mode on 64 unseen boxes."""
    xyz, labels, target = toy_batch(64, num_scene, k, torch.Generator().manual_seed(999))
    net.eval()
    with torch.no_grad():
        means, logits = net(xyz, labels)
    return (mode_subgoal(means, logits) - target).norm(dim=-1).mean().item()


@pytest.mark.slow
def test_small_model_learns_toy_subgoals_within_2cm():
    """About 1 minute on 2 cores. Seeds 0, 1, 2 reached 1.03, 0.91, 0.74 cm when written; with 1000 steps
    instead of 1500 one seed stalled at 2.3 cm (the mixture weights sharpen late), so keep the schedule.
    """
    cfg = small_test_config()
    net, losses = train_toy(cfg, steps=1500, batch=16, num_scene=128, k=16, lr=1e-3, fixed=False)
    assert np.mean(losses[-50:]) < np.mean(losses[:50])
    assert held_out_keypoint_error_m(net, 128, 16) < 0.02
