"""Scripted experts, one per task (``expert_for(task)``); they act only through ``env.step(action)``."""

from __future__ import annotations

import importlib

from dexcraft_pb.errors import UnknownNameError

# task name -> "module:Class" inside dexcraft_pb.experts (imported lazily).
_EXPERTS = {
    "spray_bottle": "spray_bottle:SprayBottleExpert",
    "lighter": "lighter:LighterExpert",
    "dispenser": "dispenser:DispenserExpert",
    "pliers": "pliers:PliersExpert",
    "stapler": "stapler:StaplerExpert",
    "pen": "pen:PenExpert",
}


def expert_for(task: str) -> type:
    if task not in _EXPERTS:
        raise UnknownNameError(f"no expert for task {task!r}; tasks: {', '.join(_EXPERTS)}")
    module, cls = _EXPERTS[task].split(":")
    return getattr(importlib.import_module(f"dexcraft_pb.experts.{module}"), cls)
