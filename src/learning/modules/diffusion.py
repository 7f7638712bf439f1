"""Diffusion policy cores: the shared diffusion head (FiLM 1-D UNet + DDPM/DDIM) and the paper's low level on it.

``ConditionalDiffusion`` is the head every diffusion policy here builds on: a global observation condition in, a
denoised action chunk out. ``GoalConditionedDiffusion`` (the paper's low level) adds the Act3D encoder; the image
Diffusion Policy baseline (``learning.policies.dp``) adds its ResNet-18 encoder.

Conventions:
- Actions are expected normalised to ``[-1, 1]`` per channel (the caller's normaliser); ``clip_sample``
  clips the predicted clean chunk to that range during sampling. Observations enter in metres / raw units,
  unnormalised, because the rotary encoding needs metric positions.
- A chunk is ``[B, H, Da]`` with ``H = horizon`` steps starting at the oldest observation step; the steps to
  execute are ``actions[:, model.action_slice]`` (``n_obs_steps - 1`` up to ``+ n_action_steps``), as in DP
  and DP3.
- Training predicts (by default) the noise added by diffusers' ``DDPMScheduler`` (100 steps, squared-cosine
  betas); sampling runs diffusers' ``DDIMScheduler`` on the same betas with 10 deterministic (eta = 0) steps.
  The noise schedule math is entirely the library's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import torch
from diffusers import DDIMScheduler, DDPMScheduler
from torch import Tensor, nn
from torch.nn import functional

from learning.modules.act3d_encoder import Act3DEncoder, Act3DEncoderConfig
from learning.modules.rng import Generators, draw, per_row
from learning.modules.unet1d import ConditionalUnet1D

__all__ = [
    "SAMPLERS",
    "ConditionalDiffusion",
    "DiffusionHeadConfig",
    "GoalConditionedDiffusion",
    "GoalDiffusionConfig",
    "check_head_config",
]

# Samplers a diffusion head can denoise with: DDIM (deterministic, eta = 0) or ancestral DDPM.
SAMPLERS = ("ddim", "ddpm")


class DiffusionHeadConfig(Protocol):
    """The fields a diffusion head reads from its network config (see ``GoalDiffusionConfig`` for each)."""

    action_dim: int
    horizon: int
    n_obs_steps: int
    n_action_steps: int
    down_dims: tuple[int, ...]
    kernel_size: int
    n_groups: int
    step_embed_dim: int
    num_train_timesteps: int
    num_inference_steps: int
    beta_schedule: str
    clip_sample: bool
    prediction_type: str
    timestep_spacing: str


def check_head_config(config: DiffusionHeadConfig) -> None:
    """A ``ValueError`` for a prediction type, horizon or step count the head cannot run."""
    if config.prediction_type not in ("epsilon", "sample", "v_prediction"):
        raise ValueError(f"unknown prediction_type {config.prediction_type!r}")
    multiple = 2 ** (len(config.down_dims) - 1)
    if config.horizon % multiple:
        raise ValueError(f"horizon {config.horizon} must be a multiple of {multiple} for {config.down_dims}")
    if config.n_obs_steps - 1 + config.n_action_steps > config.horizon:
        raise ValueError("n_obs_steps - 1 + n_action_steps must fit in the horizon")


class ConditionalDiffusion(nn.Module):
    """The diffusion head: ``(global condition [B, C]) -> action chunk [B, H, Da]``.

    A subclass builds its observation encoder first, then calls :meth:`build_head` with the condition's width
    (the order fixes which random numbers initialise which weights), and turns observations into the condition.
    """

    config: DiffusionHeadConfig

    def build_head(self, config: DiffusionHeadConfig, global_cond_dim: int, sampler: str = "ddim") -> None:
        """Create the UNet, the DDPM training schedule and the sampler (``SAMPLERS``) on the same betas."""
        if sampler not in SAMPLERS:
            raise ValueError(f"unknown sampler {sampler!r}; samplers: {', '.join(SAMPLERS)}")
        self.unet = ConditionalUnet1D(
            action_dim=config.action_dim,
            global_cond_dim=global_cond_dim,
            down_dims=config.down_dims,
            kernel_size=config.kernel_size,
            n_groups=config.n_groups,
            step_embed_dim=config.step_embed_dim,
        )
        schedule = {
            "num_train_timesteps": config.num_train_timesteps,
            "beta_schedule": config.beta_schedule,
            "clip_sample": config.clip_sample,
            "prediction_type": config.prediction_type,
        }
        self.noise_scheduler = DDPMScheduler(**schedule)
        # a DDPM sampler is a scheduler of its own: set_timesteps must not touch the training schedule
        self.sampler = (DDIMScheduler(**schedule, timestep_spacing=config.timestep_spacing) if sampler == "ddim"
                        else DDPMScheduler(**schedule))

    @property
    def action_slice(self) -> slice:
        """Steps of a sampled chunk to execute: from the current observation step, ``n_action_steps`` long."""
        start = self.config.n_obs_steps - 1
        return slice(start, start + self.config.n_action_steps)

    def check_action(self, action: Tensor) -> None:
        if action.shape[1:] != (self.config.horizon, self.config.action_dim):
            expected = f"[B, {self.config.horizon}, {self.config.action_dim}]"
            raise ValueError(f"action must be {expected}, got {tuple(action.shape)}")

    def denoising_loss(self, action: Tensor, cond: Tensor, generator: torch.Generator | None = None,
                       action_mask: Tensor | None = None) -> Tensor:
        """MSE between the UNet output and its target (the added noise for epsilon) for a ``[B, H, Da]``
        normalised chunk under condition ``cond``; with ``action_mask`` ((Da,) bool) averaged over the masked
        action entries only. ``generator``: optional source of the noise and diffusion steps."""
        B = action.shape[0]
        # drawn on the CPU generator wherever the network runs (``learning.device``), then moved
        noise = torch.randn(action.shape, generator=generator, dtype=action.dtype).to(action.device)
        steps = torch.randint(0, self.config.num_train_timesteps, (B,), generator=generator).to(action.device)
        noisy = self.noise_scheduler.add_noise(action, noise, steps)
        if self.config.prediction_type == "epsilon":
            target = noise
        elif self.config.prediction_type == "sample":
            target = action
        else:
            target = self.noise_scheduler.get_velocity(action, noise, steps)
        if action_mask is None:
            return functional.mse_loss(self.unet(noisy, steps, cond), target)
        error = functional.mse_loss(self.unet(noisy, steps, cond), target, reduction="none")
        return error[..., action_mask].mean()

    def denoise(self, cond: Tensor, generator: Generators = None,
                num_inference_steps: int | None = None) -> Tensor:
        """A normalised ``[B, H, Da]`` chunk sampled from noise under ``cond`` (call it without autograd)."""
        B = cond.shape[0]
        shape = (B, self.config.horizon, self.config.action_dim)
        # one CPU generator, or one per row (``learning.modules.rng``), draws the initial noise on any device:
        # the same seed, the same noise
        x = draw(torch.randn, shape, generator, dtype=cond.dtype).to(cond.device)
        self.sampler.set_timesteps(
            num_inference_steps or self.config.num_inference_steps, device=cond.device
        )
        cond_film = self.unet.condition_film(cond)  # once per chunk, not once per denoising step
        # an ancestral (DDPM) step draws its noise row by row from a list of generators (diffusers' randn_tensor)
        step_generator = list(generator) if per_row(generator) else generator  # type: ignore[arg-type]
        for t in self.sampler.timesteps:
            prediction = self.unet.denoise(x, t, cond_film)
            x = self.sampler.step(prediction, t, x, generator=step_generator).prev_sample
        return x


@dataclass
class GoalDiffusionConfig:
    """Everything that defines the low-level policy network and its noise schedule.

    Field defaults are the paper's values (appendix B.2, Table ``low_level_hparams``); use :meth:`paper` or
    :meth:`laptop` rather than the bare constructor.

    Attributes:
        action_dim: ``Da``: 22 (6-D end-effector delta + 16 LEAP joints) or 28 (canonical Shadow space).
        horizon: predicted chunk length ``H``.
        n_obs_steps: observation steps ``To`` the condition is built from.
        n_action_steps: steps of each chunk that are executed.
        encoder: observation encoder widths.
        down_dims, kernel_size, n_groups, step_embed_dim: UNet shape.
        num_train_timesteps, beta_schedule, clip_sample: DDPM training schedule (shared by the DDIM sampler).
        num_inference_steps: DDIM steps per chunk.
        prediction_type: what the UNet is trained to predict, in diffusers' terms: ``"epsilon"`` (the noise;
            default), ``"sample"`` (the clean chunk, as DP3 / ArticuBot configure it) or ``"v_prediction"``.
            Measured on one memorised 16 x 4 window after 500 training steps, mean abs error of 10 DDIM steps:
            0.091 with epsilon (each sample either nearly exact or off by 0.1-0.3; the same weights give 0.029
            with 50 DDIM steps and 0.008 with 100 ancestral DDPM steps), 0.002 with sample.
        timestep_spacing: diffusers' DDIM step placement. ``"leading"`` (t = 90, 80, ..., 0; the library
            default, as in DP and DP3) starts where the squared-cosine schedule keeps ``alpha_bar = 0.02``.
            ``"trailing"`` (99, ..., 9) starts where ``alpha_bar = 2.4e-7``: matched to pure noise, but with
            epsilon prediction the first clean-chunk estimate divides the noise error by
            ``sqrt(alpha_bar) = 5e-4`` and is mere clipping. Measured on a memorised window (1500 steps,
            32 samples): mean abs error 0.017 leading, 0.026 trailing, 0.057 linspace.
    """

    action_dim: int = 22
    horizon: int = 16
    n_obs_steps: int = 2
    n_action_steps: int = 4
    encoder: Act3DEncoderConfig = field(default_factory=Act3DEncoderConfig)
    down_dims: tuple[int, ...] = (512, 1024, 2048)
    kernel_size: int = 5
    n_groups: int = 8
    step_embed_dim: int = 128
    num_train_timesteps: int = 100
    num_inference_steps: int = 10
    beta_schedule: str = "squaredcos_cap_v2"
    clip_sample: bool = True
    prediction_type: str = "epsilon"
    timestep_spacing: str = "leading"

    @classmethod
    def paper(
        cls, action_dim: int = 22, num_keypoints: int = 16, state_dim: int = 73, point_feature_dim: int = 0
    ) -> GoalDiffusionConfig:
        """The paper's low level: UNet 512/1024/2048 (~260 M params), encoder output 64, state MLP [64, 64].

        The encoder's attention widths are not given in the paper; they follow ArticuBot's Act3D encoder
        (60 channels, 3 heads, 2 layers per cross-attention).
        """
        encoder = Act3DEncoderConfig(
            state_dim=state_dim,
            num_keypoints=num_keypoints,
            point_feature_dim=point_feature_dim,
            embed_dim=60,
            num_heads=3,
            scene_layers=2,
            goal_layers=2,
            out_dim=64,
            state_mlp_dims=(64, 64),
        )
        # DP3, which the paper's low level modifies, predicts the clean chunk ("sample"); with 10 DDIM steps it
        # reproduced a memorised chunk to 0.002 where epsilon prediction left 0.09 (see ``prediction_type``).
        return cls(action_dim=action_dim, encoder=encoder, down_dims=(512, 1024, 2048), prediction_type="sample")

    @classmethod
    def laptop(
        cls, action_dim: int = 22, num_keypoints: int = 16, state_dim: int = 73, point_feature_dim: int = 0
    ) -> GoalDiffusionConfig:
        """CPU-sized low level; everything but the network sizes is the paper's.

        Chosen by measuring candidates with ``learning.bench.bench_low_level`` on a 2-core x86-64 laptop-class machine
        (torch 2.13 CPU, AVX-512): one thread, batch 1, 1024 scene points, 16 keypoints, 2 observation steps,
        horizon 16, 10 DDIM steps; encoder once per chunk. Best of 4 interleaved rounds, each a median of 7
        calls (the machine was shared, so medians ran up to 2x higher). Training: batch 32, one thread.

        ===============  =======================  ======  ==========  ========  ========  ==========
        UNet down dims   encoder (width, layers)  params  encoder ms  chunk ms  chunk ms  train
                                                                      Da 22     Da 28     samples/s
        ===============  =======================  ======  ==========  ========  ========  ==========
        32, 64, 128      48, 1 + 1                1.92 M  2.1         23.0      24.9      150
        **64, 128**      **48, 1 + 1**            1.76 M  2.2         20.0      21.1      152
        96, 192          48, 1 + 1                3.21 M  2.3         27.6      ~28-37    131
        48, 96, 192      48, 1 + 1                3.50 M  2.2         32.8      35.0      137
        64, 128, 256     48, 1 + 1                5.57 M  2.3         43-53     44.7      121
        128, 256, 512    48, 1 + 1                18.8 M  2.3         136       145       67
        64, 128          60, 2 + 2 (ArticuBot)    1.86 M  5.0         23.5      23.6      61
        64, 128          96, 1 + 1                1.94 M  3.7         22.5      23.0      56
        512, 1024, 2048  60, 2 + 2 (paper)        263 M   4.9         2142      -         1.3 (b. 8)
        ===============  =======================  ======  ==========  ========  ========  ==========

        At batch 1 a denoising pass is bound by per-op overhead and weight reads, so the chunk time follows
        the UNet's depth and size; the encoder is cheap at inference but dominates training (the wider or
        deeper encoders cut training throughput 2.5x for no inference gain). The chosen row keeps the low
        level near the 20 ms that a < 50 ms high + low call leaves it, and trains at ~150 samples/s on one
        thread (~220 on two).
        """
        encoder = Act3DEncoderConfig(
            state_dim=state_dim,
            num_keypoints=num_keypoints,
            point_feature_dim=point_feature_dim,
            embed_dim=48,
            num_heads=2,
            scene_layers=1,
            goal_layers=1,
            point_mlp_dims=(48,),
            out_dim=64,
            state_mlp_dims=(64, 64),
        )
        return cls(action_dim=action_dim, encoder=encoder, down_dims=(64, 128), prediction_type="sample")

    def __post_init__(self) -> None:
        check_head_config(self)


class GoalConditionedDiffusion(ConditionalDiffusion):
    """Low-level policy network: ``(observations, sub-goal) -> action chunk [B, H, Da]`` by DDIM sampling."""

    config: GoalDiffusionConfig

    def __init__(self, config: GoalDiffusionConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = Act3DEncoder(config.encoder)
        self.build_head(config, config.n_obs_steps * self.encoder.feature_dim)

    def encode(
        self,
        pointcloud: Tensor,
        hand_kp: Tensor,
        goal_hand_kp: Tensor,
        state: Tensor,
        point_features: Tensor | None = None,
    ) -> Tensor:
        """Observation condition ``[B, To * feature_dim]``.

        Args:
            pointcloud: ``[B, To, N, 3]`` scene points (metres).
            hand_kp: ``[B, To, K, 3]`` current hand keypoints.
            goal_hand_kp: ``[B, K, 3]`` or ``[B, To, K, 3]`` sub-goal keypoints.
            state: ``[B, To, Ds]`` proprioception.
            point_features: optional ``[B, To, N, F]`` per-point channels.
        """
        if pointcloud.dim() != 4 or pointcloud.shape[1] != self.config.n_obs_steps:
            raise ValueError(
                f"pointcloud must be [B, {self.config.n_obs_steps}, N, 3], got {tuple(pointcloud.shape)}"
            )
        return self.encoder(pointcloud, hand_kp, goal_hand_kp, state, point_features)

    def compute_loss(
        self,
        action: Tensor,
        pointcloud: Tensor,
        hand_kp: Tensor,
        goal_hand_kp: Tensor,
        state: Tensor,
        point_features: Tensor | None = None,
        generator: torch.Generator | None = None,
        action_mask: Tensor | None = None,
    ) -> Tensor:
        """Denoising loss: MSE between the UNet output and its target (the added noise for epsilon); with
        ``action_mask`` ((Da,) bool) averaged over the masked action entries only.

        Args:
            action: ``[B, H, Da]`` normalised action chunk.
            pointcloud, hand_kp, goal_hand_kp, state, point_features: as in :meth:`encode`.
            generator: optional source of the noise and diffusion steps (for reproducible losses).

        Returns:
            Scalar loss.
        """
        self.check_action(action)
        cond = self.encode(pointcloud, hand_kp, goal_hand_kp, state, point_features)
        return self.denoising_loss(action, cond, generator, action_mask)

    def sample_actions(
        self,
        pointcloud: Tensor,
        hand_kp: Tensor,
        goal_hand_kp: Tensor,
        state: Tensor,
        point_features: Tensor | None = None,
        generator: Generators = None,
        num_inference_steps: int | None = None,
    ) -> Tensor:
        """Sample a normalised action chunk by DDIM (eta = 0).

        Args:
            pointcloud, hand_kp, goal_hand_kp, state, point_features: as in :meth:`encode`.
            generator: source of the initial noise; the same seed gives the same chunk. One generator per batch
                row (``learning.modules.rng``) gives each row the noise it would draw alone.
            num_inference_steps: DDIM steps; ``config.num_inference_steps`` when None.

        Returns:
            ``[B, H, Da]`` in ``[-1, 1]``, without autograd history.
        """
        # inference_mode is ~6% faster than no_grad at batch 1; the clone outside it hands back an ordinary
        # tensor, so callers may still modify the result in place.
        with torch.inference_mode():
            cond = self.encode(pointcloud, hand_kp, goal_hand_kp, state, point_features)
            x = self.denoise(cond, generator, num_inference_steps)
        return x.clone()
