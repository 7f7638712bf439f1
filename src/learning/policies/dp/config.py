"""Configuration of the image Diffusion Policy baseline (network and training); saved (as JSON) in every checkpoint.

Paper preset: the table "Image-based Diffusion Policy baseline hyperparameters" (appendix C.1), which matches
Diffusion Policy's ``train_diffusion_unet_image_workspace.yaml``. Laptop preset: ``ImageDiffusionConfig.laptop``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from dexcraft_pb.keys import IMAGE_SIZE, N_CAMERAS
from learning.data.keys import POLICY_STATE_DIM
from learning.modules.diffusion import SAMPLERS, check_head_config
from learning.modules.resnet import NORM_LAYERS
from learning.optim import TrainConfig, steps_for_epochs
from learning.policies.presets import PAPER_EPOCH_FRAMES, check_preset, train_config_from_dict

# Training presets. Paper (table): AdamW lr 1e-4, betas (0.95, 0.999), weight decay 1e-6, batch 64, 1000 epochs,
# cosine with 500 warm-up steps, EMA max decay 0.9999; epochs become steps for a set of PAPER_EPOCH_FRAMES frames.
# Laptop: the same optimiser at batch 32 for 20000 steps, 32 passes over a 100-demo set (a step of the laptop
# network costs <= 0.95 s on one core, see ImageDiffusionConfig.laptop: <= 5.3 hours).
TRAINING = {
    "laptop": TrainConfig(steps=20000, batch_size=32, lr=1e-4, betas=(0.95, 0.999), weight_decay=1e-6,
                          warmup_steps=500, ema_max_decay=0.9999),
    "paper": TrainConfig(steps=steps_for_epochs(1000, PAPER_EPOCH_FRAMES, 64), batch_size=64, lr=1e-4,
                         betas=(0.95, 0.999), weight_decay=1e-6, warmup_steps=500, ema_max_decay=0.9999),
}


@dataclass
class ImageEncoderConfig:
    """The observation encoder: one ResNet-18 per camera view plus the robot state.

    Attributes:
        views: camera views (``image_0``, ``image_1``: the env's two cameras).
        image_size: stored image side, pixels (the env renders 128 x 128).
        resize: side the images are area-resized to before cropping (``image_size``: no resize).
        crop: side of the crop the ResNet sees: random in training, centred in evaluation.
        norm: the ResNet's normalisation layers, ``"group"`` (GroupNorm, C // 16 groups) or ``"batch"``.
        imagenet_norm: normalise [0, 1] pixels with the ImageNet mean and std.
        state_dim: the robot state's width (``POLICY_STATE_KEYS``), min-max normalised by the policy.
    """

    views: int = N_CAMERAS
    image_size: int = IMAGE_SIZE
    resize: int = IMAGE_SIZE
    crop: int = 76
    norm: str = "group"
    imagenet_norm: bool = True
    state_dim: int = POLICY_STATE_DIM

    def __post_init__(self) -> None:
        if self.norm not in NORM_LAYERS:
            raise ValueError(f"unknown norm {self.norm!r}; norms: {', '.join(NORM_LAYERS)}")
        if not 0 < self.crop <= self.resize <= self.image_size:
            raise ValueError(f"need 0 < crop ({self.crop}) <= resize ({self.resize}) <= image_size "
                             f"({self.image_size})")


@dataclass
class ImageDiffusionConfig:
    """The DP network: image + state encoder, FiLM 1-D UNet (global conditioning) and the noise schedule.

    Field defaults are the paper's (``learning.modules.diffusion.GoalDiffusionConfig`` explains each shared
    field); ``sampler`` is ``"ddpm"`` (ancestral, the paper's 100 inference steps) or ``"ddim"``.
    """

    action_dim: int = 22
    horizon: int = 16
    n_obs_steps: int = 2
    n_action_steps: int = 8
    encoder: ImageEncoderConfig = field(default_factory=ImageEncoderConfig)
    down_dims: tuple[int, ...] = (512, 1024, 2048)
    kernel_size: int = 5
    n_groups: int = 8
    step_embed_dim: int = 128
    num_train_timesteps: int = 100
    num_inference_steps: int = 100
    beta_schedule: str = "squaredcos_cap_v2"
    clip_sample: bool = True
    prediction_type: str = "epsilon"
    timestep_spacing: str = "leading"
    sampler: str = "ddpm"

    @classmethod
    def paper(cls, action_dim: int = 22) -> ImageDiffusionConfig:
        """The paper's table: 2 observation steps, horizon 16, 8 actions executed; DDPM 100 steps in training
        and in inference (squared cosine, epsilon prediction); UNet 512/1024/2048, kernel 5, 8 groups, step
        embedding 128; ResNet-18 + GroupNorm per view on 128 x 128 images, random crop 76 x 76, ImageNet
        normalisation. Global condition 2 x (2 x 512 + 73) = 2194."""
        return cls(action_dim=action_dim)

    @classmethod
    def laptop(cls, action_dim: int = 22) -> ImageDiffusionConfig:
        """Sized for 2 CPU cores; the observation window, horizon, executed actions, encoder architecture
        (ResNet-18 + GroupNorm per view, random/centre crop, ImageNet normalisation) and training schedule are
        the paper's. Scaled, with why (measured with random inputs of the real shapes on the shared 2-core
        x86-64 machine, torch 2.13 CPU, one thread, process CPU time, medians of 5 after warm-up; the machine
        ran other jobs at a load of ~6, so these are upper bounds):

        - **UNet 64/128** instead of 512/1024/2048 (318.6 M -> 4.6 M UNet parameters; the 2194-wide FiLM
          condition makes the paper's UNet larger than the low level's): the low level measured ~214 ms per
          denoising pass of a 263 M UNet on one core, so the paper's 100-step chunk would take ~20-30 s.
        - **DDIM 10 steps** instead of ancestral DDPM 100: a chunk of the small UNet costs 58 ms with 10 DDIM
          steps and 317 ms with 100 DDPM steps. With 10 DDIM steps the UNet **predicts the clean chunk**
          (``"sample"``) instead of the noise: the project measured a memorised window reproduced to 0.002 that
          way and to 0.09 with epsilon (``GoalDiffusionConfig.prediction_type``).
        - **Images area-resized 128 -> 64, crop 38** instead of crop 76 at 128: the same field of view
          (76/128 of the image), a quarter of the pixels. The ResNets dominate training (4 images per window):
          at batch 32 a step costs 0.95 s at 64/38 against 2.06 s at 128/76 (34 vs 16 windows/s).

        Chunk (8 actions) on one core: 58 ms (the two ResNets on 2 x 2 images: 26 ms; 10 UNet passes).
        """
        encoder = ImageEncoderConfig(resize=IMAGE_SIZE // 2, crop=38)
        return cls(action_dim=action_dim, encoder=encoder, down_dims=(64, 128), num_inference_steps=10,
                   prediction_type="sample", sampler="ddim")

    def __post_init__(self) -> None:
        if self.sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {self.sampler!r}; samplers: {', '.join(SAMPLERS)}")
        check_head_config(self)


@dataclass
class DPConfig:
    """Attributes:
    preset: "laptop" (sized for 2 CPU cores, by measurement) or "paper" (the paper's hyperparameters).
    action_dim: 22 (6-D end-effector delta + 16 LEAP joints).
    network: the DP network (built from the preset when None).
    training: optimiser, schedule, EMA, default steps and batch size (the preset's when None).
    """

    preset: str = "laptop"
    action_dim: int = 22
    network: ImageDiffusionConfig | None = None
    training: TrainConfig | None = None

    def __post_init__(self) -> None:
        check_preset(self.preset)
        if self.network is None:
            factory = ImageDiffusionConfig.laptop if self.preset == "laptop" else ImageDiffusionConfig.paper
            self.network = factory(action_dim=self.action_dim)
        if self.training is None:
            self.training = TRAINING[self.preset]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DPConfig:
        data = dict(data)
        net = dict(data.pop("network"))
        encoder = ImageEncoderConfig(**net.pop("encoder"))
        network = ImageDiffusionConfig(encoder=encoder, **{k: tuple(v) if isinstance(v, list) else v
                                                           for k, v in net.items()})
        training = train_config_from_dict(data.pop("training", None))
        return cls(network=network, training=training, **data)
