"""The grasp optimiser's energy: per-candidate terms and their weighted sum (:func:`evaluate`).

Energy per candidate (lengths in metres; weights in :class:`EnergyWeights`):

- distance: for every contact link of the template, |gap| between the link's nearest proxy and the surface;
- penetration: how deep every proxy sinks into the object, summed;
- self-penetration: thumb against each finger, neighbouring fingers, thumb end against the palm;
- force closure: the contact wrenches of unit pushes along the inward surface normals (force, and torque
  about the object centre over half the object size); the energy is the smallest norm of their weighted sum
  over weights on the simplex, each contact keeping a share. It is zero when the pushes can balance, the
  idea of DexGraspNet's E_fc without its equal weights (which no wrap with eight finger contacts meets);
- facing: a contact should touch with the side the template names (pads, not knuckles): how far the cosine
  between that side's outward normal and the inward surface normal falls below ``facing_cos``;
- joint limits (a penalty while optimising; the result is clipped) and a pull toward the template posture,
  which keeps the grasp type recognisable.

Object distances and normals are :mod:`~dexcraft_pb.pretrain.sdf`'s torch ones (``torch_sdf``, ``sdf_normals``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from dexcraft_pb.pretrain.hand_model import ShadowHandModel
from dexcraft_pb.pretrain.objects import ProceduralObject
from dexcraft_pb.pretrain.sdf import TorchSDF, sdf_normals, torch_norm
from dexcraft_pb.pretrain.templates import GraspTemplate


@dataclass(frozen=True)
class EnergyWeights:
    """Weights of the energy terms (see the module docstring)."""

    distance: float = 100.0
    penetration: float = 300.0
    self_penetration: float = 100.0
    force_closure: float = 5.0
    facing: float = 1.0
    joint_limits: float = 100.0
    prior: float = 0.3


def rotation_from_6d(r6: torch.Tensor) -> torch.Tensor:
    """(B, 6) -> (B, 3, 3): the first two columns, orthonormalised (Gram-Schmidt), and their cross product."""
    a1, a2 = r6[:, :3], r6[:, 3:]
    b1 = a1 / torch_norm(a1)[:, None]
    b2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = b2 / torch_norm(b2)[:, None]
    return torch.stack([b1, b2, torch.cross(b1, b2, dim=-1)], -1)


@dataclass(frozen=True)
class EnergyProblem:
    """Per-template tensors the energy needs (built once per batch)."""

    contact_spheres: torch.Tensor  # (C, K) sphere indices, padded
    contact_mask: torch.Tensor  # (C, K) bool
    contact_link: torch.Tensor  # (C,) model link index
    facing: torch.Tensor  # (C, 3) link-frame outward normal of the touching side
    has_facing: torch.Tensor  # (C,) bool
    prior: torch.Tensor  # (18,) template posture
    fc_weight: float
    size: float  # half the object's extent: the torque arm scale


def energy_problem(hand: ShadowHandModel, template: GraspTemplate, obj: ProceduralObject) -> EnergyProblem:
    rows = [hand.link_spheres[c.link] for c in template.contacts]
    k = max(len(r) for r in rows)
    idx = torch.zeros(len(rows), k, dtype=torch.long)
    mask = torch.zeros(len(rows), k, dtype=torch.bool)
    for i, r in enumerate(rows):
        idx[i, : len(r)] = r
        idx[i, len(r):] = r[0]
        mask[i, : len(r)] = True
    facing = torch.tensor([c.direction or (0.0, 0.0, 0.0) for c in template.contacts], dtype=hand.dtype)
    return EnergyProblem(idx, mask, torch.tensor([hand.link_index[c.link] for c in template.contacts]), facing,
                    torch.tensor([c.direction is not None for c in template.contacts]),
                    hand.reduce(np.asarray(template.joints)), template.fc_weight, obj.scale / 2)


def _min_norm_weights(wrench: torch.Tensor, floor: float = 0.25, iterations: int = 20) -> torch.Tensor:
    """Contact weights w >= floor / C, summing to 1, that make the weighted wrench sum smallest: (B, C).

    The norm of that sum is zero exactly when the unit normal pushes can balance (the origin lies in the
    convex hull of the contact wrenches), which is the force-closure surrogate; the floor keeps every contact
    taking part. Solved by Frank-Wolfe on the simplex, without gradients: at the optimum the derivative of
    the minimum with respect to the wrenches is that of the weighted sum with the weights held fixed.
    """
    b, c, _ = wrench.shape
    base = floor / c
    free = 1.0 - floor
    u = torch.full((b, c), 1.0 / c, dtype=wrench.dtype)  # the free part's weights, on the simplex
    for k in range(iterations):
        w = base + free * u
        residual = (w[..., None] * wrench).sum(1)  # (B, 6)
        grad = torch.einsum("bcd,bd->bc", wrench, residual)
        vertex = torch.nn.functional.one_hot(grad.argmin(-1), c).to(wrench.dtype)
        u = u + (2.0 / (k + 2.0)) * (vertex - u)
    return base + free * u


@dataclass
class Evaluation:
    terms: dict[str, torch.Tensor]  # (B,) each, unweighted
    total: torch.Tensor  # (B,)
    contact_gap: torch.Tensor  # (B, C) signed gap of each contact link
    max_penetration: torch.Tensor  # (B,)


def evaluate(hand: ShadowHandModel, sdf: TorchSDF, problem: EnergyProblem, weights: EnergyWeights,
              facing_cos: float, pos: torch.Tensor, rot: torch.Tensor, qr: torch.Tensor) -> Evaluation:
    link_rot, link_pos = hand.link_frames(pos, rot, hand.full(qr))
    centres = hand.spheres(link_rot, link_pos)  # (B, S, 3)
    gap = sdf(centres) - hand.sphere_radius  # (B, S): > 0 outside
    penetration = torch.relu(-gap)

    # Contacts: each contact link's nearest sphere.
    cg = gap[:, problem.contact_spheres].masked_fill(~problem.contact_mask, float("inf"))  # (B, C, K)
    contact_gap, arg = cg.min(-1)
    sphere = problem.contact_spheres[torch.arange(len(problem.contact_spheres))[None, :], arg]  # (B, C)
    c = centres.gather(1, sphere[..., None].expand(-1, -1, 3))  # (B, C, 3)
    normal = sdf_normals(sdf, c)  # outward, (B, C, 3)
    point = c - hand.sphere_radius[sphere][..., None] * normal
    push = -normal  # unit contact forces on the object, inward

    wrench = torch.cat([push, torch.cross(point, push, dim=-1) / problem.size], -1)  # (B, C, 6)
    weights_fc = _min_norm_weights(wrench.detach())
    closure = torch_norm((weights_fc[..., None] * wrench).sum(1))
    side = torch.einsum("bcij,cj->bci", link_rot[:, problem.contact_link], problem.facing)
    cos = (side * push).sum(-1)
    facing = (torch.relu(facing_cos - cos) * problem.has_facing).sum(-1)

    limits = torch.relu(qr - hand.upper) + torch.relu(hand.lower - qr)

    terms = {
        "distance": contact_gap.abs().sum(-1),
        "penetration": penetration.sum(-1),
        "self_penetration": hand.self_penetration(centres),
        "force_closure": closure,
        "facing": facing,
        "joint_limits": limits.sum(-1),
        "prior": ((qr - problem.prior) ** 2).sum(-1),
    }
    w = {
        "distance": weights.distance, "penetration": weights.penetration,
        "self_penetration": weights.self_penetration, "force_closure": weights.force_closure * problem.fc_weight,
        "facing": weights.facing, "joint_limits": weights.joint_limits, "prior": weights.prior,
    }
    total = sum(w[k] * v for k, v in terms.items())
    return Evaluation(terms, total, contact_gap, penetration.max(-1).values)

