"""The project ResNet-18: torchvision's layout (names, shapes, parameter count) and DP's GroupNorm backbone."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from learning.modules.resnet import ResNet18, resnet18_backbone, torchvision_resnet18

# torchvision 0.28 resnet18(): every convolution and the classifier, as torchvision names them (recorded from its
# resnet.py: 7x7 stem, BasicBlocks [2, 2, 2, 2] at 64/128/256/512 channels, a 1x1 projection opening stages 2-4).
RECORDED_WEIGHTS = {
    "conv1.weight": (64, 3, 7, 7),
    **{f"layer1.{b}.conv{i}.weight": (64, 64, 3, 3) for b in (0, 1) for i in (1, 2)},
    **{name: shape for stage, (c_in, c) in enumerate(((64, 128), (128, 256), (256, 512)), start=2)
       for name, shape in {f"layer{stage}.0.conv1.weight": (c, c_in, 3, 3),
                           f"layer{stage}.0.conv2.weight": (c, c, 3, 3),
                           f"layer{stage}.0.downsample.0.weight": (c, c_in, 1, 1),
                           f"layer{stage}.1.conv1.weight": (c, c, 3, 3),
                           f"layer{stage}.1.conv2.weight": (c, c, 3, 3)}.items()},
    "fc.weight": (1000, 512),
}
PARAMS_WITH_FC = 11_689_512
PARAMS_WITHOUT_FC = 11_176_512


def _shapes(model: nn.Module) -> dict[str, tuple[int, ...]]:
    return {name: tuple(p.shape) for name, p in model.named_parameters()}


def test_resnet18_has_torchvisions_layout_and_parameter_count() -> None:
    model = ResNet18()
    shapes = _shapes(model)
    reference = torchvision_resnet18(nn.BatchNorm2d)
    if reference is not None:  # torchvision imports here: compare with the real thing
        assert shapes == _shapes(reference)
        assert {k: tuple(v.shape) for k, v in model.state_dict().items()} == {
            k: tuple(v.shape) for k, v in reference.state_dict().items()}
    weights = {name: shape for name, shape in shapes.items() if len(shape) > 1}
    assert weights == RECORDED_WEIGHTS
    # every norm layer follows its convolution: weight and bias of the convolution's width
    for name, shape in shapes.items():
        if ".bn" in name or name.startswith("bn") or "downsample.1" in name:
            conv = name.replace("bn", "conv").replace("downsample.1", "downsample.0").rsplit(".", 1)[0]
            assert shape == (RECORDED_WEIGHTS[f"{conv}.weight"][0],)
    assert sum(p.numel() for p in model.parameters()) == PARAMS_WITH_FC
    assert model(torch.rand(2, 3, 64, 64)).shape == (2, 1000)


def test_dp_backbone_uses_group_norm_and_pools_512_features() -> None:
    backbone = resnet18_backbone(prefer_torchvision=False)
    assert sum(p.numel() for p in backbone.parameters()) == PARAMS_WITHOUT_FC
    norms = [m for m in backbone.modules() if isinstance(m, (nn.GroupNorm, nn.BatchNorm2d))]
    assert len(norms) == 20 and all(isinstance(m, nn.GroupNorm) for m in norms)
    assert all(m.num_groups == m.num_channels // 16 for m in norms)
    assert {m.num_groups for m in norms} == {4, 8, 16, 32}
    assert not list(backbone.buffers())  # no running statistics: batch-size independent, EMA-safe
    backbone.eval()
    # global average pooling: any image size gives 512 features, and one image's features ignore the others'
    for size in (12, 38, 76):
        assert backbone(torch.rand(3, 3, size, size)).shape == (3, 512)
    x = torch.rand(2, 3, 38, 38)
    torch.testing.assert_close(backbone(x)[:1], backbone(x[:1]))


def test_same_seed_same_weights_with_torchvisions_initialisation() -> None:
    torch.manual_seed(0)
    a = resnet18_backbone(prefer_torchvision=False)
    torch.manual_seed(0)
    b = resnet18_backbone(prefer_torchvision=False)
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True))
    # kaiming (fan_out) convolutions, unit norm scales: torchvision's initialisation
    std = a.layer4[1].conv2.weight.std().item()
    assert std == pytest.approx((2.0 / (512 * 9)) ** 0.5, rel=0.05)
    assert torch.equal(a.layer1[0].bn1.weight, torch.ones(64))


def test_torchvision_and_project_networks_draw_the_same_weights() -> None:
    torch.manual_seed(0)
    a = resnet18_backbone(prefer_torchvision=False)
    torch.manual_seed(0)
    reference = torchvision_resnet18(lambda c: nn.GroupNorm(c // 16, c))
    if reference is None:
        pytest.skip("torchvision does not import beside this torch build")
    reference.fc = nn.Identity()
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), reference.state_dict().values(),
                                                 strict=True))
