"""ResNet-18 (He et al. 2016) with torchvision's exact layout, and the GroupNorm feature backbone of Diffusion Policy.

torchvision cannot be imported beside every torch build this project runs on (its compiled operators must match
the torch build), so the network is written out here: BasicBlocks in four stages of two, 64-128-256-512 channels,
a 7x7 stride-2 stem and a 3x3 max pool, global average pooling. Module names, construction order and weight
initialisation follow torchvision's ``resnet18``, so the two have the same parameter names and shapes and, from
the same torch seed, the same initial weights: 11,689,512 parameters with the 1000-class ``fc``, 11,176,512
without it. :func:`resnet18_backbone` takes torchvision's own network when torchvision imports (the optional
``vision`` extra) and this one otherwise; their state dicts are interchangeable.

Diffusion Policy's image encoder (``resnet18(weights=None)``, ``fc`` replaced by the identity, every BatchNorm2d
replaced by ``GroupNorm(C // 16, C)``) is :func:`resnet18_backbone` with its defaults: ``[B, 3, H, W] -> [B, 512]``.
"""

from __future__ import annotations

from collections.abc import Callable

from torch import Tensor, nn

NormLayer = Callable[[int], nn.Module]
# Channels per GroupNorm group in Diffusion Policy's encoder (4, 8, 16, 32 groups for 64..512 channels).
GROUP_NORM_CHANNELS = 16
RESNET18_FEATURES = 512
RESNET18_BLOCKS = (2, 2, 2, 2)


def group_norm(channels: int) -> nn.GroupNorm:
    """Diffusion Policy's BatchNorm replacement: ``channels // 16`` groups (batch-size independent, EMA-safe)."""
    return nn.GroupNorm(num_groups=channels // GROUP_NORM_CHANNELS, num_channels=channels)


NORM_LAYERS: dict[str, NormLayer] = {"group": group_norm, "batch": nn.BatchNorm2d}


def _conv3x3(in_channels: int, out_channels: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(in_channels, out_channels, kernel_size=3, stride=stride, padding=1, bias=False)


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with a residual connection (a strided 1x1 projection when the shape changes)."""

    def __init__(self, in_channels: int, channels: int, stride: int, norm_layer: NormLayer,
                 downsample: nn.Module | None = None) -> None:
        super().__init__()
        self.conv1 = _conv3x3(in_channels, channels, stride)
        self.bn1 = norm_layer(channels)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = _conv3x3(channels, channels)
        self.bn2 = norm_layer(channels)
        self.downsample = downsample

    def forward(self, x: Tensor) -> Tensor:
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        identity = x if self.downsample is None else self.downsample(x)
        return self.relu(out + identity)


class ResNet18(nn.Module):
    """``[B, 3, H, W] -> [B, num_classes]`` (``fc``) over 512 globally pooled features.

    Args:
        num_classes: width of the final linear layer (torchvision's 1000).
        norm_layer: ``"batch"`` (torchvision's default) or ``"group"`` (Diffusion Policy's), or a callable
            ``channels -> module``.
    """

    def __init__(self, num_classes: int = 1000, norm_layer: str | NormLayer = "batch") -> None:
        super().__init__()
        norm = NORM_LAYERS[norm_layer] if isinstance(norm_layer, str) else norm_layer
        self.conv1 = nn.Conv2d(3, 64, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = norm(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        channels = 64
        for stage, (width, blocks) in enumerate(zip((64, 128, 256, 512), RESNET18_BLOCKS, strict=True), start=1):
            stride = 1 if stage == 1 else 2
            layers: list[nn.Module] = []
            for index in range(blocks):
                block_stride = stride if index == 0 else 1
                downsample = None
                if block_stride != 1 or channels != width:
                    # built before its block, as torchvision does: the same draws initialise the same weights
                    downsample = nn.Sequential(
                        nn.Conv2d(channels, width, kernel_size=1, stride=block_stride, bias=False), norm(width))
                layers.append(BasicBlock(channels, width, block_stride, norm, downsample))
                channels = width
            self.add_module(f"layer{stage}", nn.Sequential(*layers))
        self.avgpool = nn.AdaptiveAvgPool2d((1, 1))
        self.fc: nn.Module = nn.Linear(RESNET18_FEATURES, num_classes)
        for module in self.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(module, (nn.BatchNorm2d, nn.GroupNorm)):
                nn.init.constant_(module.weight, 1)
                nn.init.constant_(module.bias, 0)

    def forward(self, x: Tensor) -> Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return self.fc(self.avgpool(x).flatten(1))


def torchvision_resnet18(norm_layer: NormLayer) -> nn.Module | None:
    """torchvision's ``resnet18(weights=None)`` with ``norm_layer``, or None where torchvision does not import."""
    try:
        from torchvision.models import resnet18
    except (ImportError, RuntimeError):  # RuntimeError: built for another torch ("operator ... does not exist")
        return None
    return resnet18(weights=None, norm_layer=norm_layer)


def resnet18_backbone(norm: str = "group", prefer_torchvision: bool = True) -> nn.Module:
    """Randomly initialised ResNet-18 feature extractor ``[B, 3, H, W] -> [B, 512]`` (``fc`` is the identity).

    ``norm``: ``"group"`` (Diffusion Policy: GroupNorm, C // 16 groups) or ``"batch"``. torchvision's network
    where it imports (and ``prefer_torchvision``), else :class:`ResNet18`; both build the same modules in the same
    order, so a seed gives the same weights and their checkpoints load into each other.
    """
    network = torchvision_resnet18(NORM_LAYERS[norm]) if prefer_torchvision else None
    if network is None:
        network = ResNet18(norm_layer=norm)
    network.fc = nn.Identity()
    return network
