"""The six DexCraft tasks; importing this package registers them (``dexcraft_pb.registration.make``)."""

import importlib

from dexcraft_pb.tasks.base import DexToolTask

# Paper order (appendix A.2); importing a module registers its task.
TASK_NAMES = ("spray_bottle", "lighter", "dispenser", "pliers", "stapler", "pen")
for _name in TASK_NAMES:
    importlib.import_module(f"dexcraft_pb.tasks.{_name}")

__all__ = ["TASK_NAMES", "DexToolTask"]
