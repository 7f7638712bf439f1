"""FiLM-conditioned 1-D UNet."""

from __future__ import annotations

import pytest
import torch
from torch import nn
from torch.nn import functional

from learning.modules.unet1d import ConditionalResidualBlock1D, ConditionalUnet1D, SinusoidalStepEmbedding


def _perturb_film(unet: ConditionalUnet1D, seed: int = 0) -> None:
    """FiLM starts as the identity; give it random weights so the condition has an effect."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for layer in (unet.film_step, unet.film_cond):
            layer.weight.copy_(torch.randn(layer.weight.shape, generator=g) * 0.05)


@pytest.mark.parametrize("down_dims", [(16,), (16, 32), (16, 32, 64)])
@pytest.mark.parametrize("action_dim", [22, 28])
def test_unet_shapes(down_dims: tuple[int, ...], action_dim: int) -> None:
    unet = ConditionalUnet1D(action_dim, global_cond_dim=40, down_dims=down_dims, step_embed_dim=32)
    x = torch.randn(3, 16, action_dim)
    out = unet(x, torch.tensor([0, 50, 99]), torch.randn(3, 40))
    assert out.shape == x.shape
    assert unet(x, 7, torch.randn(3, 40)).shape == x.shape  # scalar step broadcast over the batch


def test_unet_uses_paper_conv_settings() -> None:
    unet = ConditionalUnet1D(22, global_cond_dim=40, down_dims=(16, 32), kernel_size=5, n_groups=8)
    blocks = [m for m in unet.modules() if isinstance(m, ConditionalResidualBlock1D)]
    assert len(blocks) == 2 * 2 + 2 + 2 * 1  # two per encoder level, two in the middle, two per decoder level
    for b in blocks:
        conv, norm, act = b.block1
        assert conv.kernel_size == (5,) and norm.num_groups == 8 and isinstance(act, nn.Mish)


def test_condition_and_step_change_the_output() -> None:
    torch.manual_seed(0)
    unet = ConditionalUnet1D(6, global_cond_dim=12, down_dims=(16, 32), step_embed_dim=32)
    _perturb_film(unet)
    x, cond = torch.randn(2, 16, 6), torch.randn(2, 12)
    out = unet(x, 10, cond)
    assert not torch.allclose(unet(x, 10, cond + 1.0), out)
    assert not torch.allclose(unet(x, 60, cond), out)


def test_precomputed_condition_matches_forward() -> None:
    torch.manual_seed(0)
    unet = ConditionalUnet1D(6, global_cond_dim=12, down_dims=(16, 32), step_embed_dim=32)
    _perturb_film(unet)
    x, cond, t = torch.randn(2, 16, 6), torch.randn(2, 12), torch.tensor([3, 80])
    torch.testing.assert_close(unet.denoise(x, t, unet.condition_film(cond)), unet(x, t, cond))


def test_stacked_film_equals_per_block_linear_on_concatenation() -> None:
    torch.manual_seed(0)
    unet = ConditionalUnet1D(6, global_cond_dim=12, down_dims=(16, 32), step_embed_dim=32)
    _perturb_film(unet)
    t, cond = torch.tensor([5, 40]), torch.randn(2, 12)
    step = unet.step_encoder(t)
    stacked = unet.film_step(functional.mish(step)) + unet.condition_film(cond)
    reference = nn.Linear(32 + 12, stacked.shape[1])
    with torch.no_grad():
        reference.weight.copy_(torch.cat((unet.film_step.weight, unet.film_cond.weight), dim=1))
        reference.bias.copy_(unet.film_step.bias)
    torch.testing.assert_close(stacked, reference(functional.mish(torch.cat((step, cond), dim=1))))


def test_step_embedding() -> None:
    emb = SinusoidalStepEmbedding(8)(torch.tensor([0, 1, 99]))
    assert emb.shape == (3, 8)
    torch.testing.assert_close(emb[0], torch.tensor([0.0] * 4 + [1.0] * 4))


def test_unet_rejects_bad_configs() -> None:
    with pytest.raises(ValueError, match="multiple"):
        ConditionalUnet1D(6, 12, down_dims=(16, 32, 64))(torch.randn(1, 6, 6), 0, torch.randn(1, 12))
    with pytest.raises(ValueError, match="groups"):
        ConditionalUnet1D(6, 12, down_dims=(12,))
    with pytest.raises(ValueError, match="odd"):
        ConditionalUnet1D(6, 12, down_dims=(16,), kernel_size=4)
