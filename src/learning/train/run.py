"""``dexcraft train <level> --method M``: train one level of any registered method on a demo dataset.

One path for every method and level: open and check the demos, build the level's config from its preset and
the caller's overrides, draw batches the way the policy says (``make_sampler``), fit what it derives from the
data (``prepare``), and hand model + sampler + the preset's training schedule to the one trainer.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import torch

from dexcraft_pb.demos.dataset import subgoal_rule
from dexcraft_pb.errors import DexcraftError
from learning.checkpoints import checkpoint_meta, checkpoint_path, load_checkpoint
from learning.data.demos import open_demos
from learning.policies.registry import DEFAULT_METHOD, get_method
from learning.train.distributed import check_batch_split, launched_ranks
from learning.train.trainer import seed_everything, train


def level_policy(method: str, level: str) -> type:
    """The policy model class that trains ``level`` of ``method``, or one clear error."""
    spec = get_method(method)
    if level not in spec.levels:
        raise DexcraftError(f"method {method!r} has no {level!r} level; its levels: {', '.join(spec.levels)}")
    return spec.levels[level]


def level_config(policy_class: type, preset: str = "laptop", overrides: dict[str, Any] | None = None) -> Any:
    """The level's config for ``preset`` with ``overrides`` (config field -> value; None means "not given")."""
    fields = {f.name for f in dataclasses.fields(policy_class.config_class)}
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    unknown = sorted(set(given) - fields)
    if unknown:
        raise DexcraftError(f"the {policy_class.kind} level has no option {', '.join(unknown)}")
    return policy_class.config_class(preset=preset, **given)


def train_level(task: str, demos: str | Path, out: str | Path, level: str, method: str = DEFAULT_METHOD,
                preset: str = "laptop", steps: int | None = None, batch_size: int | None = None, seed: int = 0,
                progress: bool = True, stop_after: int | None = None,
                overrides: dict[str, Any] | None = None,
                init_from: dict[str, Any] | None = None, device: str | torch.device = "cpu",
                amp: str = "off", num_demos: int | None = None) -> dict[str, Any]:
    """Train (or resume) ``level`` of ``method`` into the run folder ``out``; returns the trainer's summary.

    ``steps`` / ``batch_size``: None takes the preset's. ``overrides``: config fields of that level (e.g.
    ``goal_noise``, ``scene_points``); a field the level does not have is an error, a None value is ignored.
    ``init_from``: keyword arguments of the policy's ``initialise_from`` (e.g. ``run``, ``transfer``), called
    after ``prepare``; what it returns (where the weights came from) is kept in the run's meta as ``init_from``.
    ``device``, ``amp``: where and in what precision the trainer runs (``learning.train.trainer.train``).
    ``num_demos``: train on the set's first ``num_demos`` trajectories only (None: all); the meta's ``num_demos``
    is the count trained on, and resuming with another count is refused.
    """
    policy_class = level_policy(method, level)
    if policy_class.fine_tunes and init_from is None:
        raise DexcraftError(f"the {level} level of method {method!r} fine-tunes a pretraining run: give "
                            "--init-from RUN (`dexcraft pretrain` makes one)")
    dataset = open_demos(demos, task, required_keys=policy_class.required_keys, num_demos=num_demos)
    refuse_another_demo_count(out, len(dataset))
    seed_everything(seed)  # the weights below are drawn from this seed
    config = level_config(policy_class, preset, overrides)
    refuse_another_policy_config(out, config)
    training = config.training.for_run(steps, batch_size, seed)
    check_batch_split(training.batch_size, launched_ranks())  # under torchrun: before the data is loaded
    sampler = policy_class.make_sampler(dataset, config, training.batch_size)
    policy = policy_class(config)
    policy.prepare(sampler)
    meta = {"name": f"train {level} {task}", "kind": policy_class.kind, "method": method, "task": task,
            "demos": str(demos), "num_demos": len(dataset), "subgoals": subgoal_rule(dataset.meta),
            "policy_config": config.to_dict(), "batch_size": training.batch_size}
    if init_from is not None:
        meta["init_from"] = initialise_level(policy, method, level, out, init_from)
    summary = train(policy, sampler.sample, training, out, run_meta=meta, progress=progress, stop_after=stop_after,
                    device=device, amp=amp)
    summary["samples_per_s"] = round(summary["steps_per_s"] * training.batch_size, 1)
    return summary


def initialise_level(policy: Any, method: str, level: str, out: str | Path, init_from: dict[str, Any]) -> Any:
    """Load pretrained weights into a fresh ``policy`` (``--init-from``); a resumed run must name the same."""
    initialise = getattr(policy, "initialise_from", None)
    if initialise is None:
        raise DexcraftError(f"the {level} level of method {method!r} cannot be initialised from a run (--init-from)")
    record = initialise(**init_from)
    checkpoint = checkpoint_path(out)
    if checkpoint.exists():
        saved = checkpoint_meta(load_checkpoint(checkpoint)).get("init_from")
        if saved != record:
            raise DexcraftError(f"{out}: holds a run initialised from something else; use a new --out")
    return record


def refuse_another_policy_config(out: str | Path, policy_config: Any) -> None:
    """Resuming must not change the policy (``--goal-noise``, ``--scene-points`` and the like); runs saved before
    a field existed compare with that field's default."""
    checkpoint = checkpoint_path(out)
    if not checkpoint.exists():
        return
    saved = checkpoint_meta(load_checkpoint(checkpoint)).get("policy_config")
    if saved is not None and type(policy_config).from_dict(saved).to_dict() != policy_config.to_dict():
        raise DexcraftError(f"{out}: holds a run with another policy config; use a new --out")


def refuse_another_demo_count(out: str | Path, num_demos: int) -> None:
    """Resuming must train on as many demos as the run started with (``--num-demos``, or a set that grew)."""
    checkpoint = checkpoint_path(out)
    if not checkpoint.exists():
        return
    saved = checkpoint_meta(load_checkpoint(checkpoint)).get("num_demos")
    if saved is not None and saved != num_demos:
        raise DexcraftError(f"{out}: holds a run trained on {saved} demos, not {num_demos}; use a new --out")
