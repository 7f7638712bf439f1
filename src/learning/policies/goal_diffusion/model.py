"""The low-level policy: normalisation + augmentation around ``GoalConditionedDiffusion``.

Batch layout (``learning.data.keys``): ``obs/*`` (B, To, ...), ``action`` (B, H, Da), ``goal_hand_kp`` (B, K, 3).
Actions and the ``POLICY_STATE_DIM``-D state are min-max normalised to [-1, 1] with ranges fitted on the training
data and stored as buffers (so they travel in the checkpoint); point clouds stay in metres (the rotary encoding's
wavelengths are in metres).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch import Tensor, nn

from dexcraft_pb.demos.dataset import DemoDataset
from learning.data.augment import jitter, perturb_keypoints, random_point_subset
from learning.data.keys import ACTION, GOAL_HAND_KP, LOW_OBS_KEYS, OBS, STAGE
from learning.data.normalizer import MinMaxNormalizer
from learning.data.windows import DemoWindows, state_vector
from learning.modules.diffusion import GoalConditionedDiffusion
from learning.modules.rng import Generators
from learning.policies.base import BatchSampler, PolicyModel
from learning.policies.goal_diffusion.config import GoalDiffusionPolicyConfig

# Smallest state span the normaliser divides by (rad, rad/s, m): a 5 mrad drift of a joint the demos held still
# moves its input by 0.1, not by 100.
STATE_MIN_SPAN = 0.1


@torch.no_grad()
def fit_action_state(action_norm: MinMaxNormalizer, state_norm: MinMaxNormalizer, data: TensorDictBase) -> None:
    """Fit an action and a ``state_vector`` normaliser on the real (not padded) frames of ``data`` [N]."""
    real = ~data["is_pad"] if "is_pad" in set(data.keys()) else slice(None)  # no `in` on a TensorDict
    action_norm.fit(data[ACTION][real].to(torch.float32))
    state_norm.fit(state_vector(data[real]))


class GoalDiffusionPolicy(PolicyModel):
    """(observation window, sub-goal keypoints) -> action chunk."""

    kind = "low"
    config_class = GoalDiffusionPolicyConfig
    required_keys = LOW_OBS_KEYS
    config: GoalDiffusionPolicyConfig

    def __init__(self, config: GoalDiffusionPolicyConfig) -> None:
        super().__init__(config)
        self.net = GoalConditionedDiffusion(config.network)
        self.action_norm = MinMaxNormalizer(config.action_dim)
        # POLICY_STATE_DIM for LEAP; the canonical space's wider state for pretraining and transfer
        self.state_norm = MinMaxNormalizer(config.network.encoder.state_dim, eps=STATE_MIN_SPAN)

    @classmethod
    def make_sampler(cls, dataset: DemoDataset, config: GoalDiffusionPolicyConfig, batch_size: int) -> DemoWindows:
        net = config.network
        return DemoWindows(dataset, n_obs=net.n_obs_steps, horizon=net.horizon, batch_size=batch_size)

    def prepare(self, sampler: BatchSampler) -> None:
        self.fit_normalizers(sampler.data)

    def fit_normalizers(self, data: TensorDictBase) -> None:
        """Fit action and state ranges on the training frames (a TensorDict [N] of stored steps)."""
        fit_action_state(self.action_norm, self.state_norm, data)

    def _inputs(self, obs: TensorDictBase, goal: Tensor, train: bool,
                generator: Generators = None) -> dict[str, Tensor]:
        points = obs["pointcloud"].to(torch.float32)
        labels = obs["point_labels"].to(torch.float32)
        # The encoder's cost is linear in the scene points and dominates training: the laptop preset encodes a
        # fresh random subset per window (a quarter of the cost, and an augmentation in training).
        points, labels = random_point_subset(points, labels, self.config.scene_points, generator,
                                             object_share=self.config.object_share)
        if train:
            points = jitter(points, self.config.pointcloud_noise)
        features = labels if self.config.use_point_labels else None
        return {
            "pointcloud": points,
            "hand_kp": obs["hand_kp"].to(torch.float32),
            "goal_hand_kp": goal.to(torch.float32),
            "state": self.state_norm.normalize(state_vector(obs)),
            "point_features": features,
        }

    def training_goal(self, batch: TensorDictBase) -> Tensor:
        """The batch's sub-goals as the loss sees them: perturbed by the configured goal noise, if any."""
        goal = batch[GOAL_HAND_KP].to(torch.float32)
        if self.config.goal_noise > 0 or self.config.goal_rotation_noise_deg > 0:
            perturbed = perturb_keypoints(goal, self.config.goal_noise, self.config.goal_rotation_noise_deg)
            # only the sub-goals of the later stages: those are the ones a learned high level misses
            later = (batch[STAGE] >= self.config.goal_noise_min_stage).view(-1, 1, 1)
            goal = torch.where(later, perturbed, goal)
        return goal

    def compute_loss(self, batch: TensorDictBase) -> Tensor:
        action = self.action_norm.normalize(batch[ACTION].to(torch.float32))
        goal = self.training_goal(batch)
        return self.net.compute_loss(action, **self._inputs(batch[OBS], goal, train=True))

    def predict_chunk(self, obs: TensorDictBase, goal_hand_kp: Tensor,
                      generator: Generators = None) -> Tensor:
        """(B, n_action, Da) actions to execute, in physical units, on the CPU. The inputs may be on the CPU
        (they move to the policy's device); ``generator`` is a CPU generator."""
        device = self.device
        inputs = self._inputs(obs.to(device), goal_hand_kp.to(device), train=False, generator=generator)
        chunk = self.net.sample_actions(**inputs, generator=generator)
        return self.action_norm.unnormalize(chunk[:, self.net.action_slice]).cpu()


def as_td_module(policy: GoalDiffusionPolicy) -> TensorDictModule:
    """The policy as a TensorDictModule: in ``obs`` (window) + ``goal_hand_kp``, out ``action_chunk``."""

    class _Wrapper(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.policy = policy

        def forward(self, *tensors: Tensor) -> Tensor:
            *window, goal = tensors
            obs = TensorDict(dict(zip(LOW_OBS_KEYS, window, strict=True)), batch_size=window[0].shape[:1])
            return self.policy.predict_chunk(obs, goal)

    return TensorDictModule(_Wrapper(), in_keys=[(OBS, k) for k in LOW_OBS_KEYS] + [GOAL_HAND_KP],
                            out_keys=["action_chunk"])
