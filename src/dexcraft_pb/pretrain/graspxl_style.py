"""The ``graspxl-style`` grasp source: the built-in synthesizer run the way GraspXL makes its diversity (not GraspXL).

The paper (§6.2 Q3, appendix C.3) contrasts the two pretraining sources: G2D-Pretrain's diversity comes from
the 31 GRASP-taxonomy types; GraspXL's "is primarily induced through sampled motion objectives such as
graspable regions and approach directions" over approach-and-grasp motions. This source reproduces that
difference offline, on the same synthesizer, objects and physics filter as ``synth``:

- grasp types: only the power grasps in :data:`POWER_TYPES` (cycled per task; 3 is coprime with the 8 object
  kinds, so every kind meets every type once in 24 tasks);
- graspable regions: a surface point drawn uniformly by area per candidate (as ``synth``);
- approach directions: drawn uniformly from the cap of :data:`APPROACH_CONE` about the inward surface normal at
  that point (``SynthConfig.approach_cone``), where ``synth`` approaches along the normal itself.

It is an ablation source with the same trajectory format and count (``--num``) as the G2D set it is compared
with; the real GraspXL data go through :mod:`dexcraft_pb.pretrain.graspxl` instead.

The measure of approach spread: :func:`face_normal_angles` (on a box, the angle between each grasp's approach
direction and the nearest face normal, 0 to 54.7 degrees). Measured on one 7 cm box, one 16-candidate batch per
type (seed 3): synth 17.5-25.6 degrees mean, graspxl-style 37.0-40.8 (Large Diameter, Medium Wrap, Power Sphere).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from dexcraft_pb.pretrain.grasp_record import GraspRecord
from dexcraft_pb.pretrain.synth import SynthConfig
from dexcraft_pb.pretrain.templates import grasp_template

SOURCE = "graspxl-style"
# Power grasps that an Allegro-style approach-and-wrap covers (GRASP taxonomy, Dexonomy names).
POWER_TYPES: tuple[str, ...] = ("1_Large_Diameter", "3_Medium_Wrap", "11_Power_Sphere")
APPROACH_CONE = math.radians(60.0)


def task_type(task: int) -> str:
    """The grasp type of synthesizer task ``task`` (the power types, cycled)."""
    return POWER_TYPES[task % len(POWER_TYPES)]


def synth_config() -> SynthConfig:
    """The synthesizer settings of one task: ``synth``'s, with approach directions drawn from the cap."""
    return SynthConfig(max_rounds=1, approach_cone=APPROACH_CONE)


def approach_directions(records: Sequence[GraspRecord]) -> np.ndarray:
    """(N, 3) unit approach directions (hand toward object) of grasps, in their object's frame."""
    out = []
    for record in records:
        approach = np.asarray(grasp_template(record.grasp_type_name).approach)
        hand = Rotation.from_quat(np.reshape(record.grasp.root_quat_xyzw, (-1, 4))[0])
        obj = Rotation.from_quat(record.object_quat_xyzw)
        out.append((obj.inv() * hand).apply(approach))
    return np.asarray(out).reshape(-1, 3)


def face_normal_angles(directions: np.ndarray) -> np.ndarray:
    """Degrees between each direction and the nearest face normal of an axis-aligned box (its object frame)."""
    d = np.asarray(directions, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.abs(d).max(axis=1), -1.0, 1.0)))
