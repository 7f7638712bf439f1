"""The six DexCraft tasks; importing this package registers them (``dexcraft_pb.registration.make``)."""

import importlib

from dexcraft_pb.registration import TASK_NAMES
from dexcraft_pb.tasks.base import DexToolTask

# Importing a task's module registers it.
for _name in TASK_NAMES:
    importlib.import_module(f"dexcraft_pb.tasks.{_name}")

__all__ = ["TASK_NAMES", "DexToolTask"]
