"""The 33 grasp types of the GRASP taxonomy (Feix et al., 2016), as Dexonomy names its Shadow-hand templates.

Each Dexonomy grasp file names its template (``tmpl_name``), e.g. ``"1_Large_Diameter"``: the taxonomy
number, an underscore and the type's name with underscores. Dexonomy spells two names its own way and this
module keeps those spellings as the canonical ones, since they are what the files contain:
``"18_Extensior_Type"`` (sic) and ``"19_Distal"``.

``family`` is the taxonomy's coarse power / intermediate / precision column. ``in_g2d_pretrain`` and
``g2d_pretrain_trajectories`` come from the paper's Table 10 (G2D-Pretrain trajectories per type): 31 of the
33 types appear there; 19_Distal and 21_Tripod_Variation do not.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from dexcraft_pb.errors import UnknownNameError

Family = Literal["power", "intermediate", "precision"]


class UnknownGraspTypeError(UnknownNameError, ValueError):
    """Raised for a grasp-type id or template name that is not one of the 33 taxonomy types."""


@dataclass(frozen=True)
class GraspType:
    """One taxonomy grasp type.

    Attributes:
        id: taxonomy number, 1..33.
        name: Dexonomy template name, e.g. ``"1_Large_Diameter"``.
        family: ``"power"``, ``"intermediate"`` or ``"precision"``.
        g2d_pretrain_trajectories: trajectories of this type in the paper's G2D-Pretrain (Table 10); 0 when
            the type is not in the table.
    """

    id: int
    name: str
    family: Family
    g2d_pretrain_trajectories: int

    @property
    def label(self) -> str:
        """Human-readable name without the number, e.g. ``"Large Diameter"``."""
        return self.name.split("_", 1)[1].replace("_", " ")

    @property
    def in_g2d_pretrain(self) -> bool:
        """Whether the paper's Table 10 lists this type."""
        return self.g2d_pretrain_trajectories > 0


# (id, Dexonomy name, family, Table 10 count). A tuple of frozen records: read-only module data.
GRASP_TYPES: tuple[GraspType, ...] = tuple(
    GraspType(*row)
    for row in (
        (1, "1_Large_Diameter", "power", 37003),
        (2, "2_Small_Diameter", "power", 15176),
        (3, "3_Medium_Wrap", "power", 16453),
        (4, "4_Adducted_Thumb", "power", 4293),
        (5, "5_Light_Tool", "power", 3783),
        (6, "6_Prismatic_4_Finger", "precision", 2970),
        (7, "7_Prismatic_3_Finger", "precision", 3323),
        (8, "8_Prismatic_2_Finger", "precision", 2585),
        (9, "9_Palmar_Pinch", "precision", 1428),
        (10, "10_Power_Disk", "power", 459),
        (11, "11_Power_Sphere", "power", 23707),
        (12, "12_Precision_Disk", "precision", 22407),
        (13, "13_Precision_Sphere", "precision", 18850),
        (14, "14_Tripod", "precision", 5186),
        (15, "15_Fixed_Hook", "power", 11487),
        (16, "16_Lateral", "intermediate", 1511),
        (17, "17_Index_Finger_Extension", "power", 12159),
        (18, "18_Extensior_Type", "power", 11590),
        (19, "19_Distal", "power", 0),
        (20, "20_Writing_Tripod", "precision", 5669),
        (21, "21_Tripod_Variation", "intermediate", 0),
        (22, "22_Parallel_Extension", "precision", 11458),
        (23, "23_Adduction_Grip", "intermediate", 2342),
        (24, "24_Tip_Pinch", "precision", 6382),
        (25, "25_Lateral_Tripod", "intermediate", 6801),
        (26, "26_Sphere_4_Finger", "power", 17516),
        (27, "27_Quadpod", "precision", 423),
        (28, "28_Sphere_3_Finger", "power", 24354),
        (29, "29_Stick", "intermediate", 21628),
        (30, "30_Palmar", "power", 20887),
        (31, "31_Ring", "power", 15018),
        (32, "32_Ventral", "intermediate", 17410),
        (33, "33_Inferior_Pincer", "precision", 11419),
    )
)

# Other spellings seen for the same types (the taxonomy's own, and "_Type" suffixed forms), lower case.
_ALIASES: tuple[tuple[str, int], ...] = (
    ("extension_type", 18),
    ("distal_type", 19),
)


def _normalise(text: str) -> str:
    return re.sub(r"[\s\-]+", "_", text.strip()).lower()


def grasp_type(key: int | str) -> GraspType:
    """The grasp type for an id (1..33) or a name.

    Names match case-insensitively with or without the number prefix (``"1_Large_Diameter"``,
    ``"large_diameter"``, ``"Large Diameter"``); a number prefix must agree with the name.

    Raises:
        UnknownGraspTypeError: for anything else.
    """
    if isinstance(key, bool) or not isinstance(key, int | str):
        raise UnknownGraspTypeError(f"grasp type must be an int id or a template name, got {key!r}")
    if isinstance(key, int):
        if 1 <= key <= len(GRASP_TYPES):
            return GRASP_TYPES[key - 1]
        raise UnknownGraspTypeError(f"unknown grasp type id {key} (valid ids are 1..{len(GRASP_TYPES)})")
    text = _normalise(key)
    match = re.fullmatch(r"(\d+)_(.+)", text)
    number, bare = (int(match.group(1)), match.group(2)) if match else (None, text)
    found: GraspType | None = None
    for gt in GRASP_TYPES:
        if _normalise(gt.name.split("_", 1)[1]) == bare:
            found = gt
            break
    if found is None:
        for alias, type_id in _ALIASES:
            if alias == bare:
                found = GRASP_TYPES[type_id - 1]
                break
    if found is None or (number is not None and number != found.id):
        raise UnknownGraspTypeError(
            f"unknown grasp template name {key!r}: expected one of the 33 GRASP-taxonomy types "
            f"such as '1_Large_Diameter' (see dexcraft_pb.pretrain.grasp_types.GRASP_TYPES)"
        )
    return found


# How the synthesizer source picks grasp types: cycling through the 31 (uniform) or with Table 10's counts.
TYPE_WEIGHTS: tuple[str, ...] = ("uniform", "paper")


def g2d_pretrain_types() -> tuple[GraspType, ...]:
    """The 31 types the paper's Table 10 lists, in id order."""
    return tuple(gt for gt in GRASP_TYPES if gt.in_g2d_pretrain)


def types_in_family(family: Family) -> tuple[GraspType, ...]:
    """All types of one family, in id order."""
    if family not in ("power", "intermediate", "precision"):
        raise ValueError(f"unknown grasp family {family!r}: expected power, intermediate or precision")
    return tuple(gt for gt in GRASP_TYPES if gt.family == family)
