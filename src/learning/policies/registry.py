"""The method registry: every method the command line, tox and the report know, by the name users type.

A method is a package ``learning/policies/<name>/`` whose ``METHOD`` (a :class:`Method`) says which policy
models it trains (one per level, each a :class:`~learning.policies.base.PolicyModel` with its config) and how
it acts in an episode. Adding a method is that package plus one line in ``METHOD_PACKAGES``. Packages are
imported on first use, so listing names (``--help``, argument parsing) imports no torch.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from dexcraft_pb.errors import UnknownNameError

# name -> the package that defines its METHOD (paper row in the package docstring; DESIGN §9 for the names).
METHOD_PACKAGES: dict[str, str] = {
    "hp_scratch": "learning.policies.hp_scratch",
    "hp_pretrain": "learning.policies.hp_pretrain",
    "hp_graspxl": "learning.policies.hp_graspxl",
    "oracle": "learning.policies.oracle",
    "dp3": "learning.policies.dp3",
    "hp_cond5": "learning.policies.hp_cond5",
    "dp": "learning.policies.dp",
    "dp3_pt": "learning.policies.dp3_pt",
}
DEFAULT_METHOD = "hp_scratch"


@dataclass(frozen=True)
class ActOptions:
    """How a trained method acts in evaluation (options a method may ignore).

    seed: the policy's sampling seed (each episode mixes in its own seed).
    subgoal_filter: ``"kalman"`` smooths sub-goals over time (hierarchical methods).
    subgoal_mode: the high level's most likely sub-goal instead of a sampled one.
    execute_steps: actions executed per chunk (None: the low level's n_action).
    demos: a demo folder the method reads at rollout (the oracle's ground-truth sub-goals).
    oracle_rule: when the oracle moves to its next sub-goal (``learning.policies.hierarchical.ORACLE_RULES``).
    device: where the networks run inside each (CPU) evaluation worker: ``"cpu"``, ``"cuda"``, ``"cuda:N"``
        (resolved by ``learning.device.resolve_device``; workers are spawned, so each opens its own CUDA context).
    """

    seed: int = 0
    subgoal_filter: str | None = None
    subgoal_mode: bool = False
    execute_steps: int | None = None
    demos: str | None = None
    oracle_rule: str = "reach"
    device: str = "cpu"


@dataclass(frozen=True)
class Method:
    """Attributes:
    name: what users type (``--method``), tox factors and report rows.
    summary: one line for ``--help``.
    levels: level name -> policy model class; ``dexcraft train <level> --method <name>`` trains it into
        ``RUN/<level>``. A method may reuse another's levels (the oracle runs HP-Scratch's low level).
    actor: ``actor(run, task, options)`` -> a picklable factory ``factory(env) -> policy`` with
        ``reset(episode_seed)`` and ``act(obs, info)``, which ``learning.eval.rollout.evaluate`` runs.
    eval_levels: the levels an evaluation needs trained (default: all of ``levels``).
    obs_mode: the env observation mode (``dexcraft_pb.keys.OBS_MODES``) the actor reads in evaluation.
    """

    name: str
    summary: str
    levels: Mapping[str, type]
    actor: Callable[[str, str, ActOptions], Callable[[Any], Any]]
    eval_levels: tuple[str, ...] = field(default=())
    obs_mode: str = "pointcloud"

    def needed_levels(self) -> tuple[str, ...]:
        return self.eval_levels or tuple(self.levels)


def method_names() -> tuple[str, ...]:
    return tuple(METHOD_PACKAGES)


def register_method(name: str, package: str) -> None:
    """Make the method defined by ``package.METHOD`` known under ``name`` (for methods outside this package)."""
    METHOD_PACKAGES[name] = package


def get_method(name: str) -> Method:
    """The method called ``name``, or one clear error listing the known ones."""
    if name not in METHOD_PACKAGES:
        raise UnknownNameError(f"unknown method {name!r}; methods: {', '.join(METHOD_PACKAGES)}")
    method = importlib.import_module(METHOD_PACKAGES[name]).METHOD
    if method.name != name:
        raise UnknownNameError(f"{METHOD_PACKAGES[name]} defines method {method.name!r}, not {name!r}")
    return method
