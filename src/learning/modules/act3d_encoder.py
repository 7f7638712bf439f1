"""Act3D-style observation encoder for the goal-conditioned low-level policy.

Per observation step the encoder turns

- the scene point cloud ``[N, 3]`` (plus optional per-point channels such as one-hot labels),
- the current hand keypoints ``[K, 3]``,
- the sub-goal hand keypoints ``[K, 3]`` and
- the proprioceptive state ``[Ds]``

into one fixed-size feature vector. Scene points are embedded by a point-wise MLP; each current keypoint
becomes a query token that cross-attends to the scene features, then to goal-keypoint tokens. Both attentions
carry 3-D rotary position encoding on queries and keys, so the logits see the hand-to-scene and hand-to-goal
offsets rather than absolute positions. The ``K`` query tokens are projected to ``out_dim`` channels (the
condition does not grow with ``K``) and concatenated with a state-MLP embedding, as DP3 concatenates its point
and state features.

Point-type one-hot labels are implicit here: scene points, current keypoints and goal keypoints enter through
separate embeddings, so no label channels are needed to tell them apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.nn import functional

from learning.modules.rotary3d import RotaryPositionEncoding3D, apply_rotary

__all__ = ["Act3DEncoder", "Act3DEncoderConfig", "RotaryCrossAttentionLayer"]


@dataclass
class Act3DEncoderConfig:
    """Widths and switches of :class:`Act3DEncoder`.

    Attributes:
        state_dim: proprioceptive state channels ``Ds`` (qpos 22, qvel 22, prev_target 22, eef_pose 7: 73).
        num_keypoints: hand keypoints ``K`` per frame (16: one per link; 5 for the fingertip+palm ablation).
        point_feature_dim: extra per-point channels after xyz (e.g. 2 for one-hot ``[is_object, is_hand]``).
        embed_dim: width of point features and keypoint tokens (attention width).
        num_heads: attention heads; ``embed_dim / num_heads`` channels per head, of which the largest
            multiple of 6 is rotated.
        scene_layers: stacked keypoint -> scene cross-attention layers.
        goal_layers: stacked current-keypoint -> goal-keypoint cross-attention layers.
        ffn_mult: hidden width of each attention layer's feed-forward block, as a multiple of ``embed_dim``.
        point_mlp_dims: hidden widths of the point-wise MLP (its output is ``embed_dim``).
        out_dim: point-cloud feature per observation step after projecting the ``K`` tokens (paper: 64).
        state_mlp_dims: state MLP widths (paper: [64, 64]); the last one is the state embedding size.
        min_wavelength: finest rotary wavelength in metres.
        max_wavelength: coarsest rotary wavelength in metres (keep above the workspace extent).
        zero_goal: replace the goal keypoints by zeros before encoding. This reproduces the DP3 baseline,
            which is the same network fed an all-zero goal, so both methods share one architecture and
            parameter count.
    """

    state_dim: int = 73
    num_keypoints: int = 16
    point_feature_dim: int = 0
    embed_dim: int = 60
    num_heads: int = 3
    scene_layers: int = 2
    goal_layers: int = 2
    ffn_mult: int = 2
    point_mlp_dims: tuple[int, ...] = (64, 64)
    out_dim: int = 64
    state_mlp_dims: tuple[int, ...] = (64, 64)
    min_wavelength: float = 0.02
    max_wavelength: float = 4.0
    zero_goal: bool = False

    @property
    def feature_dim(self) -> int:
        """Channels per observation step: point-cloud feature plus state embedding."""
        return self.out_dim + self.state_mlp_dims[-1]


def _mlp(in_dim: int, dims: tuple[int, ...], out_dim: int | None = None) -> nn.Sequential:
    """Linear -> LayerNorm -> ReLU per hidden width, then an optional plain output Linear."""
    layers: list[nn.Module] = []
    prev = in_dim
    for width in dims:
        layers += [nn.Linear(prev, width), nn.LayerNorm(width), nn.ReLU()]
        prev = width
    if out_dim is not None:
        layers.append(nn.Linear(prev, out_dim))
    return nn.Sequential(*layers)


class RotaryCrossAttentionLayer(nn.Module):
    """Pre-norm multi-head cross-attention (3-D rotary encoding on queries and keys) and a feed-forward block.

    Values are not rotated: position enters only through the attention weights, which is what makes them
    depend on relative offsets alone.
    """

    def __init__(self, dim: int, num_heads: int, ffn_dim: int) -> None:
        super().__init__()
        if dim % num_heads:
            raise ValueError(f"embed_dim {dim} is not divisible by num_heads {num_heads}")
        self.num_heads = num_heads
        self.norm_q = nn.LayerNorm(dim)
        self.norm_kv = nn.LayerNorm(dim)
        self.to_q = nn.Linear(dim, dim)
        self.to_kv = nn.Linear(dim, 2 * dim)
        self.proj = nn.Linear(dim, dim)
        self.norm_ffn = nn.LayerNorm(dim)
        self.ffn = nn.Sequential(nn.Linear(dim, ffn_dim), nn.GELU(), nn.Linear(ffn_dim, dim))

    def forward(
        self, x: Tensor, rot_x: tuple[Tensor, Tensor], memory: Tensor, rot_mem: tuple[Tensor, Tensor]
    ) -> Tensor:
        """Update query tokens from a memory set.

        Args:
            x: ``[M, Lq, D]`` query tokens.
            rot_x: rotary ``(cos, sin)`` of the query positions, each ``[M, Lq, P]``.
            memory: ``[M, Lk, D]`` key/value tokens.
            rot_mem: rotary ``(cos, sin)`` of the memory positions, each ``[M, Lk, P]``.

        Returns:
            ``[M, Lq, D]`` updated tokens.
        """
        M, Lq, D = x.shape
        H = self.num_heads
        q = self.to_q(self.norm_q(x)).unflatten(-1, (H, D // H)).transpose(1, 2)  # [M, H, Lq, hd]
        k, v = self.to_kv(self.norm_kv(memory)).unflatten(-1, (2, H, D // H)).permute(2, 0, 3, 1, 4)
        q = apply_rotary(q, rot_x[0].unsqueeze(1), rot_x[1].unsqueeze(1))
        k = apply_rotary(k, rot_mem[0].unsqueeze(1), rot_mem[1].unsqueeze(1))
        attended = functional.scaled_dot_product_attention(q, k, v)  # [M, H, Lq, hd]
        x = x + self.proj(attended.transpose(1, 2).reshape(M, Lq, D))
        return x + self.ffn(self.norm_ffn(x))


class Act3DEncoder(nn.Module):
    """Scene + current/goal hand keypoints + state -> global condition ``[B, To * feature_dim]``."""

    def __init__(self, config: Act3DEncoderConfig) -> None:
        super().__init__()
        self.config = config
        c = config
        D = c.embed_dim
        if D % c.num_heads:
            raise ValueError(f"embed_dim {D} is not divisible by num_heads {c.num_heads}")
        self.rotary = RotaryPositionEncoding3D(D // c.num_heads, c.min_wavelength, c.max_wavelength)
        self.point_mlp = nn.Sequential(_mlp(3 + c.point_feature_dim, c.point_mlp_dims, D), nn.LayerNorm(D))
        # One learned identity per keypoint: the tokens are projected by a flatten + Linear afterwards, so
        # which finger link a token stands for must be recoverable from its content.
        self.current_id = nn.Parameter(torch.randn(c.num_keypoints, D) * 0.02)
        self.goal_id = nn.Parameter(torch.randn(c.num_keypoints, D) * 0.02)
        # Token content from [own position, goal - current]: the displacement is what the policy acts on.
        self.current_mlp = _mlp(6, (D,), D)
        self.goal_mlp = _mlp(6, (D,), D)
        ffn = c.ffn_mult * D
        self.scene_attention = nn.ModuleList(
            RotaryCrossAttentionLayer(D, c.num_heads, ffn) for _ in range(c.scene_layers)
        )
        self.goal_attention = nn.ModuleList(
            RotaryCrossAttentionLayer(D, c.num_heads, ffn) for _ in range(c.goal_layers)
        )
        # Projection of the K tokens to a fixed size: keeps the FiLM condition (and the UNet's conditioning
        # layers) independent of K.
        self.token_proj = nn.Sequential(nn.Linear(c.num_keypoints * D, c.out_dim), nn.LayerNorm(c.out_dim))
        self.state_mlp = _mlp(c.state_dim, c.state_mlp_dims[:-1], c.state_mlp_dims[-1])

    @property
    def feature_dim(self) -> int:
        """Channels per observation step (``out_dim + state_mlp_dims[-1]``)."""
        return self.config.feature_dim

    def forward(
        self,
        pointcloud: Tensor,
        hand_kp: Tensor,
        goal_hand_kp: Tensor,
        state: Tensor,
        point_features: Tensor | None = None,
    ) -> Tensor:
        """Encode ``To`` observation steps into one condition vector.

        Args:
            pointcloud: ``[B, To, N, 3]`` scene points in metres (world frame).
            hand_kp: ``[B, To, K, 3]`` current hand keypoints.
            goal_hand_kp: ``[B, K, 3]`` sub-goal keypoints (shared by all steps) or ``[B, To, K, 3]``. Ignored
                (replaced by zeros) when ``config.zero_goal`` is set.
            state: ``[B, To, Ds]`` proprioceptive state.
            point_features: optional ``[B, To, N, F]`` per-point channels, ``F = config.point_feature_dim``.

        Returns:
            ``[B, To * feature_dim]``, step-major (step 0's features first).
        """
        c = self.config
        if pointcloud.dim() != 4 or pointcloud.shape[-1] != 3:
            raise ValueError(f"pointcloud must be [B, To, N, 3], got {tuple(pointcloud.shape)}")
        B, To, N, _ = pointcloud.shape
        K = c.num_keypoints
        if hand_kp.shape != (B, To, K, 3):
            raise ValueError(f"hand_kp must be {(B, To, K, 3)}, got {tuple(hand_kp.shape)}")
        if goal_hand_kp.shape == (B, K, 3):
            goal_hand_kp = goal_hand_kp.unsqueeze(1).expand(B, To, K, 3)
        if goal_hand_kp.shape != (B, To, K, 3):
            raise ValueError(
                f"goal_hand_kp must be {(B, K, 3)} or {(B, To, K, 3)}, got {tuple(goal_hand_kp.shape)}"
            )
        if state.shape != (B, To, c.state_dim):
            raise ValueError(f"state must be {(B, To, c.state_dim)}, got {tuple(state.shape)}")
        if c.zero_goal:
            goal_hand_kp = torch.zeros_like(goal_hand_kp)

        scene_xyz = pointcloud.reshape(B * To, N, 3)
        point_in = scene_xyz
        if c.point_feature_dim:
            if point_features is None or point_features.shape != (B, To, N, c.point_feature_dim):
                got = None if point_features is None else tuple(point_features.shape)
                raise ValueError(f"point_features must be {(B, To, N, c.point_feature_dim)}, got {got}")
            point_in = torch.cat((scene_xyz, point_features.reshape(B * To, N, -1)), dim=-1)
        scene = self.point_mlp(point_in)  # [M, N, D], M = B * To

        cur_xyz = hand_kp.reshape(B * To, K, 3)
        goal_xyz = goal_hand_kp.reshape(B * To, K, 3)
        delta = goal_xyz - cur_xyz
        tokens = self.current_id + self.current_mlp(torch.cat((cur_xyz, delta), dim=-1))  # [M, K, D]
        goal_tokens = self.goal_id + self.goal_mlp(torch.cat((goal_xyz, delta), dim=-1))

        # Angles are computed once per position set and shared by every layer and head.
        rot_scene, rot_cur, rot_goal = self.rotary(scene_xyz), self.rotary(cur_xyz), self.rotary(goal_xyz)
        for layer in self.scene_attention:
            tokens = layer(tokens, rot_cur, scene, rot_scene)
        for layer in self.goal_attention:
            tokens = layer(tokens, rot_cur, goal_tokens, rot_goal)

        point_feature = self.token_proj(tokens.flatten(1))  # [M, out_dim]
        state_feature = self.state_mlp(state.reshape(B * To, -1))
        return torch.cat((point_feature, state_feature), dim=-1).reshape(B, To * self.feature_dim)
