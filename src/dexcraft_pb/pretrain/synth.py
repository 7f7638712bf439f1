"""The built-in grasp synthesizer: static Shadow-hand grasps of procedural objects, fully offline.

For one object and one grasp type (a :mod:`~dexcraft_pb.pretrain.templates` template) a batch of candidates is
initialised around the object and optimised together with Adam; the good ones become
:class:`~dexcraft_pb.pretrain.grasp_record.GraspRecord` s with pre-grasp, grasp and squeeze poses, as a Dexonomy
file would give them.

Variables per candidate: the hand-root position, its rotation (6-D representation: two matrix columns,
orthonormalised) and the 18 joint variables of :class:`~dexcraft_pb.pretrain.hand_model.ShadowHandModel`. The
energy they minimise is :mod:`~dexcraft_pb.pretrain.energy`'s; object distances come from
:func:`~dexcraft_pb.pretrain.sdf.torch_sdf` (exact for every kind with an analytic distance, the hull's face
planes for ``convex_hull``, a sampled-surface nearest-point distance for anything else).

Keyframes: the squeeze drives the joints of every touching finger further along the direction that pushes
its contacts into the object (the joint-space gradient of the contact gaps, i.e. the contact normals through
the finger Jacobian), the largest joint of each finger by ``SynthConfig.squeeze`` (0.15 rad), clipped to the
limits. The pre-grasp is ``n_pregrasp`` rows, farthest first: the hand open toward the template's open posture
and backed off against the approach, further where a row would touch the object (:func:`_pregrasp`).

Speed, one core (``torch.set_num_threads(1)``, process CPU time on a shared 2-core VM): a batch of 48 candidates
x 300 Adam steps takes 3.0-4.5 s (about 11 ms per step); 11-48 of the 48 are accepted depending on type and
object (the tightest wraps of a box fewest), i.e. 3-16 grasps/s, about 12 for most types, before the physics
filter.

The physics filter is the trajectory generator's (:func:`dexcraft_pb.pretrain.attempt.run_attempt`): the
object rests on a pedestal, the floating hand approaches, grasps, squeezes and lifts it, and the grasp counts
only if the object comes up in the hand.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from dexcraft_pb.pretrain.energy import EnergyProblem, EnergyWeights, energy_problem, evaluate, rotation_from_6d
from dexcraft_pb.pretrain.grasp_record import GraspRecord, HandQpos
from dexcraft_pb.pretrain.grasp_types import GraspType
from dexcraft_pb.pretrain.hand_model import FINGER_VARIABLES, REDUCED_JOINTS, ShadowHandModel
from dexcraft_pb.pretrain.objects import ProceduralObject
from dexcraft_pb.pretrain.sdf import TorchSDF, torch_sdf
from dexcraft_pb.pretrain.templates import GraspTemplate, grasp_template
from dexcraft_pb.sim.pose import Pose

# ------------------------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class SynthConfig:
    """Settings of the synthesizer.

    Attributes:
        batch_size: candidates optimised together.
        iterations: Adam steps per batch.
        lr_position, lr_rotation, lr_joints: Adam step sizes (m, 6-D units, rad); decayed linearly to a tenth.
        init_open: initial joints, as a fraction of the way from the template posture to its open posture.
        joint_noise: standard deviation of the noise on the initial joints, rad.
        init_clearance: how far outside the object the initial hand is placed, m.
        weights: energy weights.
        facing_cos: the cosine between the touching side and the surface normal that counts as facing.
        contact_tolerance: a kept grasp has every contact link within this of the surface, m.
        penetration_tolerance: ... and no sphere deeper than this in the object, m.
        squeeze: how much further the squeeze drives each touching finger's joints, rad (largest joint).
        n_pregrasp: pre-grasp rows (K).
        pregrasp_backoff: how far the farthest pre-grasp row backs off along the approach, m.
        pregrasp_clearance: a pre-grasp row must keep the hand this far clear of the object, m.
        pregrasp_max_extra: the most a row may back off beyond its share of ``pregrasp_backoff``, m.
        pregrasp_margin: how far (rad, largest joint per finger) the fallback opening reverses the closing.
        max_rounds: batches :func:`synthesize_grasps` tries before returning what it has.
        approach_cone: the initial approach direction is drawn uniformly from the spherical cap of this
            half-angle (rad) about the inward surface normal at the candidate's surface point; 0 (the default)
            approaches along the normal itself and draws nothing extra from the generator.
    """

    batch_size: int = 48
    iterations: int = 300
    lr_position: float = 5e-3
    lr_rotation: float = 3e-2
    lr_joints: float = 5e-2
    init_open: float = 0.5
    joint_noise: float = 0.05
    init_clearance: float = 0.003
    weights: EnergyWeights = field(default_factory=EnergyWeights)
    facing_cos: float = 0.5
    contact_tolerance: float = 0.005
    penetration_tolerance: float = 0.003
    squeeze: float = 0.15
    n_pregrasp: int = 5
    pregrasp_backoff: float = 0.04
    pregrasp_clearance: float = 0.002
    pregrasp_max_extra: float = 0.08
    pregrasp_margin: float = 0.5
    max_rounds: int = 4
    approach_cone: float = 0.0


# ------------------------------------------------------------------------------------------- the batch


@dataclass(frozen=True)
class GraspBatch:
    """One optimised batch, in the object frame (numpy; B candidates).

    Attributes:
        template: the grasp type's template.
        root_pos, root_quat_xyzw, joints: the grasp poses (B, 3), (B, 4), (B, 22).
        squeeze_joints: (B, 22).
        pregrasp_pos, pregrasp_quat_xyzw, pregrasp_joints: (B, K, 3), (B, K, 4), (B, K, 22), farthest first.
        energy: (B,) final total energy; energy_start: (B,) at the initialisation.
        terms: final unweighted energy terms, (B,) each.
        contact_distance: (B,) largest |gap| of a contact link to the surface, m.
        penetration: (B,) deepest hand sphere in the object, m.
        accepted: (B,) within the contact and penetration tolerances, with every pre-grasp row clear.
        seconds: wall time of the batch (initialisation, optimisation, keyframes).
        cpu_seconds: process CPU time of the same (the per-core cost when other work shares the machine).
    """

    template: GraspTemplate
    root_pos: np.ndarray
    root_quat_xyzw: np.ndarray
    joints: np.ndarray
    squeeze_joints: np.ndarray
    pregrasp_pos: np.ndarray
    pregrasp_quat_xyzw: np.ndarray
    pregrasp_joints: np.ndarray
    energy: np.ndarray
    energy_start: np.ndarray
    terms: dict[str, np.ndarray]
    contact_distance: np.ndarray
    penetration: np.ndarray
    accepted: np.ndarray
    seconds: float
    cpu_seconds: float

    def __len__(self) -> int:
        return len(self.energy)


def _as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def cap_directions(axes: np.ndarray, half_angle: float, rng: np.random.Generator) -> np.ndarray:
    """(B, 3) unit vectors drawn uniformly (by solid angle) from the caps of ``half_angle`` rad about ``axes``."""
    axes = np.asarray(axes, dtype=np.float64)
    cos_t = 1.0 - rng.uniform(0.0, 1.0, len(axes)) * (1.0 - math.cos(half_angle))
    azimuth = rng.uniform(-math.pi, math.pi, len(axes))
    sin_t = np.sqrt(np.clip(1.0 - cos_t**2, 0.0, None))
    local = np.stack([sin_t * np.cos(azimuth), sin_t * np.sin(azimuth), cos_t], axis=1)
    out = []
    for axis, v in zip(axes, local, strict=True):
        to_axis, _ = Rotation.align_vectors([axis], [[0.0, 0.0, 1.0]])
        out.append(to_axis.apply(v))
    return np.asarray(out)


def _initial_poses(hand: ShadowHandModel, sdf: TorchSDF, problem: EnergyProblem, template: GraspTemplate,
                   obj: ProceduralObject, batch: int, rng: np.random.Generator,
                   config: SynthConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Hands facing random surface points along the template's approach, just clear of the object."""
    dtype = hand.dtype
    points, normals = obj.sample_surface(batch, rng)
    roll = rng.uniform(-math.pi, math.pi, batch)
    open_q, closed_q = hand.reduce(np.asarray(template.open_joints)), problem.prior
    q0 = closed_q + config.init_open * (open_q - closed_q)
    q0 = q0 + torch.as_tensor(rng.normal(0.0, config.joint_noise, (batch, len(REDUCED_JOINTS))), dtype=dtype)
    q0 = torch.maximum(torch.minimum(q0, hand.upper), hand.lower)
    # Drawn after everything the normal approach draws, so approach_cone = 0 keeps its random stream.
    inward = -np.asarray(normals) if config.approach_cone <= 0 else cap_directions(
        -np.asarray(normals), config.approach_cone, rng)
    approach = np.asarray(template.approach)
    rots = []
    for d, phi in zip(inward, roll, strict=True):
        align, _ = Rotation.align_vectors([d], [approach])
        rots.append((align * Rotation.from_rotvec(approach * phi)).as_matrix())
    rot = torch.tensor(np.array(rots), dtype=dtype)

    # The anchor: the centroid of the contact links' spheres, placed on the approach line through the surface
    # point; then the hand slides back against the approach (the normal, by default) until it is clear.
    zero_pos = torch.zeros(batch, 3, dtype=dtype)
    eye = torch.eye(3, dtype=dtype).expand(batch, 3, 3)
    link_rot, link_pos = hand.link_frames(zero_pos, eye, hand.full(q0))
    local = hand.spheres(link_rot, link_pos)  # root frame
    contact = torch.unique(problem.contact_spheres[problem.contact_mask])
    anchor = local[:, contact].mean(1)  # (B, 3), root frame
    s = torch.as_tensor(points, dtype=dtype)
    n = torch.as_tensor(normals if config.approach_cone <= 0 else -inward, dtype=dtype)
    rotated = torch.einsum("bij,bsj->bsi", rot, local)  # spheres relative to the root, rotated
    base = s - torch.einsum("bij,bj->bi", rot, anchor)  # root position with the anchor on the surface point
    steps = torch.arange(0.0, obj.scale + 0.15, 0.0025, dtype=dtype)  # (H,)
    with torch.no_grad():
        clearance = []
        for h in steps:  # a loop keeps the peak memory at one (B, S) evaluation
            centres = rotated + (base + h * n)[:, None, :]
            clearance.append((sdf(centres) - hand.sphere_radius).min(-1).values)
        clear = torch.stack(clearance, 1) >= config.init_clearance  # (B, H)
        first = torch.where(clear.any(1), clear.float().argmax(1), torch.full((batch,), len(steps) - 1))
    pos = base + steps[first][:, None] * n
    return pos, rot, q0


def _closing_direction(hand: ShadowHandModel, sdf: TorchSDF, problem: EnergyProblem, template: GraspTemplate,
                       pos: torch.Tensor, rot: torch.Tensor, qr: torch.Tensor) -> torch.Tensor:
    """(B, 18) joint direction that pushes each touching finger's contacts into the object, scaled per finger
    so that its largest joint moves by 1; zero for fingers without contacts.

    It is the negative joint-space gradient of the contact gaps: the contact normals pulled back through the
    finger Jacobians, i.e. the joint motion the contact forces resist.
    """
    q = qr.detach().clone().requires_grad_(True)
    ev = evaluate(hand, sdf, problem, EnergyWeights(), 0.0, pos, rot, q)
    (grad,) = torch.autograd.grad(ev.contact_gap.sum(), q)
    out = torch.zeros_like(grad)
    touching = {c.link[:2].upper() for c in template.contacts if c.link != "palm"}
    for finger, variables in FINGER_VARIABLES.items():
        if finger in touching:
            v = list(variables)
            g = -grad[:, v]
            out[:, v] = g / g.abs().max(-1, keepdim=True).values.clamp(min=1e-9)
    return out


def _clip(hand: ShadowHandModel, q: torch.Tensor) -> torch.Tensor:
    return torch.maximum(torch.minimum(q, hand.upper), hand.lower)


def _pregrasp(hand: ShadowHandModel, sdf: TorchSDF, template: GraspTemplate, pos: torch.Tensor,
              rot: torch.Tensor, qr: torch.Tensor, closing: torch.Tensor,
              config: SynthConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(B, K, 3) root positions and (B, K, 18) joints, farthest and most open first.

    Row i (of K, 0 the farthest) backs the root off (K - 1 - i) / (K - 1) of ``pregrasp_backoff`` against
    the approach, plus whatever extra (in 1 cm steps, up to ``pregrasp_max_extra``) keeps the row clear of the
    object, and opens the hand from all the way to half way toward the template's open posture: the hand
    comes in open and closes on the object only from the last row to the grasp. A candidate whose rows cannot
    all be cleared that way opens instead along its reversed closing direction (each finger's contacts backing
    out along their normals, ``pregrasp_margin`` rad at the farthest row), which clears the object locally.
    Also returns (B,) whether every row of the chosen variant is clear.
    """
    k = config.n_pregrasp
    steps = torch.arange(k, dtype=hand.dtype) / max(k - 1, 1)  # 0 (farthest) ... 1 (nearest)
    fracs = 1.0 - steps  # back-off share: the last row comes as close as it can
    opening = (1.0 - 0.5 * steps)[None, :, None]  # the hand stays at least half open until the grasp
    opens = hand.reduce(np.asarray(template.open_joints))
    moving = hand.reduce(np.asarray(template.joints)) != opens  # only what the template opens
    toward_open = _clip(hand, qr[:, None, :] + opening * torch.where(moving, opens - qr[:, None, :], 0.0))
    backing = _clip(hand, qr[:, None, :] - opening * config.pregrasp_margin * closing[:, None, :])
    approach = torch.einsum("bij,j->bi", rot, torch.tensor(template.approach, dtype=hand.dtype))  # (B, 3)
    extras = torch.arange(0.0, config.pregrasp_max_extra + 1e-6, 0.01, dtype=hand.dtype)
    batch = len(pos)

    def backoffs(q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Smallest clear back-off per row (B, K) and whether every row found one (B,)."""
        out = torch.empty(batch, k, dtype=hand.dtype)
        ok = torch.ones(batch, dtype=torch.bool)
        for i in range(k):
            link_rot, link_pos = hand.link_frames(torch.zeros_like(pos), rot, hand.full(q[:, i]))
            local = hand.spheres(link_rot, link_pos)
            chosen = torch.full((batch,), float(fracs[i] * config.pregrasp_backoff + extras[-1]), dtype=hand.dtype)
            done = torch.zeros(batch, dtype=torch.bool)
            for extra in extras:
                d = fracs[i] * config.pregrasp_backoff + extra
                root = pos - d * approach
                gap = (sdf(local + root[:, None]) - hand.sphere_radius).min(-1).values
                clear = gap >= config.pregrasp_clearance
                chosen = torch.where(clear & ~done, d, chosen)
                done |= clear
            out[:, i] = chosen
            ok &= done
        # Farther rows never come closer than nearer ones: the approach is monotone.
        return torch.flip(torch.cummax(torch.flip(out, [1]), 1).values, [1]), ok

    with torch.no_grad():
        back_open, ok_open = backoffs(toward_open)
        back_margin, ok_margin = backoffs(backing)
    q = torch.where(ok_open[:, None, None], toward_open, backing)
    back = torch.where(ok_open[:, None], back_open, back_margin)
    return pos[:, None, :] - back[..., None] * approach[:, None, :], q, ok_open | ok_margin


def synthesize_batch(obj: ProceduralObject, template: GraspTemplate | int | str | GraspType, batch_size: int,
                     rng: np.random.Generator | int | None = None, config: SynthConfig | None = None,
                     hand: ShadowHandModel | None = None, sdf: TorchSDF | None = None) -> GraspBatch:
    """Optimise ``batch_size`` candidates of one grasp type on ``obj`` together (object frame).

    Deterministic for a given generator state: every random draw comes from ``rng``.
    """
    config = config or SynthConfig()
    tmpl = template if isinstance(template, GraspTemplate) else grasp_template(template)
    hand = hand or ShadowHandModel()
    sdf = sdf or torch_sdf(obj)
    rng = _as_rng(rng)
    start, cpu_start = time.perf_counter(), time.process_time()
    problem = energy_problem(hand, tmpl, obj)
    pos0, rot0, q0 = _initial_poses(hand, sdf, problem, tmpl, obj, batch_size, rng, config)

    pos = pos0.clone().requires_grad_(True)
    r6 = rot0[:, :, :2].transpose(1, 2).reshape(batch_size, 6).clone().requires_grad_(True)
    qr = q0.clone().requires_grad_(True)
    lrs = (config.lr_position, config.lr_rotation, config.lr_joints)
    opt = torch.optim.Adam([{"params": [pos], "lr": lrs[0]}, {"params": [r6], "lr": lrs[1]},
                            {"params": [qr], "lr": lrs[2]}])
    energy_start = None
    for it in range(config.iterations):
        decay = 1.0 - 0.9 * it / max(config.iterations - 1, 1)
        for group, lr in zip(opt.param_groups, lrs, strict=True):
            group["lr"] = lr * decay
        ev = evaluate(hand, sdf, problem, config.weights, config.facing_cos, pos, rotation_from_6d(r6), qr)
        if energy_start is None:
            energy_start = ev.total.detach().clone()
        opt.zero_grad(set_to_none=True)
        ev.total.sum().backward()  # candidates are independent: the sum's gradient is each one's own
        opt.step()

    with torch.no_grad():
        rot = rotation_from_6d(r6)
        q = torch.maximum(torch.minimum(qr, hand.upper), hand.lower)
    p = pos.detach()
    final = evaluate(hand, sdf, problem, config.weights, config.facing_cos, p, rot, q)
    closing = _closing_direction(hand, sdf, problem, tmpl, p, rot, q)
    squeeze = _clip(hand, q + config.squeeze * closing)
    pre_pos, pre_q, pre_clear = _pregrasp(hand, sdf, tmpl, p, rot, q, closing, config)

    contact = final.contact_gap.detach().abs().max(-1).values
    pen = final.max_penetration.detach()
    accepted = (contact <= config.contact_tolerance) & (pen <= config.penetration_tolerance) & pre_clear
    quat = Rotation.from_matrix(rot.double().numpy()).as_quat()
    k = config.n_pregrasp
    return GraspBatch(
        template=tmpl,
        root_pos=p.double().numpy(),
        root_quat_xyzw=quat,
        joints=hand.full(q).double().numpy(),
        squeeze_joints=hand.full(squeeze).double().numpy(),
        pregrasp_pos=pre_pos.double().numpy(),
        pregrasp_quat_xyzw=np.repeat(quat[:, None, :], k, axis=1),
        pregrasp_joints=hand.full(pre_q).double().numpy(),
        energy=final.total.detach().double().numpy(),
        energy_start=(energy_start if energy_start is not None else final.total).detach().double().numpy(),
        terms={name: v.detach().double().numpy() for name, v in final.terms.items()},
        contact_distance=contact.double().numpy(),
        penetration=pen.double().numpy(),
        accepted=accepted.numpy(),
        seconds=time.perf_counter() - start,
        cpu_seconds=time.process_time() - cpu_start,
    )


# ------------------------------------------------------------------------------------------- records


def object_label(obj: ProceduralObject) -> str:
    """A readable, unique name for a procedural object, e.g. ``cylinder(height=0.8,radius=0.3)@0.08m``."""
    params = ",".join(f"{k}={v:.4g}" for k, v in sorted(obj.params.items()))
    return f"{obj.kind}({params})@{obj.scale:.4g}m"


def batch_records(batch: GraspBatch, obj: ProceduralObject, indices: Sequence[int],
                  object_pose: Pose | None = None) -> list[GraspRecord]:
    """GraspRecords for the chosen candidates of a batch, with the object at ``object_pose`` (default: the
    world origin, identity): hand poses are moved into that frame.

    ``object_scale`` is (1, 1, 1): the procedural object's mesh is already in metres (its ``scale`` is part of
    the object); ``object_name`` is :func:`object_label`; ``source_path`` names the object and type, since no
    file exists.
    """
    pose = object_pose or Pose((0.0, 0.0, 0.0))
    world = Rotation.from_quat(pose.q_xyzw)
    origin = np.asarray(pose.p)

    def place(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return world.apply(p) + origin, (world * Rotation.from_quat(q)).as_quat()

    records = []
    label = object_label(obj)
    name = batch.template.name
    for i in indices:
        gp, gq = place(batch.root_pos[i], batch.root_quat_xyzw[i])
        pp, pq = place(batch.pregrasp_pos[i], batch.pregrasp_quat_xyzw[i])
        records.append(GraspRecord(
            source_path=Path("synthesized") / obj.kind / f"{name}_{i:03d}",
            format_version=2,
            hand_name="shadow",
            grasp_type_id=batch.template.grasp_type.id,
            grasp_type_name=name,
            pregrasp=HandQpos(pp, pq, batch.pregrasp_joints[i]),
            grasp=HandQpos(gp, gq, batch.joints[i]),
            squeeze=HandQpos(gp, gq, batch.squeeze_joints[i]),
            object_pos=origin.copy(),
            object_quat_xyzw=np.asarray(pose.q_xyzw, dtype=np.float64),
            object_scale=np.ones(3),
            object_mass=obj.mass,
            object_name=label,
        ))
    return records


@dataclass(frozen=True)
class SynthReport:
    """What :func:`synthesize_grasps` did: candidates tried and kept, and the time it took (wall and CPU)."""

    candidates: int
    accepted: int
    returned: int
    seconds: float
    cpu_seconds: float

    @property
    def grasps_per_second(self) -> float:
        """Returned grasps per second of wall time."""
        return self.returned / self.seconds if self.seconds > 0 else 0.0

    @property
    def accepted_per_cpu_second(self) -> float:
        """Grasps passing the tolerances per CPU second: the synthesizer's per-core rate."""
        return self.accepted / self.cpu_seconds if self.cpu_seconds > 0 else 0.0


def synthesize_grasps(obj: ProceduralObject, grasp_type: int | str | GraspType | GraspTemplate, n: int,
                      rng: np.random.Generator | int | None = None, config: SynthConfig | None = None,
                      object_pose: Pose | None = None, hand: ShadowHandModel | None = None,
                      report: list[SynthReport] | None = None) -> list[GraspRecord]:
    """Up to ``n`` grasps of one type on ``obj``, lowest energy first, as GraspRecords.

    Runs batches of ``config.batch_size`` candidates until ``n`` are accepted (``GraspBatch.accepted``) or
    ``config.max_rounds`` batches are spent; fewer than ``n`` come back when the type does not fit the object
    (a tip pinch of a 12 cm box, say). When ``report`` is a list, a :class:`SynthReport` is appended to it.
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    config = config or SynthConfig()
    template = grasp_type if isinstance(grasp_type, GraspTemplate) else grasp_template(grasp_type)
    hand = hand or ShadowHandModel()
    sdf = torch_sdf(obj)
    rng = _as_rng(rng)
    start, cpu_start = time.perf_counter(), time.process_time()
    records: list[GraspRecord] = []
    tried = kept = 0
    for _ in range(config.max_rounds if n else 0):
        batch = synthesize_batch(obj, template, config.batch_size, rng, config, hand, sdf)
        tried += len(batch)
        good = np.flatnonzero(batch.accepted)
        kept += len(good)
        good = good[np.argsort(batch.energy[good], kind="stable")]
        records += batch_records(batch, obj, good[: n - len(records)].tolist(), object_pose)
        if len(records) >= n:
            break
    if report is not None:
        report.append(SynthReport(tried, kept, len(records), time.perf_counter() - start,
                                  time.process_time() - cpu_start))
    return records
