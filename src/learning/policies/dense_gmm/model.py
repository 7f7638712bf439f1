"""The high-level policy: PointNet++ MSG over the scene cloud + current hand keypoints -> dense GMM sub-goal.

Input points: the 1024 scene points (tool and hand, labels [is_object, is_hand]) and the 16 current hand
keypoints, each point with a one-hot type label [object, hand, keypoint]. Every input point proposes a
16-keypoint sub-goal (its position + a predicted displacement) with a mixture weight; inference draws an
anchor from the weights and returns its mean (no extra noise), or the argmax anchor in ``mode``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor

from dexcraft_pb.demos.dataset import DemoDataset
from learning.data.augment import jitter, random_point_subset
from learning.data.frames import DemoFrames
from learning.data.keys import GOAL_HAND_KP, HAND_KP, HIGH_FRAME_KEYS, POINT_LABELS, POINTCLOUD
from learning.modules.dense_gmm import DenseGMMHead, DenseGMMNet, mode_subgoal, sample_subgoal
from learning.modules.pointnet2 import PointNet2MSG
from learning.modules.rng import Generators
from learning.objectives.gmm_nll import high_level_gmm_loss
from learning.policies.base import PolicyModel
from learning.policies.dense_gmm.config import SubgoalPolicyConfig


def high_level_input(pointcloud: Tensor, point_labels: Tensor, hand_kp: Tensor) -> tuple[Tensor, Tensor]:
    """(B, N, 3) + (B, N, 2) + (B, K, 3) -> xyz (B, N + K, 3) and one-hot features (B, N + K, 3)."""
    B, K = hand_kp.shape[0], hand_kp.shape[1]
    scene_features = torch.cat([point_labels.to(pointcloud.dtype), pointcloud.new_zeros(B, pointcloud.shape[1], 1)],
                               dim=-1)
    kp_features = pointcloud.new_zeros(B, K, 3)
    kp_features[..., 2] = 1.0
    return torch.cat([pointcloud, hand_kp.to(pointcloud.dtype)], dim=1), torch.cat([scene_features, kp_features], 1)


class SubgoalPolicy(PolicyModel):
    """Scene + current keypoints -> sub-goal keypoints (B, K, 3)."""

    kind = "high"
    config_class = SubgoalPolicyConfig
    required_keys = HIGH_FRAME_KEYS
    config: SubgoalPolicyConfig

    def __init__(self, config: SubgoalPolicyConfig) -> None:
        super().__init__(config)
        backbone = PointNet2MSG(config.backbone)
        self.net = DenseGMMNet(backbone, DenseGMMHead(backbone.out_dim, config.num_keypoints))

    def forward_gmm(self, pointcloud: Tensor, point_labels: Tensor, hand_kp: Tensor) -> tuple[Tensor, Tensor]:
        xyz, features = high_level_input(pointcloud, point_labels, hand_kp)
        return self.net(xyz, features)

    @classmethod
    def make_sampler(cls, dataset: DemoDataset, config: SubgoalPolicyConfig, batch_size: int) -> DemoFrames:
        return DemoFrames(dataset, HIGH_FRAME_KEYS, batch_size)

    def compute_loss(self, batch: TensorDictBase) -> Tensor:
        # A random subset of the scene (laptop: 512 of 1024 points) halves the FPS and grouping work.
        points, labels = random_point_subset(batch[POINTCLOUD].to(torch.float32), batch[POINT_LABELS],
                                             self.config.scene_points, object_share=self.config.object_share)
        points = jitter(points, self.config.pointcloud_noise)
        means, logits = self.forward_gmm(points, labels, batch[HAND_KP].to(torch.float32))
        return high_level_gmm_loss(means, logits, batch[GOAL_HAND_KP].to(torch.float32), self.config.sigmas,
                                   self.config.uniform_weight)

    @torch.no_grad()
    def predict(self, pointcloud: Tensor, point_labels: Tensor, hand_kp: Tensor, mode: bool = False,
                generator: Generators = None) -> Tensor:
        """(B, K, 3) sub-goal on the CPU: a sampled anchor's mean (default) or the most likely anchor's (``mode``).

        The inputs may be on the CPU (they move to the policy's device); the anchor is drawn on the CPU, from
        ``generator`` (a CPU generator), so a seed picks the same anchors on any device.
        """
        device = self.device
        points, labels = random_point_subset(pointcloud.to(device, torch.float32), point_labels.to(device),
                                             self.config.scene_points, generator, object_share=self.config.object_share)
        means, logits = self.forward_gmm(points, labels, hand_kp.to(device, torch.float32))
        means, logits = means.cpu(), logits.cpu()
        if mode:
            return mode_subgoal(means, logits)
        return sample_subgoal(means, logits, generator=generator)
