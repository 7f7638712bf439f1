"""The built-in grasp synthesizer: static Shadow-hand grasps of procedural objects, fully offline.

For one object and one grasp type (a :mod:`~dexcraft_pb.pretrain.templates` template) a batch of candidates is
initialised around the object and optimised together with Adam; the good ones become
:class:`~dexcraft_pb.pretrain.dexonomy.GraspRecord` s with pre-grasp, grasp and squeeze poses, as a Dexonomy file
would give them.

Variables per candidate: the hand-root position, its rotation (6-D representation: two matrix columns,
orthonormalised) and 18 joint variables: the 22 Shadow joints with J1 = J2 on FF, MF, RF and LF. The
floating-hand controller enforces that split anyway (``couple_targets``), so the coupling holds by
construction rather than by a penalty. Forward kinematics is pytorch-kinematics on the project's URDF. The
hand's collision shapes are approximated for the optimiser: capsules and cylinders by chains of spheres, the
palm and little-finger metacarpal boxes by points on their outer surface (:class:`ShadowHandModel`).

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

Object distances come from small torch signed-distance functions (:func:`torch_sdf`): exact ones for every
kind with an analytic distance in :mod:`~dexcraft_pb.pretrain.objects`, the hull's face planes for
``convex_hull``, a sampled-surface nearest-point distance for anything else. Normals are central differences.

Keyframes: the squeeze drives the joints of every touching finger further along the direction that pushes
its contacts into the object (the joint-space gradient of the contact gaps, i.e. the contact normals through
the finger Jacobian), the largest joint of each finger by ``SynthConfig.squeeze`` (0.15 rad), clipped to the
limits. The pre-grasp is ``n_pregrasp`` rows, farthest first: the hand open toward the template's open posture
and backed off against the approach, further where a row would touch the object (:func:`_pregrasp`).

Speed, one core (``torch.set_num_threads(1)``, process CPU time on a shared 2-core VM): a batch of 48 candidates
x 300 Adam steps takes 3.0-4.5 s (about 11 ms per step); 11-48 of the 48 are accepted depending on type and
object (the tightest wraps of a box fewest), i.e. 3-16 grasps/s, about 12 for most types, before the physics
filter.

The physics filter is the trajectory generator's (:func:`dexcraft_pb.pretrain.trajectories.run_attempt`): the
object rests on a pedestal, the floating hand approaches, grasps, squeezes and lifts it, and the grasp counts
only if the object comes up in the hand.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from dexcraft_pb import urdf_dir
from dexcraft_pb.pretrain.dexonomy import GraspRecord, HandQpos
from dexcraft_pb.pretrain.grasp_types import GraspType
from dexcraft_pb.pretrain.objects import ProceduralObject
from dexcraft_pb.pretrain.templates import GraspTemplate, grasp_template
from dexcraft_pb.robots.joint_orders import SHADOW_COUPLED_FINGERS, SHADOW_JOINT_ORDER
from dexcraft_pb.robots.keypoints import KeypointFK
from dexcraft_pb.robots.shadow_model import shadow_joint_limits, shadow_links
from dexcraft_pb.sim.pose import Pose
from dexcraft_pb.sim.urdf import Box, Capsule, Cylinder, Shape, Sphere

TorchSDF = Callable[[torch.Tensor], torch.Tensor]

# ------------------------------------------------------------------------------------------- configuration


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


# ------------------------------------------------------------------------------------------- torch SDFs


def _norm(v: torch.Tensor) -> torch.Tensor:
    # The clamp keeps the gradient finite at the origin (where the norm has none).
    return torch.sqrt(torch.clamp((v * v).sum(-1), min=1e-18))


def _hypot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.sqrt(torch.clamp(a * a + b * b, min=1e-18))


def _segment_distance_2d(px: torch.Tensor, pz: torch.Tensor, a: tuple[float, float],
                         b: tuple[float, float]) -> torch.Tensor:
    dx, dz = b[0] - a[0], b[1] - a[1]
    t = torch.clamp(((px - a[0]) * dx + (pz - a[1]) * dz) / (dx * dx + dz * dz), 0.0, 1.0)
    return _hypot(px - a[0] - t * dx, pz - a[1] - t * dz)


def _raw_torch_sdf(kind: str, p: dict[str, float]) -> TorchSDF | None:
    """Signed distance in the kind's construction frame (the frame ``objects`` builds the shape in)."""
    if kind == "box":
        half = torch.tensor([p["x"], p["y"], p["z"]]) / 2

        def box(x: torch.Tensor) -> torch.Tensor:
            q = x.abs() - half.to(x.dtype)
            return _norm(torch.relu(q)) + torch.clamp(q.max(-1).values, max=0.0)

        return box
    if kind == "sphere":
        return lambda x: _norm(x) - p["radius"]
    if kind == "cylinder":
        r, hh = p["radius"], p["height"] / 2

        def cylinder(x: torch.Tensor) -> torch.Tensor:
            d = torch.stack([_hypot(x[..., 0], x[..., 1]) - r, x[..., 2].abs() - hh], -1)
            return torch.clamp(d.max(-1).values, max=0.0) + _norm(torch.relu(d))

        return cylinder
    if kind == "capsule":
        r, hl = p["radius"], p["length"] / 2
        return lambda x: _hypot(_hypot(x[..., 0], x[..., 1]), torch.relu(x[..., 2].abs() - hl)) - r
    if kind == "cone":
        r, h = p["radius"], p["height"]

        def cone(x: torch.Tensor) -> torch.Tensor:
            rho, z = _hypot(x[..., 0], x[..., 1]), x[..., 2]
            dist = torch.minimum(_segment_distance_2d(rho, z, (0.0, 0.0), (r, 0.0)),
                                 _segment_distance_2d(rho, z, (r, 0.0), (0.0, h)))
            inside = (z >= 0.0) & (z <= h) & (rho <= r * (1.0 - z / h))
            return torch.where(inside, -dist, dist)

        return cone
    if kind == "torus":
        big, small = p["major_radius"], p["minor_radius"]
        return lambda x: _hypot(_hypot(x[..., 0], x[..., 1]) - big, x[..., 2]) - small
    if kind == "handle":
        big, small, half = p["arc_radius"], p["tube_radius"], p["arc_angle"] / 2
        ends = torch.tensor([[math.cos(half), math.sin(half), 0.0], [math.cos(half), -math.sin(half), 0.0]]) * big

        def handle(x: torch.Tensor) -> torch.Tensor:
            rho = _hypot(x[..., 0], x[..., 1])
            on_arc = torch.atan2(x[..., 1], x[..., 0]).abs() <= half
            to_arc = _hypot(rho - big, x[..., 2])
            e = ends.to(x.dtype)
            to_end = torch.minimum(_norm(x - e[0]), _norm(x - e[1]))
            return torch.where(on_arc, to_arc, to_end) - small

        return handle
    return None


def _construction_frame(obj: ProceduralObject) -> tuple[float, np.ndarray] | None:
    """(metres per construction unit, centre of mass in construction units) of an object, when available.

    The analytic distances of ``objects`` are written in the shape's construction frame; the object frame is
    that frame shifted to the centre of mass and scaled. These two numbers live in the object's build cache.
    """
    built = getattr(obj, "_built", None)
    factor, com = getattr(built, "factor", None), getattr(built, "com", None)
    if factor is None or com is None:
        return None
    return float(factor), np.asarray(com, dtype=np.float64)


def sampled_surface_sdf(obj: ProceduralObject, n_points: int = 4096, seed: int = 0) -> TorchSDF:
    """Signed distance to the nearest of ``n_points`` surface samples, the sign from that sample's normal.

    Approximate (within about the sample spacing near the surface) but works for any object.
    """
    points, normals = obj.sample_surface(n_points, np.random.default_rng(seed))
    pts = torch.as_tensor(points, dtype=torch.float64)
    nrm = torch.as_tensor(normals, dtype=torch.float64)

    def sdf(x: torch.Tensor) -> torch.Tensor:
        flat = x.reshape(-1, 3)
        p, n = pts.to(x.dtype), nrm.to(x.dtype)
        nearest = torch.cdist(flat.detach(), p).argmin(dim=1)
        offset = flat - p[nearest]
        sign = torch.sign((offset * n[nearest]).sum(-1))
        return (sign * _norm(offset)).reshape(x.shape[:-1])

    return sdf


def torch_sdf(obj: ProceduralObject) -> TorchSDF:
    """A differentiable signed distance of ``obj`` in its object frame: (..., 3) points -> (...), metres.

    Exact for the analytic kinds; for ``convex_hull`` the largest face-plane distance of the hull (exact inside
    and on the faces, a slight underestimate off the edges outside); otherwise :func:`sampled_surface_sdf`.
    """
    frame = _construction_frame(obj)
    raw = _raw_torch_sdf(obj.kind, dict(obj.params)) if frame is not None else None
    if raw is not None and frame is not None:
        factor, com_np = frame
        com = torch.as_tensor(com_np)

        def analytic(x: torch.Tensor) -> torch.Tensor:
            return raw(x / factor + com.to(x.dtype)) * factor

        return analytic
    if obj.kind == "convex_hull":
        mesh = obj.mesh()
        normals = torch.tensor(np.array(mesh.face_normals))
        offsets = torch.tensor(np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles[:, 0]))

        def planes(x: torch.Tensor) -> torch.Tensor:
            return (x @ normals.to(x.dtype).T - offsets.to(x.dtype)).max(-1).values

        return planes
    return sampled_surface_sdf(obj)


def sdf_normals(sdf: TorchSDF, x: torch.Tensor, step: float = 1e-4) -> torch.Tensor:
    """Unit outward normals (gradient directions) at points (..., 3), by central differences.

    Differences rather than autograd: they stay differentiable with respect to ``x`` for the force-closure
    term without second-order graphs, and they work for every distance function here.
    """
    eye = torch.eye(3, dtype=x.dtype) * step
    grads = [(sdf(x + eye[i]) - sdf(x - eye[i])) for i in range(3)]
    g = torch.stack(grads, -1)
    return g / _norm(g)[..., None]


# ------------------------------------------------------------------------------------------- hand model

# Links with collision geometry, in the order of the FK output.
MODEL_LINKS: tuple[str, ...] = (
    "palm", "lfmetacarpal",
    *(f"{f}{p}" for f in ("ff", "mf", "rf", "lf") for p in ("knuckle", "proximal", "middle", "distal")),
    "thbase", "thproximal", "thhub", "thmiddle", "thdistal",
)

# Boxes (the palm's eight, the little-finger metacarpal) are covered by points on their outer surface, as
# zero-radius spheres: spheres inside a box cannot reach its edges and corners, and the palm plates are too
# thin for spheres of a useful size. Spacing of the surface grid, m.
BOX_POINT_SPACING = 0.01

# Reduced joint vector: 18 variables, J1 = J2 shared on the four fingers.
_REDUCED_NAMES: tuple[str, ...] = (
    "FFJ4", "FFJ3", "FFJ2", "MFJ4", "MFJ3", "MFJ2", "RFJ4", "RFJ3", "RFJ2",
    "LFJ5", "LFJ4", "LFJ3", "LFJ2", "THJ5", "THJ4", "THJ3", "THJ2", "THJ1",
)
# For each of the 22 joints, the reduced variable it reads (J1 reads J2).
_EXPAND: tuple[int, ...] = tuple(_REDUCED_NAMES.index(n.replace("J1", "J2") if n[:2] != "TH" else n)
                                 for n in SHADOW_JOINT_ORDER)
# Reduced variables per finger, for per-finger squeezes.
_FINGER_VARS: dict[str, tuple[int, ...]] = {
    f: tuple(i for i, n in enumerate(_REDUCED_NAMES) if n.startswith(f)) for f in ("FF", "MF", "RF", "LF", "TH")
}


def _chain_spheres(a: np.ndarray, b: np.ndarray, radius: float) -> list[tuple[np.ndarray, float]]:
    """Spheres along the segment a-b, spaced at most one radius apart (surface ripple under 14% of r)."""
    length = float(np.linalg.norm(b - a))
    n = max(1, math.ceil(length / radius) + 1) if length > 0 else 1
    return [(a + (b - a) * t, radius) for t in (np.linspace(0.0, 1.0, n) if n > 1 else [0.5])]


def _box_frame(shape: Shape) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(half extents, centre, rotation) of a box shape."""
    return (np.asarray(shape.geometry.size) / 2, np.asarray(shape.xyz, dtype=np.float64),
            Rotation.from_euler("xyz", shape.rpy).as_matrix())


def _box_surface(half: np.ndarray, spacing: float) -> np.ndarray:
    """Grid points on the six faces of a box centred at the origin (edges and corners included)."""
    axes = [np.linspace(-h, h, max(2, math.ceil(2 * h / spacing) + 1)) for h in half]
    points = []
    for k in range(3):
        others = [axes[i] for i in range(3) if i != k]
        grid = np.stack(np.meshgrid(*others, indexing="ij"), -1).reshape(-1, 2)
        for sign in (-1.0, 1.0):
            p = np.empty((len(grid), 3))
            p[:, [i for i in range(3) if i != k]] = grid
            p[:, k] = sign * half[k]
            points.append(p)
    return np.unique(np.round(np.concatenate(points), 9), axis=0)


def _thin(points: np.ndarray, spacing: float) -> list[np.ndarray]:
    """Greedy thinning in order: keep a point unless a kept one lies closer than ``spacing`` (grid-hashed)."""
    cells: dict[tuple[int, int, int], list[np.ndarray]] = {}
    kept = []
    offsets = [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)]
    for p in points:
        key = tuple(int(v) for v in np.floor(p / spacing))
        near = (q for o in offsets for q in cells.get((key[0] + o[0], key[1] + o[1], key[2] + o[2]), ()))
        if all(np.linalg.norm(q - p) >= spacing for q in near):
            kept.append(p)
            cells.setdefault(key, []).append(p)
    return kept


def _link_spheres(shapes: Sequence[Shape]) -> list[tuple[np.ndarray, float]]:
    """Proxy spheres of one link: chains for capsules and cylinders, the sphere itself, and zero-radius points
    on the outer surface of the link's boxes (those inside another box of the link dropped)."""
    out: list[tuple[np.ndarray, float]] = []
    boxes = [_box_frame(sh) for sh in shapes if isinstance(sh.geometry, Box)]
    for sh in shapes:
        g = sh.geometry
        rot = Rotation.from_euler("xyz", sh.rpy).as_matrix()
        centre = np.asarray(sh.xyz, dtype=np.float64)
        if isinstance(g, Sphere):
            out.append((centre, g.radius))
        elif isinstance(g, Capsule | Cylinder):
            half = g.length / 2 if isinstance(g, Capsule) else max(g.length / 2 - g.radius / 2, 0.0)
            axis = rot @ np.array([0.0, 0.0, half])
            out += _chain_spheres(centre - axis, centre + axis, g.radius)
        elif not isinstance(g, Box):
            raise TypeError(f"unsupported shape {g!r}")
    if boxes:
        # Dense samples of every face, those inside another box dropped (the union's outer surface), thinned
        # to points at least BOX_POINT_SPACING apart.
        dense = []
        for i, (half, centre, rot) in enumerate(boxes):
            points = _box_surface(half, BOX_POINT_SPACING / 4) @ rot.T + centre
            keep = np.ones(len(points), dtype=bool)
            for j, (h2, c2, r2) in enumerate(boxes):
                if j != i:
                    keep &= ~np.all(np.abs((points - c2) @ r2) < h2 - 3e-4, axis=1)
            dense.append(points[keep])
        points = np.concatenate(dense)
        out += [(p, 0.0) for p in _thin(points, BOX_POINT_SPACING)]
    return out


class ShadowHandModel:
    """The Shadow hand for optimisation: batched FK (pytorch-kinematics) and sphere proxies of its links.

    ``sphere_local``/``sphere_radius``/``sphere_link``: the proxies, stored link by link in ``MODEL_LINKS``
    order (zero-radius ones are surface points of box links). ``link_spheres[name]``: a link's proxy indices.
    Build once and reuse (it takes a few hundred milliseconds); it holds no per-call state.
    """

    def __init__(self, dtype: torch.dtype = torch.float32) -> None:
        self.dtype = dtype
        self.fk = KeypointFK(urdf_dir() / "shadow_hand.urdf", SHADOW_JOINT_ORDER, MODEL_LINKS, dtype)
        self.link_index = {name: i for i, name in enumerate(MODEL_LINKS)}
        geometry = {link.name: link.shapes for link in shadow_links()}
        centres, radii, owner = [], [], []
        for i, name in enumerate(MODEL_LINKS):
            for c, r in _link_spheres(geometry[name]):
                centres.append(c)
                radii.append(r)
                owner.append(i)
        self.sphere_local = torch.tensor(np.array(centres), dtype=dtype)
        self.sphere_radius = torch.tensor(radii, dtype=dtype)
        self.sphere_link = torch.tensor(owner, dtype=torch.long)
        self.link_spheres = {name: torch.nonzero(self.sphere_link == i).flatten()
                             for i, name in enumerate(MODEL_LINKS)}
        # Palm spheres first (link 0); the other links' spheres padded to (L - 1, K, 3), and where each real
        # sphere sits in the flattened padding.
        if MODEL_LINKS[0] != "palm" or int(self.link_spheres["palm"].max()) + 1 != len(self.link_spheres["palm"]):
            raise AssertionError("the palm must be the first model link")
        self._palm_local = self.sphere_local[self.link_spheres["palm"]]
        k = max(len(self.link_spheres[name]) for name in MODEL_LINKS[1:])
        self._padded_local = torch.zeros(len(MODEL_LINKS) - 1, k, 3, dtype=dtype)
        index = []
        for i, name in enumerate(MODEL_LINKS[1:]):
            rows = self.link_spheres[name]
            self._padded_local[i, : len(rows)] = self.sphere_local[rows]
            index += [i * k + j for j in range(len(rows))]
        self._padded_index = torch.tensor(index, dtype=torch.long)
        limits = shadow_joint_limits()
        self.lower = torch.tensor([limits[n][0] for n in _REDUCED_NAMES], dtype=dtype)
        self.upper = torch.tensor([limits[n][1] for n in _REDUCED_NAMES], dtype=dtype)
        self.expand = torch.tensor(_EXPAND, dtype=torch.long)
        self.self_pairs = self._self_pairs()

    def _span(self, links: Sequence[str]) -> slice:
        """The sphere range of consecutive links (spheres are stored link by link, in MODEL_LINKS order)."""
        idx = torch.cat([self.link_spheres[link] for link in links])
        start, stop = int(idx.min()), int(idx.max()) + 1
        if stop - start != len(idx):
            raise ValueError(f"links {links} are not consecutive in MODEL_LINKS")
        return slice(start, stop)

    def _self_pairs(self) -> tuple[tuple[slice, slice], ...]:
        """Blocks of spheres that must not overlap: thumb vs each finger, neighbouring fingers, and the thumb
        end vs the palm. Slices, so that the distances are dense (fast) block products."""
        def finger(f: str, parts: Sequence[str] = ("proximal", "middle", "distal")) -> slice:
            return self._span([f"{f}{p}" for p in parts])

        thumb = self._span(("thproximal", "thhub", "thmiddle", "thdistal"))
        palm = self._span(("palm",))
        blocks = [(thumb, finger(f)) for f in ("ff", "mf", "rf", "lf")]
        blocks += [(finger(a), finger(b)) for a, b in (("ff", "mf"), ("mf", "rf"), ("rf", "lf"))]
        # Curled fingertips meet the palm only with no object in between; the thumb crosses it in wraps.
        blocks.append((self._span(("thmiddle", "thdistal")), palm))
        return tuple(blocks)

    def self_penetration(self, centres: torch.Tensor) -> torch.Tensor:
        """(B,) summed sphere overlap over the self-collision blocks, m."""
        total = torch.zeros(centres.shape[0], dtype=centres.dtype)
        r = self.sphere_radius
        for a, b in self.self_pairs:
            d = torch.cdist(centres[:, a], centres[:, b])
            total = total + torch.relu(r[a][:, None] + r[b][None, :] - d).sum((1, 2))
        return total

    # ---- joints

    def reduce(self, q22: np.ndarray | torch.Tensor) -> torch.Tensor:
        """(..., 22) joints -> (..., 18) variables (J2 stands for the mean of J1 and J2)."""
        q = torch.as_tensor(np.asarray(q22), dtype=self.dtype)
        out = torch.stack([q[..., SHADOW_JOINT_ORDER.index(n)] for n in _REDUCED_NAMES], -1)
        for f in SHADOW_COUPLED_FINGERS:
            j1, j2 = SHADOW_JOINT_ORDER.index(f"{f}J1"), SHADOW_JOINT_ORDER.index(f"{f}J2")
            out[..., _REDUCED_NAMES.index(f"{f}J2")] = 0.5 * (q[..., j1] + q[..., j2])
        return out

    def full(self, qr: torch.Tensor) -> torch.Tensor:
        """(..., 18) variables -> (..., 22) joints."""
        return qr[..., self.expand]

    # ---- geometry

    def link_frames(self, root_pos: torch.Tensor, root_rot: torch.Tensor,
                    q22: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """World (object-frame) link rotations (B, L, 3, 3) and origins (B, L, 3)."""
        t = self.fk.transforms(q22)
        rot = torch.einsum("bij,bljk->blik", root_rot, t[..., :3, :3])
        pos = torch.einsum("bij,blj->bli", root_rot, t[..., :3, 3]) + root_pos[:, None, :]
        return rot, pos

    def spheres(self, link_rot: torch.Tensor, link_pos: torch.Tensor) -> torch.Tensor:
        """(B, S, 3) sphere centres from link frames (B, L, 3, 3), (B, L, 3)."""
        # The palm (link 0, many spheres) on its own, the other links padded to one sphere count in a single
        # batched product, then one gather: indexing (B, S, 3, 3) per-sphere rotations instead is several
        # times slower, mostly in its backward pass.
        palm = torch.einsum("bij,kj->bki", link_rot[:, 0], self._palm_local) + link_pos[:, 0, None, :]
        rest = torch.einsum("blij,lkj->blki", link_rot[:, 1:], self._padded_local) + link_pos[:, 1:, None, :]
        rest = rest.reshape(link_rot.shape[0], -1, 3)[:, self._padded_index]
        return torch.cat([palm, rest], 1)


# ------------------------------------------------------------------------------------------- energies


def rotation_from_6d(r6: torch.Tensor) -> torch.Tensor:
    """(B, 6) -> (B, 3, 3): the first two columns, orthonormalised (Gram-Schmidt), and their cross product."""
    a1, a2 = r6[:, :3], r6[:, 3:]
    b1 = a1 / _norm(a1)[:, None]
    b2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = b2 / _norm(b2)[:, None]
    return torch.stack([b1, b2, torch.cross(b1, b2, dim=-1)], -1)


@dataclass(frozen=True)
class _Problem:
    """Per-template tensors the energy needs (built once per batch)."""

    contact_spheres: torch.Tensor  # (C, K) sphere indices, padded
    contact_mask: torch.Tensor  # (C, K) bool
    contact_link: torch.Tensor  # (C,) model link index
    facing: torch.Tensor  # (C, 3) link-frame outward normal of the touching side
    has_facing: torch.Tensor  # (C,) bool
    prior: torch.Tensor  # (18,) template posture
    fc_weight: float
    size: float  # half the object's extent: the torque arm scale


def _problem(hand: ShadowHandModel, template: GraspTemplate, obj: ProceduralObject) -> _Problem:
    rows = [hand.link_spheres[c.link] for c in template.contacts]
    k = max(len(r) for r in rows)
    idx = torch.zeros(len(rows), k, dtype=torch.long)
    mask = torch.zeros(len(rows), k, dtype=torch.bool)
    for i, r in enumerate(rows):
        idx[i, : len(r)] = r
        idx[i, len(r):] = r[0]
        mask[i, : len(r)] = True
    facing = torch.tensor([c.direction or (0.0, 0.0, 0.0) for c in template.contacts], dtype=hand.dtype)
    return _Problem(idx, mask, torch.tensor([hand.link_index[c.link] for c in template.contacts]), facing,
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
class _Evaluation:
    terms: dict[str, torch.Tensor]  # (B,) each, unweighted
    total: torch.Tensor  # (B,)
    contact_gap: torch.Tensor  # (B, C) signed gap of each contact link
    max_penetration: torch.Tensor  # (B,)


def _evaluate(hand: ShadowHandModel, sdf: TorchSDF, problem: _Problem, weights: EnergyWeights,
              facing_cos: float, pos: torch.Tensor, rot: torch.Tensor, qr: torch.Tensor) -> _Evaluation:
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
    closure = _norm((weights_fc[..., None] * wrench).sum(1))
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
    return _Evaluation(terms, total, contact_gap, penetration.max(-1).values)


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


def _initial_poses(hand: ShadowHandModel, sdf: TorchSDF, problem: _Problem, template: GraspTemplate,
                   obj: ProceduralObject, batch: int, rng: np.random.Generator,
                   config: SynthConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Hands facing random surface points along the template's approach, just clear of the object."""
    dtype = hand.dtype
    points, normals = obj.sample_surface(batch, rng)
    roll = rng.uniform(-math.pi, math.pi, batch)
    approach = np.asarray(template.approach)
    rots = []
    for n, phi in zip(normals, roll, strict=True):
        align, _ = Rotation.align_vectors([-n], [approach])
        rots.append((align * Rotation.from_rotvec(approach * phi)).as_matrix())
    rot = torch.tensor(np.array(rots), dtype=dtype)
    open_q, closed_q = hand.reduce(np.asarray(template.open_joints)), problem.prior
    q0 = closed_q + config.init_open * (open_q - closed_q)
    q0 = q0 + torch.as_tensor(rng.normal(0.0, config.joint_noise, (batch, len(_REDUCED_NAMES))), dtype=dtype)
    q0 = torch.maximum(torch.minimum(q0, hand.upper), hand.lower)

    # The anchor: the centroid of the contact links' spheres, placed on the normal line through the surface
    # point; then the hand slides out along the normal until it is clear of the object.
    zero_pos = torch.zeros(batch, 3, dtype=dtype)
    eye = torch.eye(3, dtype=dtype).expand(batch, 3, 3)
    link_rot, link_pos = hand.link_frames(zero_pos, eye, hand.full(q0))
    local = hand.spheres(link_rot, link_pos)  # root frame
    contact = torch.unique(problem.contact_spheres[problem.contact_mask])
    anchor = local[:, contact].mean(1)  # (B, 3), root frame
    s = torch.as_tensor(points, dtype=dtype)
    n = torch.as_tensor(normals, dtype=dtype)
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


def _closing_direction(hand: ShadowHandModel, sdf: TorchSDF, problem: _Problem, template: GraspTemplate,
                       pos: torch.Tensor, rot: torch.Tensor, qr: torch.Tensor) -> torch.Tensor:
    """(B, 18) joint direction that pushes each touching finger's contacts into the object, scaled per finger
    so that its largest joint moves by 1; zero for fingers without contacts.

    It is the negative joint-space gradient of the contact gaps: the contact normals pulled back through the
    finger Jacobians, i.e. the joint motion the contact forces resist.
    """
    q = qr.detach().clone().requires_grad_(True)
    ev = _evaluate(hand, sdf, problem, EnergyWeights(), 0.0, pos, rot, q)
    (grad,) = torch.autograd.grad(ev.contact_gap.sum(), q)
    out = torch.zeros_like(grad)
    touching = {c.link[:2].upper() for c in template.contacts if c.link != "palm"}
    for finger, variables in _FINGER_VARS.items():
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
    problem = _problem(hand, tmpl, obj)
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
        ev = _evaluate(hand, sdf, problem, config.weights, config.facing_cos, pos, rotation_from_6d(r6), qr)
        if energy_start is None:
            energy_start = ev.total.detach().clone()
        opt.zero_grad(set_to_none=True)
        ev.total.sum().backward()  # candidates are independent: the sum's gradient is each one's own
        opt.step()

    with torch.no_grad():
        rot = rotation_from_6d(r6)
        q = torch.maximum(torch.minimum(qr, hand.upper), hand.lower)
    p = pos.detach()
    final = _evaluate(hand, sdf, problem, config.weights, config.facing_cos, p, rot, q)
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
