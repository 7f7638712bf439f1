"""Run an expert for many seeded episodes and aggregate success and stage rates (``dexcraft expert``)."""

from __future__ import annotations

import statistics
from collections.abc import Callable
from typing import Any

import numpy as np

from dexcraft_pb.experts.base import ScriptedExpert
from dexcraft_pb.registration import make
from dexcraft_pb.tasks.base import DexToolTask


def run_episode(env: DexToolTask, expert: ScriptedExpert, seed: int,
                on_step: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """One episode from ``seed``; returns success, furthest stage flags, length and failure reason."""
    obs, info = env.reset(seed=seed)
    expert.reset()
    reached = {"grasp": False, "align": False, "trigger": False}
    steps = 0
    while True:
        action = expert.act(obs, info)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        reached["grasp"] |= info["grasp"]
        reached["align"] |= info["grasp"] and info["align"]
        reached["trigger"] |= info["success"]
        if on_step is not None:
            on_step({"obs": obs, "action": action, "info": info})
        if terminated or truncated:
            break
    reason = info["fail_reason"] or ("" if info["success"] else _furthest_failure(reached))
    return {"seed": seed, "success": bool(info["success"]), "length": steps, "stages": reached,
            "fail_reason": reason}


def _furthest_failure(reached: dict[str, bool]) -> str:
    if not reached["grasp"]:
        return "no_grasp"
    if not reached["align"]:
        return "not_aligned"
    return "not_triggered"


def run_expert(task: str, episodes: int, seed: int = 0, progress: bool = False) -> dict[str, Any]:
    """Aggregate ``episodes`` expert episodes on seeds ``seed .. seed + episodes - 1``."""
    from dexcraft_pb.experts import expert_for

    env = make(task)
    expert = expert_for(task)(env)
    results = []
    iterator = range(seed, seed + episodes)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc=f"expert {task}", unit="ep")
    try:
        for s in iterator:
            results.append(run_episode(env, expert, s))
            if progress:
                iterator.set_postfix(success=f"{np.mean([r['success'] for r in results]):.2f}")
    finally:
        env.close()
    reasons: dict[str, int] = {}
    for r in results:
        if r["fail_reason"]:
            reasons[r["fail_reason"]] = reasons.get(r["fail_reason"], 0) + 1
    return {
        "task": task,
        "episodes": episodes,
        "seed": seed,
        "success_rate": float(np.mean([r["success"] for r in results])),
        "stage_rates": {k: float(np.mean([r["stages"][k] for r in results])) for k in ("grasp", "align", "trigger")},
        "mean_length": float(statistics.mean(r["length"] for r in results)),
        "failure_reasons": reasons,
        "per_episode": results,
    }
