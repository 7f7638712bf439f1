"""The DP network: a ResNet-18 per camera view + the robot state, globally conditioning the shared diffusion head.

Shapes: ``rgb`` ``[B, To, V, 3, S, S]`` uint8 (the stored images), ``state`` ``[B, To, Ds]`` (normalised by the
policy). Each image is resized to ``resize`` (area), cropped to ``crop`` (a random window per image in training,
the centre in evaluation), scaled to [0, 1] and ImageNet-normalised, then its view's ResNet-18 (GroupNorm, global
average pooling) gives 512 features; the views' features and the state of each of the ``To`` steps, concatenated,
are the UNet's global FiLM condition ``[B, To * (V * 512 + Ds)]``.

Diffusion Policy's own code feeds ImageNet statistics pixels already mapped to [-1, 1] (its normaliser runs
first); here they see [0, 1] pixels, as the statistics are meant for. The encoders start from random weights, as
DP's (``weights=None``), so this only moves the input's offset.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn import functional

from learning.modules.diffusion import ConditionalDiffusion
from learning.modules.resnet import RESNET18_FEATURES, resnet18_backbone
from learning.policies.dp.config import ImageDiffusionConfig, ImageEncoderConfig

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def crop_images(images: Tensor, size: int, generator: torch.Generator | None = None,
                random: bool = True) -> Tensor:
    """``[N, C, H, W] -> [N, C, size, size]``: a random window per image (``random``) or the centre one."""
    n, _, height, width = images.shape
    if random:
        top = torch.randint(0, height - size + 1, (n,), generator=generator)
        left = torch.randint(0, width - size + 1, (n,), generator=generator)
    else:
        top = torch.full((n,), (height - size) // 2)
        left = torch.full((n,), (width - size) // 2)
    span = torch.arange(size)
    rows = (top[:, None] + span)[:, None, :, None]  # [N, 1, size, 1]
    cols = (left[:, None] + span)[:, None, None, :]  # [N, 1, 1, size]
    return images[torch.arange(n)[:, None, None, None], torch.arange(images.shape[1])[None, :, None, None],
                  rows, cols]


class MultiViewImageEncoder(nn.Module):
    """``(rgb [B, To, V, 3, S, S] uint8, state [B, To, Ds]) -> [B, To * feature_dim]``, one ResNet per view."""

    def __init__(self, config: ImageEncoderConfig) -> None:
        super().__init__()
        self.config = config
        self.backbones = nn.ModuleList(resnet18_backbone(config.norm) for _ in range(config.views))
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.feature_dim = config.views * RESNET18_FEATURES + config.state_dim

    def preprocess(self, images: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """``[N, 3, S, S]`` uint8 -> ``[N, 3, crop, crop]`` float: resize, crop (random while training),
        [0, 1], ImageNet normalisation (DP's order)."""
        c = self.config
        if tuple(images.shape[-2:]) != (c.image_size, c.image_size):
            raise ValueError(f"images must be {c.image_size} x {c.image_size}, got {tuple(images.shape[-2:])}")
        x = images.to(torch.float32)
        if c.resize != c.image_size:
            x = functional.interpolate(x, size=(c.resize, c.resize), mode="area")
        x = crop_images(x, c.crop, generator, random=self.training) / 255.0
        return (x - self.mean) / self.std if c.imagenet_norm else x

    def forward(self, rgb: Tensor, state: Tensor, generator: torch.Generator | None = None) -> Tensor:
        B, To, V = rgb.shape[:3]
        if self.config.views != V or rgb.shape[3] != 3:
            raise ValueError(f"rgb must be [B, To, {self.config.views}, 3, H, W], got {tuple(rgb.shape)}")
        views = [backbone(self.preprocess(rgb[:, :, v].reshape(B * To, *rgb.shape[3:]), generator))
                 for v, backbone in enumerate(self.backbones)]
        features = torch.cat([*views, state.reshape(B * To, -1)], dim=-1)
        return features.reshape(B, To * self.feature_dim)


class ImageConditionedDiffusion(ConditionalDiffusion):
    """DP network: ``(rgb, state) -> action chunk [B, H, Da]`` (normalised actions, as the shared head expects)."""

    config: ImageDiffusionConfig

    def __init__(self, config: ImageDiffusionConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = MultiViewImageEncoder(config.encoder)
        self.build_head(config, config.n_obs_steps * self.encoder.feature_dim, sampler=config.sampler)

    def encode(self, rgb: Tensor, state: Tensor, generator: torch.Generator | None = None) -> Tensor:
        if rgb.dim() != 6 or rgb.shape[1] != self.config.n_obs_steps:
            raise ValueError(f"rgb must be [B, {self.config.n_obs_steps}, V, 3, H, W], got {tuple(rgb.shape)}")
        return self.encoder(rgb, state, generator)

    def compute_loss(self, action: Tensor, rgb: Tensor, state: Tensor,
                     generator: torch.Generator | None = None) -> Tensor:
        """Denoising loss of a ``[B, H, Da]`` normalised chunk (crops and noise from ``generator``)."""
        self.check_action(action)
        return self.denoising_loss(action, self.encode(rgb, state, generator), generator)

    def sample_actions(self, rgb: Tensor, state: Tensor, generator: torch.Generator | None = None,
                       num_inference_steps: int | None = None) -> Tensor:
        """A normalised ``[B, H, Da]`` chunk in [-1, 1] (``config.sampler``), without autograd history."""
        with torch.inference_mode():
            x = self.denoise(self.encode(rgb, state), generator, num_inference_steps)
        return x.clone()
