"""PointNet++ MSG segmentation backbone in plain torch (no custom CUDA/C++ ops).

Layout: every tensor is channels-last, ``xyz`` is ``B,N,3`` (metres) and point features are ``B,N,C``.
Shared MLPs are ``Linear -> BatchNorm1d -> ReLU`` applied to the flattened rows, which is the same maths as
the usual 1x1 convolutions but lets the CPU run one large matrix product per layer.

Neighbour search is vectorised over the batch and over all centroids. Farthest point sampling is inherently
sequential (each pick depends on the previous one), so it keeps one Python loop over the *iterations*; every
iteration is a handful of batched tensor ops over all points, and the distances it computes are reused by the
ball query of the same layer instead of being recomputed.

The paper's high level uses this network with 1024 scene points + 16 hand keypoints, each carrying a one-hot
type label (`PointNet2Config.in_features` = 2), and a dense per-point GMM head (see `dense_gmm`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor, nn

__all__ = [
    "FeaturePropagation",
    "PointNet2Config",
    "PointNet2MSG",
    "SetAbstractionMSG",
    "SharedMLP",
    "ball_query",
    "ball_query_from_sq_distances",
    "farthest_point_sample",
    "index_points",
    "three_nn_interpolate",
]


# ----------------------------------------------------------------------------------------------------
# Point operations
# ----------------------------------------------------------------------------------------------------
def index_points(x: Tensor, idx: Tensor) -> Tensor:
    """Gather rows of ``x`` (``B,N,C``) with per-batch indices ``idx`` (``B,*S``) -> ``B,*S,C``.

    Implemented as one ``index_select`` on the flattened ``(B*N, C)`` matrix: cheaper on CPU than ``gather``
    with an index expanded over the channel dimension.
    """
    B, N, C = x.shape
    offsets = torch.arange(B, device=idx.device).view(B, *([1] * (idx.dim() - 1))) * N
    flat = (idx + offsets).reshape(-1)
    return x.reshape(B * N, C).index_select(0, flat).view(*idx.shape, C)


@torch.no_grad()
def _fps_with_sq_distances(xyz: Tensor, num_samples: int, start_index: int = 0) -> tuple[Tensor, Tensor]:
    """Farthest point sampling that also returns the squared centroid-to-point distances.

    Args:
        xyz: ``B,N,3`` points.
        num_samples: S, number of centroids (``1 <= S <= N``).
        start_index: index of the first centroid in every cloud (deterministic start).

    Returns:
        ``(idx, sq_dist)``: ``idx`` is ``B,S`` int64, ``sq_dist`` is ``B,S,N``, squared distance from each
        chosen centroid to every point (the ball query of the same layer reuses it instead of recomputing).
    """
    B, N, _ = xyz.shape
    if not 0 < num_samples <= N:
        raise ValueError(f"num_samples must be in [1, {N}], got {num_samples}")
    if not 0 <= start_index < N:
        raise ValueError(f"start_index must be in [0, {N}), got {start_index}")
    device = xyz.device
    flat = xyz.reshape(B * N, 3)
    offsets = torch.arange(B, device=device) * N
    # Planar B,3,N layout: the per-iteration distance is then an elementwise op plus a sum over a middle
    # axis of size 3, about 5x faster than a norm over a trailing axis of size 3 (measured at B=16).
    planar = xyz.transpose(1, 2).contiguous()
    # S-major so that each iteration writes one contiguous B,N block.
    sq_dist = torch.empty(num_samples, B, N, dtype=xyz.dtype, device=device)
    min_dist = torch.full((B, N), float("inf"), dtype=xyz.dtype, device=device)
    current = torch.full((B,), start_index, dtype=torch.long, device=device)
    picks = []
    # The one Python loop of the module: S sequential picks, each six batched ops over all points
    # (N=1040, one laptop core: ~18 us per iteration at B=1, ~70 us at B=16; 1024 picks take ~18 ms).
    for i in range(num_samples):
        picks.append(current)
        centre = flat.index_select(0, current + offsets).unsqueeze(2)  # B,3,1
        torch.sum((planar - centre).square_(), dim=1, out=sq_dist[i])
        torch.minimum(min_dist, sq_dist[i], out=min_dist)
        current = min_dist.argmax(dim=-1)
    return torch.stack(picks, dim=1), sq_dist.transpose(0, 1)


def farthest_point_sample(xyz: Tensor, num_samples: int, start_index: int = 0) -> Tensor:
    """Batched farthest point sampling.

    Starts from ``start_index`` in every cloud (deterministic), then repeatedly takes the point farthest from
    the already chosen set. Loops over the ``num_samples`` iterations (inherently sequential); each iteration
    is vectorised over batch and points.

    Args:
        xyz: ``B,N,3`` points.
        num_samples: S, number of points to pick, ``1 <= S <= N``.
        start_index: first pick in every cloud.

    Returns:
        ``B,S`` int64 indices into N, distinct within each cloud as long as it has S distinct points.
    """
    return _fps_with_sq_distances(xyz, num_samples, start_index)[0]


@torch.no_grad()
def ball_query_from_sq_distances(sq_dist: Tensor, radius: float, k: int) -> Tensor:
    """Ball query on precomputed squared centroid-to-point distances.

    Takes, for each centroid, the first ``k`` points (in index order, as the original PointNet++ op does)
    with ``distance <= radius``. Balls with fewer than ``k`` members are padded by repeating their first
    member; an empty ball (only possible if the centroid is not one of the points) falls back to the nearest
    point, so every index is valid. Vectorised as one ``topk`` over int32 keys (the index inside the ball, N
    outside), which measured faster than sort, cumsum + scatter, or int64 keys.

    "First in index order" makes the input order matter when a ball holds more than k points. FPS output
    (the input of every layer after the first) is spread out by construction; give the first layer a cloud
    that is not in raster order (FPS-downsampled or shuffled).

    Args:
        sq_dist: ``B,S,N`` squared distances (m^2).
        radius: ball radius (metres).
        k: neighbours per ball; clamped to N.

    Returns:
        ``B,S,k`` int64 indices into N.
    """
    N = sq_dist.shape[-1]
    k = min(k, N)
    arange = torch.arange(N, dtype=torch.int32, device=sq_dist.device)
    outside = torch.tensor(N, dtype=torch.int32, device=sq_dist.device)
    key = torch.where(sq_dist <= radius * radius, arange, outside)
    idx = key.topk(k, dim=-1, largest=False, sorted=True).values  # B,S,k int32, in-ball indices first
    first = idx[..., :1]
    empty = first == N
    if empty.any():  # only when a centroid is not one of the points: skip the argmin pass otherwise
        first = torch.where(empty, sq_dist.argmin(dim=-1, keepdim=True).to(torch.int32), first)
    return torch.where(idx == N, first, idx).long()


@torch.no_grad()
def _sq_cdist(a: Tensor, b: Tensor) -> Tensor:
    """Squared distances ``B,n,m`` between ``a`` ``B,n,3`` and ``b`` ``B,m,3`` (clamped at 0)."""
    return torch.cdist(a, b).square_()


def ball_query(xyz: Tensor, centroids: Tensor, radius: float, k: int) -> Tensor:
    """Indices of up to ``k`` points of ``xyz`` (``B,N,3``) within ``radius`` of each centroid (``B,S,3``).

    Returns ``B,S,k`` int64; see `ball_query_from_sq_distances` for the selection and padding rule.
    """
    return ball_query_from_sq_distances(_sq_cdist(centroids, xyz), radius, k)


def three_nn_interpolate(xyz_dst: Tensor, xyz_src: Tensor, feat_src: Tensor, eps: float = 1e-8) -> Tensor:
    """Inverse-distance interpolation from the 3 nearest source points (PointNet++ feature propagation).

    Weights are ``1 / d^2`` (p = 2 as in the PointNet++ paper), normalised to sum to one; with fewer than 3
    source points all of them are used. The weighted sum is one sparse (3 non-zeros per row) by dense matrix
    product over the flattened batch: 3-4x faster forward + backward than gathering ``B,n,3,C`` copies.

    Args:
        xyz_dst: ``B,n,3`` points to interpolate at.
        xyz_src: ``B,m,3`` points that carry features.
        feat_src: ``B,m,C`` features of the source points.

    Returns:
        ``B,n,C`` interpolated features (differentiable in ``feat_src``; positions are treated as constants).
    """
    B, n, _ = xyz_dst.shape
    m, C = feat_src.shape[1], feat_src.shape[2]
    with torch.no_grad():
        d2, idx = _sq_cdist(xyz_dst, xyz_src).topk(min(3, m), dim=-1, largest=False)  # B,n,k
        w = 1.0 / (d2 + eps)
        w = w / w.sum(dim=-1, keepdim=True)
        k = idx.shape[-1]
        rows = torch.arange(B * n, device=idx.device).repeat_interleave(k)
        cols = (idx + torch.arange(B, device=idx.device).view(B, 1, 1) * m).reshape(-1)
        weights = torch.sparse_coo_tensor(
            torch.stack([rows, cols]),
            w.reshape(-1).to(feat_src.dtype),
            (B * n, B * m),
            check_invariants=False,
        )
    return torch.sparse.mm(weights, feat_src.reshape(B * m, C)).view(B, n, C)


# ----------------------------------------------------------------------------------------------------
# Layers
# ----------------------------------------------------------------------------------------------------
class SharedMLP(nn.Module):
    """Point-wise MLP on the last dimension: ``(Linear -> BatchNorm1d -> ReLU)`` per layer.

    Input ``*,C_in`` -> output ``*,dims[-1]``; batch-norm statistics are taken over all leading dimensions
    (points, neighbours and batch), like a 1x1 convolution followed by BatchNorm2d. Linear layers have no bias
    because the following batch norm would cancel it.
    """

    def __init__(self, in_dim: int, dims: Sequence[int]) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        for d in dims:
            layers += [nn.Linear(in_dim, d, bias=False), nn.BatchNorm1d(d), nn.ReLU(inplace=True)]
            in_dim = d
        self.layers = nn.Sequential(*layers)
        self.out_dim = in_dim

    def forward(self, x: Tensor) -> Tensor:
        shape = x.shape[:-1]
        return self.layers(x.reshape(-1, x.shape[-1])).view(*shape, self.out_dim)


class _ScaleBranch(nn.Module):
    """One radius of an MSG set-abstraction layer: group, shared MLP, max-pool over the neighbours.

    The first linear layer acts on ``[f_j, (x_j - c) / s]`` (neighbour features and the neighbour offset from
    the centroid, scaled by ``s``). Because it is linear, it is applied to the N input points *before*
    grouping, ``W [f_j, x_j/s] - W_xyz c/s``, rather than to the ``S*k`` grouped copies: identical output,
    and the largest matrix product of the layer shrinks by a factor ``S*k/N`` (4-32x in the presets).
    """

    def __init__(
        self,
        in_features: int,
        radius: float,
        k: int,
        dims: Sequence[int],
        offset_scale: float,
    ) -> None:
        super().__init__()
        if len(dims) == 0:
            raise ValueError("each MSG scale needs at least one MLP layer")
        self.radius, self.k, self.offset_scale = float(radius), int(k), float(offset_scale)
        self.in_features = in_features
        self.first = nn.Linear(in_features + 3, dims[0], bias=False)
        self.first_norm = nn.BatchNorm1d(dims[0])
        self.rest = SharedMLP(dims[0], dims[1:])
        self.out_dim = dims[-1]

    def forward(self, xyz: Tensor, feats: Tensor | None, centroids: Tensor, sq_dist: Tensor) -> Tensor:
        """``xyz`` ``B,N,3``, ``feats`` ``B,N,C`` | None, ``centroids`` ``B,S,3``, ``sq_dist`` ``B,S,N``.

        Returns ``B,S,D`` pooled features.
        """
        idx = ball_query_from_sq_distances(sq_dist, self.radius, self.k)  # B,S,k
        w_xyz = self.first.weight[:, self.in_features :]  # H,3
        per_point = (xyz / self.offset_scale) @ w_xyz.T
        if feats is not None:
            per_point = per_point + feats @ self.first.weight[:, : self.in_features].T
        per_centroid = (centroids / self.offset_scale) @ w_xyz.T  # B,S,H
        h = index_points(per_point, idx) - per_centroid.unsqueeze(2)  # B,S,k,H
        B, S, k, H = h.shape
        h = torch.relu(self.first_norm(h.reshape(-1, H))).view(B, S, k, H)
        # max() rather than amax(): its backward scatters through the argmax indices instead of comparing the
        # whole B,S,k,H tensor against the maximum (2.5x cheaper forward + backward, measured).
        return self.rest(h).max(dim=2).values


class SetAbstractionMSG(nn.Module):
    """Multi-scale-grouping set abstraction: FPS centroids, one ball-query branch per radius, concat.

    Input ``xyz`` ``B,N,3`` and ``feats`` ``B,N,C`` (or None) -> ``(new_xyz B,S,3, new_feats B,S,sum(D_r))``.
    If the cloud has fewer than ``num_centroids`` points, all N points become centroids (S = N).
    """

    def __init__(
        self,
        in_features: int,
        num_centroids: int,
        radii: Sequence[float],
        neighbours: Sequence[int],
        mlps: Sequence[Sequence[int]],
        normalize_offsets: bool,
    ) -> None:
        super().__init__()
        if not len(radii) == len(neighbours) == len(mlps):
            raise ValueError("radii, neighbours and mlps need one entry per scale")
        self.num_centroids = int(num_centroids)
        self.branches = nn.ModuleList(
            _ScaleBranch(in_features, r, k, dims, offset_scale=r if normalize_offsets else 1.0)
            for r, k, dims in zip(radii, neighbours, mlps, strict=True)
        )
        self.out_dim = sum(b.out_dim for b in self.branches)

    def forward(self, xyz: Tensor, feats: Tensor | None) -> tuple[Tensor, Tensor]:
        S = min(self.num_centroids, xyz.shape[1])
        idx, sq_dist = _fps_with_sq_distances(xyz, S)
        centroids = index_points(xyz, idx)
        out = [branch(xyz, feats, centroids, sq_dist) for branch in self.branches]
        return centroids, torch.cat(out, dim=-1)


class FeaturePropagation(nn.Module):
    """Upsample features from a coarse level to a finer one (3-NN interpolation), concat skip, shared MLP.

    ``xyz_dst`` ``B,n,3``, ``xyz_src`` ``B,m,3``, ``feats_dst`` ``B,n,C1`` (skip, or None), ``feats_src``
    ``B,m,C2`` -> ``B,n,dims[-1]``.
    """

    def __init__(self, in_dim: int, dims: Sequence[int]) -> None:
        super().__init__()
        self.mlp = SharedMLP(in_dim, dims)
        self.out_dim = self.mlp.out_dim

    def forward(
        self,
        xyz_dst: Tensor,
        xyz_src: Tensor,
        feats_dst: Tensor | None,
        feats_src: Tensor,
    ) -> Tensor:
        h = three_nn_interpolate(xyz_dst, xyz_src, feats_src)
        if feats_dst is not None:
            h = torch.cat([feats_dst, h], dim=-1)
        return self.mlp(h)


# ----------------------------------------------------------------------------------------------------
# Config and network
# ----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PointNet2Config:
    """Architecture of `PointNet2MSG` (all tuples, so a config is hashable and safe to share).

    Attributes:
        centroids: FPS centroids per set-abstraction (SA) layer, e.g. ``(1024, 512, ...)``.
        radii: per SA layer, one ball radius (metres) per MSG scale.
        neighbours: per SA layer, neighbours per scale.
        sa_mlps: per SA layer, per scale, the shared-MLP widths; a scale's output width is its last entry.
        fp_dims: shared-MLP widths of the feature-propagation (FP) layers, one entry per SA layer, ordered
            from the coarsest level back to the input points (the last entry produces per-point features).
        head_dims: hidden ``Linear + BN + ReLU`` widths applied per point after the last FP layer (the
            paper's ``Conv1D(128, 128) + BN + ReLU``); the task head (e.g. `DenseGMMHead`) maps the last width
            to its outputs (the paper's final ``Conv1D(128, C)``).
        in_features: per-point input features besides xyz (2: one-hot [scene, hand]).
        normalize_offsets: divide neighbour offsets by the ball radius before the first MLP layer, so each
            scale sees offsets in [-1, 1]; the PointNet++/ArticuBot originals feed raw metres (False).
        skip_input_features: concatenate the raw input features into the last FP layer (as PointNet++ does
            for part segmentation), so every point's own label reaches the head even when it is not a
            centroid.
    """

    centroids: tuple[int, ...]
    radii: tuple[tuple[float, ...], ...]
    neighbours: tuple[tuple[int, ...], ...]
    sa_mlps: tuple[tuple[tuple[int, ...], ...], ...]
    fp_dims: tuple[tuple[int, ...], ...]
    head_dims: tuple[int, ...] = (128,)
    in_features: int = 2
    normalize_offsets: bool = False
    skip_input_features: bool = True

    def __post_init__(self) -> None:
        n = len(self.centroids)
        if not n == len(self.radii) == len(self.neighbours) == len(self.sa_mlps) == len(self.fp_dims):
            raise ValueError("centroids, radii, neighbours, sa_mlps and fp_dims need one entry per SA layer")
        if any(len(d) == 0 for d in self.fp_dims):
            raise ValueError("every FP layer needs at least one width")

    @property
    def out_dim(self) -> int:
        """Width of the per-point features the backbone returns."""
        return self.head_dims[-1] if self.head_dims else self.fp_dims[-1][-1]

    @classmethod
    def paper(cls, in_features: int = 2) -> PointNet2Config:
        """The paper's high-level backbone (Table "High-level policy hyperparameters").

        6 MSG SA layers with 1024, 512, 256, 128, 64, 16 centroids; radii doubling from [0.025, 0.05] to
        [0.8, 1.6]; [16, 32] neighbours; SA output widths 32/64, 128/128, 256/256, 512/512, 512/512,
        512/512 (three-layer MLPs per scale; the intermediate widths are those of ArticuBot's
        `PointNet2_super`); FP output widths 512, 512, 256, 256, 128, 128; head Conv1D(128, 128) + BN + ReLU
        (+ the task head's Conv1D(128, C)). The input labels also skip into the last FP layer (see
        `skip_input_features`; +256 weights).

        8.33 M parameters with the 16-keypoint GMM head. Measured on a 2-core laptop CPU, 1 thread, 1024 + 16
        points: 230-375 ms per forward at batch 1 and 0.9 training samples/s (batch 8 and 16): about 6 hours
        per pass over 20k samples, so it is not trainable on a laptop; use `laptop()` there.
        """
        return cls(
            centroids=(1024, 512, 256, 128, 64, 16),
            radii=((0.025, 0.05), (0.05, 0.1), (0.1, 0.2), (0.2, 0.4), (0.4, 0.8), (0.8, 1.6)),
            neighbours=((16, 32),) * 6,
            sa_mlps=(
                ((16, 16, 32), (32, 32, 64)),
                ((64, 64, 128), (64, 96, 128)),
                ((128, 196, 256), (128, 196, 256)),
                ((256, 256, 512), (256, 384, 512)),
                ((512, 512, 512), (512, 512, 512)),
                ((512, 512, 512), (512, 512, 512)),
            ),
            fp_dims=((512, 512), (512, 512), (256, 256), (256, 256), (256, 128), (128, 128, 128)),
            head_dims=(128,),
            in_features=in_features,
        )

    @classmethod
    def laptop(cls, in_features: int = 2) -> PointNet2Config:
        """The paper's architecture scaled down for laptop CPUs, chosen by measurement.

        3 MSG SA layers (of the paper's 6) with 256, 64, 16 centroids: the centroid count drops 4x per layer
        and the radii grow 4x, the paper's radius-per-centroid-density ratio, so the last layer still sees the
        whole scene (0.8 m). Same [16, 32] neighbours as the paper, SA widths 32/32, 64/64, 128/128, FP
        128, 128, 64 and a 64-wide head; neighbour offsets are divided by the radius (`normalize_offsets`).
        176 k parameters with the 16-keypoint GMM head.

        Candidates timed by ``learning.bench.bench_high_level`` on a 2-core laptop CPU (torch 2.13), 1 thread, 1024
        scene points + 16 hand keypoints, one-hot labels; best of 3 interleaved rounds (another job shared the
        machine, medians ran up to 2x slower); training = forward, 5-sigma GMM loss, backward, AdamW step:

        =====================================================  ======  ============  ================
        candidate (SA centroids; neighbours; widths)           params  ms, batch 1   train samples/s
                                                                                      batch 16 / 32
        =====================================================  ======  ============  ================
        128, 32, 8; [16, 32]; as laptop                         176 k   11           78 / 80
        **256, 64, 16; [16, 32]; laptop (chosen)**              176 k   17           48 / 46
        256, 64, 16; [8, 16]; as laptop                         176 k   16           64 / 62
        256, 64, 16, 4; [16, 32]; 4 layers, 32-128 wide         284 k   18           48 / 44
        256, 128, 64, 16; [16, 32]; 4 layers (2x per layer)     284 k   24           32 / 30
        256, 64, 16; [16, 32]; 64-256 wide                      593 k   36           17 / 16
        512, 128, 32; [16, 32]; as laptop                       176 k   32           25 / 20
        paper (6 layers, 1024 ... 16; [16, 32]; to 512 wide)    8.3 M   230-375      0.9 (batch 8, 16)
        =====================================================  ======  ============  ================

        Why this one: it keeps the paper's neighbour counts and a 256-centroid first layer (about 2 cm
        spacing on a tool-sized object), stays inside a 30 ms budget with room for the +-30% load spread
        (leaving the rest of a ~50 ms policy call to the low level), and trains at ~45 samples/s, about
        2 hours for 16 passes over 20k samples. The 128-centroid row is the faster fallback. The grouped
        shared MLPs (S x k rows per scale) and the ball-query ``topk`` dominate a training step; the FPS loop
        (one iteration per centroid) dominates batch-1 latency.
        """
        return cls(
            centroids=(256, 64, 16),
            radii=((0.025, 0.05), (0.1, 0.2), (0.4, 0.8)),
            neighbours=((16, 32),) * 3,
            sa_mlps=(
                ((16, 32), (16, 32)),
                ((64, 64), (64, 64)),
                ((128, 128), (128, 128)),
            ),
            fp_dims=((128,), (128,), (64,)),
            head_dims=(64,),
            in_features=in_features,
            normalize_offsets=True,
        )


class PointNet2MSG(nn.Module):
    """PointNet++ MSG segmentation backbone: per-point features for every input point.

    ``forward(xyz B,N,3, features B,N,F) -> B,N,config.out_dim``. Point order is preserved, so output row i
    belongs to input point i (the dense GMM head anchors a mixture component on each input point).
    """

    def __init__(self, config: PointNet2Config) -> None:
        super().__init__()
        self.config = config
        sa_layers = []
        in_dim = config.in_features
        level_dims = [config.in_features]  # feature width at each level, level 0 = input points
        layer_specs = zip(config.centroids, config.radii, config.neighbours, config.sa_mlps, strict=True)
        for s, radii, ks, mlps in layer_specs:
            layer = SetAbstractionMSG(in_dim, s, radii, ks, mlps, config.normalize_offsets)
            sa_layers.append(layer)
            in_dim = layer.out_dim
            level_dims.append(in_dim)
        self.sa_layers = nn.ModuleList(sa_layers)

        fp_layers = []
        coarse_dim = level_dims[-1]
        num_levels = len(config.centroids)
        for j, dims in enumerate(config.fp_dims):
            fine_level = num_levels - 1 - j  # FP j upsamples level (fine_level + 1) onto fine_level
            skip = level_dims[fine_level] if (fine_level > 0 or config.skip_input_features) else 0
            layer = FeaturePropagation(coarse_dim + skip, dims)
            fp_layers.append(layer)
            coarse_dim = layer.out_dim
        self.fp_layers = nn.ModuleList(fp_layers)
        self.head = SharedMLP(coarse_dim, config.head_dims)
        self.out_dim = self.head.out_dim

    def forward(self, xyz: Tensor, features: Tensor | None = None) -> Tensor:
        """``xyz`` ``B,N,3`` (metres), ``features`` ``B,N,F`` (one-hot labels) -> ``B,N,out_dim``."""
        if xyz.dim() != 3 or xyz.shape[-1] != 3:
            raise ValueError(f"xyz must be B,N,3, got {tuple(xyz.shape)}")
        F_in = self.config.in_features
        got = None if features is None else tuple(features.shape)
        if (features is None) != (F_in == 0) or (got is not None and got != (*xyz.shape[:-1], F_in)):
            raise ValueError(f"features must be B,N,{F_in} for xyz {tuple(xyz.shape)}, got {got}")
        xyzs, feats = [xyz], [features]
        for layer in self.sa_layers:
            new_xyz, new_feats = layer(xyzs[-1], feats[-1])
            xyzs.append(new_xyz)
            feats.append(new_feats)
        h = feats[-1]
        num_levels = len(self.sa_layers)
        for j, layer in enumerate(self.fp_layers):
            fine = num_levels - 1 - j
            skip = feats[fine] if (fine > 0 or self.config.skip_input_features) else None
            h = layer(xyzs[fine], xyzs[fine + 1], skip, h)
        return self.head(h)
