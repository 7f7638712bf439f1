"""Tensor-only nn.Modules (no TensorDict, no env knowledge): point backbones, heads, encoders."""

from learning.modules.dense_gmm import (
    DenseGMMHead,
    DenseGMMNet,
    gmm_nll,
    keypoint_sq_dist,
    mixture_log_weights,
    mode_subgoal,
    sample_subgoal,
)
from learning.modules.pointnet2 import (
    FeaturePropagation,
    PointNet2Config,
    PointNet2MSG,
    SetAbstractionMSG,
    SharedMLP,
    ball_query,
    ball_query_from_sq_distances,
    farthest_point_sample,
    index_points,
    three_nn_interpolate,
)

__all__ = [
    "DenseGMMHead",
    "DenseGMMNet",
    "FeaturePropagation",
    "PointNet2Config",
    "PointNet2MSG",
    "SetAbstractionMSG",
    "SharedMLP",
    "ball_query",
    "ball_query_from_sq_distances",
    "farthest_point_sample",
    "gmm_nll",
    "index_points",
    "keypoint_sq_dist",
    "mixture_log_weights",
    "mode_subgoal",
    "sample_subgoal",
    "three_nn_interpolate",
]
