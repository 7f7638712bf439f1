"""Task registry: ``@register_task(name, max_episode_steps)`` on a task class, ``make(name, **kwargs)`` to build it."""

from __future__ import annotations

import importlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from dexcraft_pb.errors import DexcraftError, UnknownNameError

T = TypeVar("T")

# The six DexCraft tasks in paper order (appendix A.2): ``dexcraft_pb.tasks`` imports one module per name, and the
# command line parses task names from here without importing the simulator. A new task is its module plus its name.
TASK_NAMES = ("spray_bottle", "lighter", "dispenser", "pliers", "stapler", "pen")


@dataclass(frozen=True)
class TaskEntry:
    name: str
    cls: type
    max_episode_steps: int


class TaskRegistry:
    """Name -> task class. One instance lives in ``dexcraft_pb.tasks`` (filled when that package imports)."""

    def __init__(self) -> None:
        self._entries: dict[str, TaskEntry] = {}

    def register(self, name: str, max_episode_steps: int) -> Callable[[type[T]], type[T]]:
        def decorator(cls: type[T]) -> type[T]:
            if name in self._entries:
                raise ValueError(f"task {name!r} is registered twice")
            self._entries[name] = TaskEntry(name, cls, max_episode_steps)
            cls.task_name = name  # type: ignore[attr-defined]
            cls.max_episode_steps = max_episode_steps  # type: ignore[attr-defined]
            return cls

        return decorator

    def names(self) -> tuple[str, ...]:
        return tuple(self._entries)

    def entry(self, name: str) -> TaskEntry:
        if name not in self._entries:
            raise UnknownNameError(f"unknown task {name!r}; tasks: {', '.join(self._entries)}")
        return self._entries[name]


REGISTRY = TaskRegistry()


def register_task(name: str, max_episode_steps: int) -> Callable[[type[T]], type[T]]:
    return REGISTRY.register(name, max_episode_steps)


def task_names() -> tuple[str, ...]:
    importlib.import_module("dexcraft_pb.tasks")
    return REGISTRY.names()


def make(name: str, **kwargs: Any) -> Any:
    """A new task env. Keyword arguments must be JSON-serializable, so a run's config can always be saved."""
    importlib.import_module("dexcraft_pb.tasks")
    entry = REGISTRY.entry(name)
    try:
        json.dumps(kwargs)
    except TypeError as err:
        raise DexcraftError(f"task options must be JSON-serializable: {err}") from None
    return entry.cls(**kwargs)
