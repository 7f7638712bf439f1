"""Shadow-hand grasp templates for the 31 G2D-Pretrain grasp types (the paper's Table 10).

A template is the prior the built-in synthesizer (:mod:`dexcraft_pb.pretrain.synth`) starts from and is pulled
back toward: a closed posture, the links that must touch the object, which side of each link touches, and an
approach direction. The synthesizer then fits root pose and joints to one object; the template only has to
express what distinguishes the type in the GRASP taxonomy (Feix et al., 2016):

- power wraps (1-5, 10, 11, 26, 28, 30, 31) press the object against the palm with the fingers closed around
  it; the thumb either opposes the fingers (abducted) or lies along the object (adducted: 4, 5, 30);
- precision types (6-9, 12-14, 20, 22, 24, 27, 33) hold the object between fingertip pads and the thumb pad,
  with the palm clear; fingers that take no part are curled away;
- side-opposition types (16, 23, 25, 29, 32) press the object against the side of a finger (the thumb on the
  radial side of the index in 16; between index and middle in 23);
- the hook (15) carries the object in the curled fingers with the thumb idle; extension types (17, 18, 22) keep
  some fingers straight.

Conventions (``dexcraft_pb.robots``): joints in Dexonomy's order (``SHADOW_JOINT_ORDER``), radians. The palm frame
has the fingers along +z, the first finger at +x (the radial side, where the thumb is) and the palm surface
facing -y; the hand root shares its orientation, 0.034 m lower. On this model J3/J2/J1 > 0 flex a finger toward
-y; J4 > 0 moves FF, RF and LF toward the middle finger (so negative J4 spreads them) and MF toward the ring
finger; LFJ5 > 0 cups the little-finger metacarpal; THJ4 > 0 swings the thumb in front of the palm (opposition),
THJ5 > 0 then turns it across the palm toward the fingertips, THJ2/THJ1 > 0 curl it toward the fingers. The
thumb tip reaches about 0.16 m above the root at most, so fingers that meet the thumb are flexed at least
that far down.

Every posture keeps J1 = J2 on FF, MF, RF and LF: the Shadow's tendon drives both from one actuator and the
floating-hand controller (``robots.shadow_floating.couple_targets``) sends the equal split.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

from dexcraft_pb.pretrain.grasp_types import GraspType, UnknownGraspTypeError, g2d_pretrain_types, grasp_type
from dexcraft_pb.robots.joint_orders import SHADOW_JOINT_ORDER
from dexcraft_pb.robots.shadow_model import shadow_joint_limits

Facing = Literal["pad", "radial", "ulnar", "any"]
Vec3 = tuple[float, float, float]

# Links the synthesizer models and that a template may name as contact bodies.
FINGER_LINKS: tuple[str, ...] = tuple(f"{f}{p}" for f in ("ff", "mf", "rf", "lf") for p in ("proximal", "middle",
                                                                                            "distal"))
THUMB_LINKS: tuple[str, ...] = ("thproximal", "thmiddle", "thdistal")
CONTACT_LINKS: tuple[str, ...] = ("palm", *FINGER_LINKS, *THUMB_LINKS)

# Flexion joints: what the open (pre-grasp) posture relaxes.
FLEXION_JOINTS: tuple[str, ...] = (*(f"{f}J{j}" for f in ("FF", "MF", "RF", "LF") for j in (3, 2, 1)), "THJ2", "THJ1")


def facing_direction(link: str, facing: Facing) -> Vec3 | None:
    """The outward normal, in ``link``'s own frame, of the side that touches the object (None: any side).

    Finger links and the palm flex/face toward their -y; the radial side (toward the thumb) of a finger is its
    +x, the ulnar side -x. The thumb's distal frame is turned a quarter turn about z on this model, so its pad
    is -y while the pads of the proximal and middle thumb links are -x (the direction THJ2 and THJ1 curl
    them); thumb contacts are pads or any side.
    """
    if facing == "any":
        return None
    if link.startswith("th"):
        if facing != "pad":
            raise ValueError(f"thumb link {link} touches with its pad or any side, not {facing!r}")
        return (0.0, -1.0, 0.0) if link == "thdistal" else (-1.0, 0.0, 0.0)
    return {"pad": (0.0, -1.0, 0.0), "radial": (1.0, 0.0, 0.0), "ulnar": (-1.0, 0.0, 0.0)}[facing]


@dataclass(frozen=True)
class ContactSpec:
    """One contact body of a template: a link and the side of it that touches the object."""

    link: str
    facing: Facing = "pad"

    @property
    def direction(self) -> Vec3 | None:
        return facing_direction(self.link, self.facing)


@dataclass(frozen=True)
class GraspTemplate:
    """A grasp type as a Shadow-hand prior.

    Attributes:
        grasp_type: the taxonomy type.
        joints: closed posture, 22 joints in Dexonomy order (J1 = J2 on the four fingers).
        open_joints: the posture the pre-grasp opens toward: contact fingers uncurled, a touching thumb swung
            back toward the palm plane, fingers that take no part left as they are (opening them would sweep
            them through the object).
        contacts: the links that must touch the object, with the side that touches.
        approach: unit vector in the palm frame, from the hand toward the object: the hand closes in along it
            and the pre-grasp backs off against it.
        fc_weight: scale of the force-closure term; below 1 for types that rely on gravity (the hook).
        description: what the type is, in the taxonomy's terms.
    """

    grasp_type: GraspType
    joints: tuple[float, ...]
    open_joints: tuple[float, ...]
    contacts: tuple[ContactSpec, ...]
    approach: Vec3
    fc_weight: float = 1.0
    description: str = ""

    @property
    def name(self) -> str:
        return self.grasp_type.name

    @property
    def contact_links(self) -> tuple[str, ...]:
        return tuple(c.link for c in self.contacts)

    @property
    def uses_palm(self) -> bool:
        return "palm" in self.contact_links


# ------------------------------------------------------------------------------------------- posture helpers

Finger = tuple[float, float, float]  # J4, J3, J2 (J1 = J2)
Little = tuple[float, float, float, float]  # J5, J4, J3, J2 (J1 = J2)
Thumb = tuple[float, float, float, float, float]  # J5, J4, J3, J2, J1

CURLED: Finger = (0.0, 1.25, 1.2)  # a finger tucked out of the way (precision types)
CURLED_LF: Little = (0.3, 0.0, 1.25, 1.2)


def _posture(ff: Finger, mf: Finger, rf: Finger, lf: Little, th: Thumb) -> tuple[float, ...]:
    q = [ff[0], ff[1], ff[2], ff[2], mf[0], mf[1], mf[2], mf[2], rf[0], rf[1], rf[2], rf[2],
         lf[0], lf[1], lf[2], lf[3], lf[3], *th]
    return tuple(float(v) for v in q)


def _open_posture(joints: tuple[float, ...], contacts: tuple[ContactSpec, ...]) -> tuple[float, ...]:
    """Contact fingers keep a quarter of their flexion (a relaxed, open hand). A touching thumb swings half way
    back toward the palm plane (THJ4) and uncurls, so that it does not stick out toward the object; its
    rotation (THJ5) stays. Fingers without contacts keep their posture."""
    touching = {c.link[:2].upper() for c in contacts if c.link != "palm"}
    scale = {name: 0.25 for name in FLEXION_JOINTS}
    scale.update(THJ4=0.5, THJ3=0.5)
    out = list(joints)
    for i, name in enumerate(SHADOW_JOINT_ORDER):
        if name in scale and name[:2] in touching:
            out[i] = scale[name] * joints[i]
    return tuple(out)


def _unit(v: Vec3) -> Vec3:
    n = math.sqrt(sum(x * x for x in v))
    return (v[0] / n, v[1] / n, v[2] / n)


def _contacts(*items: str | tuple[str, Facing]) -> tuple[ContactSpec, ...]:
    return tuple(ContactSpec(i) if isinstance(i, str) else ContactSpec(*i) for i in items)


PALM_SIDE: Vec3 = (0.0, -1.0, 0.0)  # the object in front of the palm
FINGERTIPS: Vec3 = (0.0, -0.6, 0.8)  # the object in front of the fingertips, where they meet the thumb

# ------------------------------------------------------------------------------------------- the templates
# (type name, ff, mf, rf, lf, thumb, contacts, approach, fc_weight, description)

_TABLE: tuple[tuple, ...] = (
    ("1_Large_Diameter",
     (-0.05, 0.45, 0.45), (0.0, 0.45, 0.45), (-0.05, 0.45, 0.45), (0.15, -0.05, 0.45, 0.45),
     (0.45, 1.15, 0.1, 0.25, 0.2),
     _contacts("palm", "ffmiddle", "ffdistal", "mfmiddle", "mfdistal", "rfmiddle", "rfdistal", "lfdistal",
               "thdistal"),
     PALM_SIDE, 1.0, "power wrap of a large cylinder: palm, all fingers half closed, thumb abducted opposite"),
    ("2_Small_Diameter",
     (0.0, 0.95, 0.85), (0.0, 0.95, 0.85), (0.0, 0.95, 0.85), (0.35, 0.0, 0.95, 0.85),
     (0.8, 1.1, 0.15, 0.45, 0.45),
     _contacts("palm", "ffproximal", "ffmiddle", "mfproximal", "mfmiddle", "rfmiddle", "lfmiddle", "thdistal"),
     PALM_SIDE, 1.0, "power wrap of a thin cylinder: fingers closed tight, thumb wrapped over them"),
    ("3_Medium_Wrap",
     (0.0, 0.7, 0.65), (0.0, 0.7, 0.65), (0.0, 0.7, 0.65), (0.25, 0.0, 0.7, 0.65),
     (0.6, 1.15, 0.1, 0.35, 0.35),
     _contacts("palm", "ffmiddle", "ffdistal", "mfmiddle", "mfdistal", "rfmiddle", "rfdistal", "lfmiddle",
               "thdistal"),
     PALM_SIDE, 1.0, "power wrap of a medium cylinder, between large and small diameter"),
    ("4_Adducted_Thumb",
     (0.0, 0.7, 0.65), (0.0, 0.7, 0.65), (0.0, 0.7, 0.65), (0.25, 0.0, 0.7, 0.65),
     (0.0, 0.35, 0.1, 0.55, 0.25),
     _contacts("palm", "ffmiddle", "ffdistal", "mfmiddle", "mfdistal", "rfmiddle", "rfdistal", "lfdistal",
               ("thdistal", "any")),
     PALM_SIDE, 1.0, "power wrap with the thumb adducted, lying along the object beside the index"),
    ("5_Light_Tool",
     (0.0, 0.9, 0.7), (0.0, 0.9, 0.7), (0.0, 0.9, 0.7), (0.3, 0.0, 0.9, 0.7),
     (0.2, 0.45, 0.1, 0.5, 0.3),
     _contacts("palm", "ffmiddle", "mfmiddle", "rfmiddle", "lfmiddle", "thdistal"),
     PALM_SIDE, 1.0, "loose wrap of a thin tool handle, the adducted thumb pressing along its side"),
    ("6_Prismatic_4_Finger",
     (0.05, 0.9, 0.3), (0.0, 0.9, 0.3), (-0.05, 0.9, 0.3), (0.2, -0.1, 0.9, 0.3),
     (0.75, 1.05, 0.1, 0.05, 0.15),
     _contacts("ffdistal", "mfdistal", "rfdistal", "lfdistal", "thdistal"),
     FINGERTIPS, 1.0, "pad opposition of the thumb against four nearly straight fingers, palm clear"),
    ("7_Prismatic_3_Finger",
     (0.05, 0.9, 0.3), (0.0, 0.9, 0.3), (-0.05, 0.9, 0.3), CURLED_LF,
     (0.75, 1.05, 0.1, 0.05, 0.15),
     _contacts("ffdistal", "mfdistal", "rfdistal", "thdistal"),
     FINGERTIPS, 1.0, "pad opposition of the thumb against index, middle and ring; little finger tucked"),
    ("8_Prismatic_2_Finger",
     (0.05, 0.9, 0.3), (0.0, 0.9, 0.3), CURLED, CURLED_LF,
     (0.7, 1.05, 0.1, 0.05, 0.2),
     _contacts("ffdistal", "mfdistal", "thdistal"),
     FINGERTIPS, 1.0, "pad opposition of the thumb against index and middle; ring and little tucked"),
    ("9_Palmar_Pinch",
     (0.0, 0.95, 0.3), (0.0, 1.1, 0.6), CURLED, CURLED_LF,
     (0.6, 1.05, 0.15, 0.1, 0.25),
     _contacts("ffdistal", "thdistal"),
     FINGERTIPS, 1.0, "pad-to-pad pinch of thumb and index, the index only slightly curled"),
    ("10_Power_Disk",
     (-0.3, 0.45, 0.5), (0.0, 0.45, 0.5), (-0.3, 0.45, 0.5), (0.4, -0.3, 0.45, 0.5),
     (0.2, 1.2, 0.15, 0.2, 0.2),
     _contacts("palm", "ffdistal", "mfdistal", "rfdistal", "lfdistal", "thdistal"),
     PALM_SIDE, 1.0, "a disk pressed into the palm by spread, curled fingers and a widely abducted thumb"),
    ("11_Power_Sphere",
     (-0.15, 0.6, 0.55), (0.0, 0.6, 0.55), (-0.15, 0.6, 0.55), (0.35, -0.15, 0.6, 0.55),
     (0.45, 1.15, 0.1, 0.3, 0.3),
     _contacts("palm", "ffmiddle", "ffdistal", "mfdistal", "rfdistal", "lfdistal", "thdistal"),
     PALM_SIDE, 1.0, "a ball in the palm, fingers spread and curled around it, thumb opposed"),
    ("12_Precision_Disk",
     (-0.3, 0.75, 0.3), (0.0, 0.75, 0.3), (-0.3, 0.75, 0.3), (0.35, -0.3, 0.75, 0.3),
     (0.35, 1.2, 0.1, 0.0, 0.1),
     _contacts("ffdistal", "mfdistal", "rfdistal", "lfdistal", "thdistal"),
     FINGERTIPS, 1.0, "fingertips spread around the rim of a disk, thumb opposite, palm clear"),
    ("13_Precision_Sphere",
     (-0.2, 0.85, 0.4), (0.0, 0.85, 0.4), (-0.2, 0.85, 0.4), (0.4, -0.2, 0.85, 0.4),
     (0.6, 1.1, 0.1, 0.1, 0.2),
     _contacts("ffdistal", "mfdistal", "rfdistal", "lfdistal", "thdistal"),
     FINGERTIPS, 1.0, "fingertips curled around a ball, thumb opposite, palm clear"),
    ("14_Tripod",
     (0.05, 0.95, 0.35), (0.05, 0.95, 0.35), CURLED, CURLED_LF,
     (0.75, 1.05, 0.1, 0.1, 0.25),
     _contacts("ffdistal", "mfdistal", "thdistal"),
     FINGERTIPS, 1.0, "thumb, index and middle tips meet on a small object; ring and little tucked"),
    ("15_Fixed_Hook",
     (0.0, 0.3, 1.2), (0.0, 0.3, 1.2), (0.0, 0.3, 1.2), (0.2, 0.0, 0.3, 1.2),
     (0.0, 0.2, 0.0, 0.3, 0.2),
     _contacts("ffproximal", "ffmiddle", "mfproximal", "mfmiddle", "rfmiddle", "lfmiddle"),
     (0.0, -0.45, 0.9), 0.3, "the curled fingers hook under a handle; the thumb is idle"),
    ("16_Lateral",
     (0.0, 0.9, 0.7), CURLED, CURLED, CURLED_LF,
     (0.3, 0.55, 0.1, 0.4, 0.35),
     _contacts("thdistal", ("ffmiddle", "radial"), ("ffdistal", "radial")),
     (0.55, -0.45, 0.7), 1.0, "a flat object squeezed between the thumb pad and the side of the curled index"),
    ("17_Index_Finger_Extension",
     (0.0, 0.35, 0.1), (0.0, 0.9, 0.8), (0.0, 0.9, 0.8), (0.3, 0.0, 0.9, 0.8),
     (0.65, 1.05, 0.1, 0.35, 0.35),
     _contacts("palm", "ffmiddle", "mfmiddle", "mfdistal", "rfmiddle", "rfdistal", "thdistal"),
     PALM_SIDE, 1.0, "power grip with the index stretched out along the object (a knife handle)"),
    ("18_Extensior_Type",
     (-0.05, 0.25, 0.1), (0.0, 0.25, 0.1), (-0.05, 0.25, 0.1), (0.1, -0.05, 0.25, 0.1),
     (0.9, 1.2, 0.1, 0.1, 0.1),
     _contacts("ffdistal", "mfmiddle", "mfdistal", "rfdistal", "thdistal"),
     (0.0, -0.7, 0.7), 1.0, "a thick flat object between the thumb pad and the pads of straight fingers"),
    ("20_Writing_Tripod",
     (0.05, 0.8, 0.45), (0.15, 0.95, 0.55), CURLED, CURLED_LF,
     (0.75, 1.0, 0.1, 0.15, 0.3),
     _contacts("ffdistal", ("mfdistal", "radial"), "thdistal"),
     FINGERTIPS, 1.0, "a pen held by thumb and index pads, resting on the side of the middle finger"),
    ("22_Parallel_Extension",
     (0.0, 1.1, 0.05), (0.0, 1.1, 0.05), (0.0, 1.1, 0.05), (0.2, 0.0, 1.1, 0.05),
     (0.85, 1.1, 0.1, 0.0, 0.05),
     _contacts("ffdistal", "mfdistal", "rfdistal", "lfdistal", "thdistal"),
     FINGERTIPS, 1.0, "fingers straight but bent at the knuckles, their pads flat against the thumb pad"),
    ("23_Adduction_Grip",
     (-0.3, 0.35, 0.2), (0.0, 0.35, 0.2), CURLED, CURLED_LF,
     (0.0, 0.3, 0.0, 0.4, 0.3),
     _contacts(("ffmiddle", "ulnar"), ("ffproximal", "ulnar"), ("mfmiddle", "radial"), ("mfproximal", "radial")),
     (0.0, -0.6, 0.8), 1.0, "a thin object clamped between the sides of index and middle finger"),
    ("24_Tip_Pinch",
     (0.0, 1.0, 0.75), (0.0, 1.2, 0.9), CURLED, CURLED_LF,
     (0.6, 1.0, 0.1, 0.15, 0.5),
     _contacts("ffdistal", "thdistal"),
     FINGERTIPS, 1.0, "thumb tip against index tip, both curled, for a small object"),
    ("25_Lateral_Tripod",
     (0.0, 0.8, 0.5), (0.1, 1.05, 0.8), CURLED, CURLED_LF,
     (0.6, 0.9, 0.1, 0.3, 0.35),
     _contacts("thdistal", "ffdistal", ("mfdistal", "radial")),
     FINGERTIPS, 1.0, "thumb pad and index tip press the object onto the side of the curled middle finger"),
    ("26_Sphere_4_Finger",
     (-0.15, 0.6, 0.55), (0.0, 0.6, 0.55), (-0.15, 0.6, 0.55), CURLED_LF,
     (0.45, 1.15, 0.1, 0.3, 0.3),
     _contacts("palm", "ffdistal", "mfdistal", "rfdistal", "thdistal"),
     PALM_SIDE, 1.0, "a ball in the palm held by thumb, index, middle and ring; little finger tucked"),
    ("27_Quadpod",
     (-0.05, 0.9, 0.4), (0.0, 0.9, 0.4), (-0.05, 0.9, 0.4), CURLED_LF,
     (0.7, 1.05, 0.1, 0.1, 0.2),
     _contacts("ffdistal", "mfdistal", "rfdistal", "thdistal"),
     FINGERTIPS, 1.0, "thumb, index, middle and ring tips around the object; little finger tucked"),
    ("28_Sphere_3_Finger",
     (-0.1, 0.6, 0.55), (0.0, 0.6, 0.55), CURLED, CURLED_LF,
     (0.45, 1.15, 0.1, 0.3, 0.3),
     _contacts("palm", "ffdistal", "mfdistal", "thdistal"),
     PALM_SIDE, 1.0, "a ball in the palm held by thumb, index and middle; ring and little tucked"),
    ("29_Stick",
     (0.0, 1.0, 0.5), (0.0, 1.0, 0.5), (0.0, 1.1, 0.7), (0.3, 0.0, 1.1, 0.7),
     (0.1, 0.45, 0.1, 0.45, 0.3),
     _contacts("ffmiddle", "mfmiddle", "thdistal"),
     (0.3, -0.6, 0.75), 1.0, "a stick across the curled index and middle, pressed from above by the adducted thumb"),
    ("30_Palmar",
     (0.0, 1.3, 0.35), (0.0, 1.3, 0.35), (0.0, 1.3, 0.35), (0.35, 0.0, 1.3, 0.35),
     (0.0, 0.35, 0.1, 0.45, 0.2),
     _contacts("palm", "ffdistal", "mfdistal", "rfdistal", "lfdistal"),
     PALM_SIDE, 1.0, "a flat object pressed against the palm by the fingertips; thumb adducted"),
    ("31_Ring",
     (0.0, 0.75, 0.8), (0.0, 1.1, 1.0), (0.0, 1.2, 1.1), (0.3, 0.0, 1.2, 1.1),
     (0.7, 1.1, 0.15, 0.45, 0.45),
     _contacts("ffproximal", "ffmiddle", "ffdistal", "thdistal"),
     (0.25, -0.7, 0.65), 1.0, "thumb and index close into a ring around a thin cylinder"),
    ("32_Ventral",
     (0.0, 0.55, 0.2), (0.0, 0.9, 0.6), CURLED, CURLED_LF,
     (0.15, 0.6, 0.1, 0.4, 0.3),
     _contacts("ffproximal", "ffmiddle", "mfmiddle", "thdistal"),
     (0.3, -0.75, 0.6), 1.0, "the object along the underside of index and middle, held there by the thumb pad"),
    ("33_Inferior_Pincer",
     (0.0, 0.85, 0.15), (0.0, 0.6, 0.3), (0.0, 0.6, 0.3), (0.2, 0.0, 0.6, 0.3),
     (0.65, 1.05, 0.15, 0.05, 0.15),
     _contacts("ffmiddle", "ffdistal", "thdistal"),
     FINGERTIPS, 1.0, "the thumb pad against the pad of a nearly straight index"),
)


def _build(row: tuple) -> GraspTemplate:
    name, ff, mf, rf, lf, th, contacts, approach, fc_weight, description = row
    joints = _posture(ff, mf, rf, lf, th)
    return GraspTemplate(grasp_type(name), joints, _open_posture(joints, contacts), contacts, _unit(approach),
                         fc_weight, description)


def _check(templates: Mapping[str, GraspTemplate]) -> None:
    # Cheap invariants, checked at import so a bad table edit fails loudly.
    limits = shadow_joint_limits()
    assert tuple(templates) == tuple(gt.name for gt in g2d_pretrain_types())
    for t in templates.values():
        for q in (t.joints, t.open_joints):
            assert len(q) == len(SHADOW_JOINT_ORDER), t.name
            for name, value in zip(SHADOW_JOINT_ORDER, q, strict=True):
                lo, hi = limits[name]
                assert lo - 1e-9 <= value <= hi + 1e-9, (t.name, name, value)
        assert all(c.link in CONTACT_LINKS for c in t.contacts), t.name


TEMPLATES: Mapping[str, GraspTemplate] = MappingProxyType({row[0]: _build(row) for row in _TABLE})
_check(TEMPLATES)


def grasp_template(key: int | str | GraspType) -> GraspTemplate:
    """The template of a G2D-Pretrain grasp type, by id, name (any spelling ``grasp_type`` accepts) or type.

    Raises:
        UnknownGraspTypeError: for a type that is not one of the 31 of Table 10 (19_Distal and
            21_Tripod_Variation have no template).
    """
    gt = key if isinstance(key, GraspType) else grasp_type(key)
    try:
        return TEMPLATES[gt.name]
    except KeyError:
        raise UnknownGraspTypeError(
            f"grasp type {gt.name} is not in G2D-Pretrain (Table 10) and has no synthesis template"
        ) from None


def power_types() -> tuple[str, ...]:
    """Names of the templated types of the power family."""
    return tuple(name for name, t in TEMPLATES.items() if t.grasp_type.family == "power")
