"""The six tools by name, in the paper's order (appendix A.2)."""

from __future__ import annotations

from typing import Final

from dexcraft_pb.tools.dispenser import DispenserParams
from dexcraft_pb.tools.lighter import LighterParams
from dexcraft_pb.tools.pen import PenParams
from dexcraft_pb.tools.pliers import PliersParams
from dexcraft_pb.tools.spec import ToolParams, ToolSpec
from dexcraft_pb.tools.spray_bottle import SprayBottleParams
from dexcraft_pb.tools.stapler import StaplerParams

_PARAM_CLASSES: Final[tuple[type[ToolParams], ...]] = (
    SprayBottleParams,
    LighterParams,
    DispenserParams,
    PliersParams,
    StaplerParams,
    PenParams,
)

TOOL_NAMES: Final[tuple[str, ...]] = tuple(cls.name for cls in _PARAM_CLASSES)


def tool_params(name: str) -> ToolParams:
    """Default parameters of the tool called ``name``; raises ``ValueError`` for an unknown name."""
    for cls in _PARAM_CLASSES:
        if cls.name == name:
            return cls()
    raise ValueError(f"unknown tool {name!r}; known tools: {', '.join(TOOL_NAMES)}")


def resolve_spec(tool: str | ToolParams | ToolSpec) -> ToolSpec:
    """The ``ToolSpec`` of a tool given by name, by parameters or already as a spec."""
    if isinstance(tool, ToolSpec):
        return tool
    if isinstance(tool, str):
        return tool_params(tool).spec()
    return tool.spec()
