"""The Shadow hand as the grasp optimiser sees it: batched forward kinematics and sphere proxies of its links.

Variables: 18 joint variables stand for the 22 Shadow joints, J1 = J2 on FF, MF, RF and LF (the floating-hand
controller enforces that split anyway, ``couple_targets``, so the coupling holds by construction rather than
by a penalty). Forward kinematics is pytorch-kinematics on the project's URDF. The hand's collision shapes are
approximated for the optimiser: capsules and cylinders by chains of spheres, the palm and little-finger
metacarpal boxes by points on their outer surface (:class:`ShadowHandModel`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from dexcraft_pb import urdf_dir
from dexcraft_pb.robots.joint_orders import SHADOW_COUPLED_FINGERS, SHADOW_JOINT_ORDER
from dexcraft_pb.robots.keypoints import KeypointFK
from dexcraft_pb.robots.shadow_model import shadow_joint_limits, shadow_links
from dexcraft_pb.sim.urdf import Box, Capsule, Cylinder, Shape, Sphere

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
REDUCED_JOINTS: tuple[str, ...] = (
    "FFJ4", "FFJ3", "FFJ2", "MFJ4", "MFJ3", "MFJ2", "RFJ4", "RFJ3", "RFJ2",
    "LFJ5", "LFJ4", "LFJ3", "LFJ2", "THJ5", "THJ4", "THJ3", "THJ2", "THJ1",
)
# For each of the 22 joints, the reduced variable it reads (J1 reads J2).
_EXPAND: tuple[int, ...] = tuple(REDUCED_JOINTS.index(n.replace("J1", "J2") if n[:2] != "TH" else n)
                                 for n in SHADOW_JOINT_ORDER)
# Reduced variables per finger, for per-finger squeezes.
FINGER_VARIABLES: dict[str, tuple[int, ...]] = {
    f: tuple(i for i, n in enumerate(REDUCED_JOINTS) if n.startswith(f)) for f in ("FF", "MF", "RF", "LF", "TH")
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
        self.lower = torch.tensor([limits[n][0] for n in REDUCED_JOINTS], dtype=dtype)
        self.upper = torch.tensor([limits[n][1] for n in REDUCED_JOINTS], dtype=dtype)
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
        out = torch.stack([q[..., SHADOW_JOINT_ORDER.index(n)] for n in REDUCED_JOINTS], -1)
        for f in SHADOW_COUPLED_FINGERS:
            j1, j2 = SHADOW_JOINT_ORDER.index(f"{f}J1"), SHADOW_JOINT_ORDER.index(f"{f}J2")
            out[..., REDUCED_JOINTS.index(f"{f}J2")] = 0.5 * (q[..., j1] + q[..., j2])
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
