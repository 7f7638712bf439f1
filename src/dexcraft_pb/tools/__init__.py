"""Parametric articulated tools and their fixtures.

Each tool is a frozen parameter dataclass (a variant is ``dataclasses.replace(params, ...)``) with ``build()``
(a primitive-shape ``Robot``) and ``spec()`` (the task-facing ``ToolSpec``). ``load_tool`` puts one into a
PyBullet client with the project's contact settings and its return spring; ``fixtures`` holds the cloth, the
reference markers, the pliers block, the pen stand and the goal ghosts. Conventions are in ``tools/spec.py``.
"""

from dexcraft_pb.tools.dispenser import DispenserParams
from dexcraft_pb.tools.fixtures import (
    Cloth,
    GhostHandle,
    PenStand,
    Placement,
    PliersBlock,
    ReferenceMarker,
    ghost_robot,
    load_fixture,
    load_ghost,
    reference_for,
    support_for,
)
from dexcraft_pb.tools.lighter import LighterParams
from dexcraft_pb.tools.loader import ToolHandle, default_cache_dir, load_robot, load_tool, urdf_file
from dexcraft_pb.tools.pen import PenParams
from dexcraft_pb.tools.pliers import PliersParams
from dexcraft_pb.tools.registry import TOOL_NAMES, resolve_spec, tool_params
from dexcraft_pb.tools.spec import Spring, ToolParams, ToolSpec
from dexcraft_pb.tools.spray_bottle import SprayBottleParams
from dexcraft_pb.tools.stapler import StaplerParams

__all__ = [
    "TOOL_NAMES",
    "Cloth",
    "DispenserParams",
    "GhostHandle",
    "LighterParams",
    "PenParams",
    "PenStand",
    "Placement",
    "PliersBlock",
    "PliersParams",
    "ReferenceMarker",
    "SprayBottleParams",
    "Spring",
    "StaplerParams",
    "ToolHandle",
    "ToolParams",
    "ToolSpec",
    "default_cache_dir",
    "ghost_robot",
    "load_fixture",
    "load_ghost",
    "load_robot",
    "load_tool",
    "reference_for",
    "resolve_spec",
    "support_for",
    "tool_params",
    "urdf_file",
]
