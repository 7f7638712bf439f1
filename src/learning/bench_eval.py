"""Evaluation throughput behind ``dexcraft bench eval``: episodes per minute at several ``--batch-envs``.

Times ``learning.eval.rollout.evaluate`` itself (environments, point clouds, both policy levels), on a run the
user names or, without one, on a small run built here (two expert demos, two training steps per level: the
weights do not change the cost of a step, and an untrained policy runs every episode to its length cap).
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dexcraft_pb.benchmarks import machine_info


def _cpu_seconds() -> float:
    """CPU time of this process and of its children that have ended (the evaluation's workers)."""
    import resource

    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def _scratch_run(task: str, root: Path) -> Path:
    """A laptop-preset HP-Scratch run of ``task`` trained two steps on two expert demos."""
    from dexcraft_pb.demos.collect import collect_expert_demos
    from learning.train.run import train_level

    demos = root / "demos"
    collect_expert_demos(task, 2, demos, seed=0, progress=False)
    for level in ("high", "low"):
        train_level(task, demos, root / "run" / level, level, steps=2, batch_size=4, progress=False)
    return root / "run"


def bench_eval(task: str = "pliers", run: str | Path | None = None, method: str = "hp_scratch",
               episodes: int = 8, max_steps: int = 120, batch_envs: Sequence[int] = (1, 8),
               workers: int = 1) -> dict[str, Any]:
    """Episodes per minute of ``episodes`` evaluation episodes (``max_steps`` long at most) per batch size.

    Returns ``settings`` (one entry per batch size: ``batch_envs``, ``episodes_per_min``, ``env_steps_per_s``,
    ``eval_s``, and ``cpu_s`` / ``cpu_episodes_per_min`` by the CPU time of this process and its finished
    workers — the figures to compare on a shared machine, where the clock counts other jobs' time too),
    ``episodes_per_min`` of the last setting and ``speedup`` / ``cpu_speedup`` (last over first).
    """
    from learning.eval.rollout import evaluate
    from learning.policies.registry import ActOptions, get_method

    with tempfile.TemporaryDirectory(prefix="dexcraft-bench-eval-") as tmp:
        run_dir = Path(run) if run is not None else _scratch_run(task, Path(tmp))
        factory = get_method(method).actor(str(run_dir), task, ActOptions())
        settings = []
        for n in batch_envs:
            cpu_before = _cpu_seconds()
            info = evaluate(task, factory, episodes, seed=200_000, workers=workers, obs_mode="pointcloud",
                            max_episode_steps=max_steps, batch_envs=n)
            cpu_s = _cpu_seconds() - cpu_before
            agg = info["aggregated"]
            steps = sum(r["length"] for r in info["per_episode"])
            settings.append({"batch_envs": n, "eval_s": agg["eval_s"], "cpu_s": round(cpu_s, 2),
                             "episodes_per_min": round(60 * episodes / agg["eval_s"], 2),
                             "cpu_episodes_per_min": round(60 * episodes / cpu_s, 2),
                             "env_steps_per_s": round(steps / agg["eval_s"], 1)})
    return {"task": task, "method": method, "episodes": episodes, "max_steps": max_steps, "workers": workers,
            "settings": settings, "episodes_per_min": settings[-1]["episodes_per_min"],
            "speedup": round(settings[-1]["episodes_per_min"] / settings[0]["episodes_per_min"], 2),
            "cpu_speedup": round(settings[-1]["cpu_episodes_per_min"] / settings[0]["cpu_episodes_per_min"], 2),
            "machine": machine_info()}
