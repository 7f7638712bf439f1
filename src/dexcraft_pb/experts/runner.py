"""Run an expert for many seeded episodes and aggregate success and stage rates (``dexcraft expert``)."""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from typing import Any

import numpy as np

from dexcraft_pb.episodes import Recorder, run_episode
from dexcraft_pb.experts.base import ScriptedExpert
from dexcraft_pb.keys import STAGE_RATE_NAMES
from dexcraft_pb.registration import make
from dexcraft_pb.tasks.base import DexToolTask


class ExpertAgent:
    """A scripted expert behind the ``episodes.Agent`` interface: it plans afresh at every episode's reset."""

    def __init__(self, expert: ScriptedExpert) -> None:
        self.expert = expert

    def reset(self, seed: int | None = None) -> None:
        self.expert.reset()

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        return self.expert.act(obs, info)


def run_expert_episode(env: DexToolTask, expert: ScriptedExpert, seed: int,
                       recorders: Sequence[Recorder] = ()) -> dict[str, Any]:
    """One episode from ``seed``; returns success, the stages reached, length and failure reason."""
    outcome = run_episode(env, ExpertAgent(expert), seed, recorders)
    return {"seed": seed, "success": outcome.success, "length": outcome.length, "stages": outcome.stages,
            "fail_reason": outcome.fail_reason}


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
            results.append(run_expert_episode(env, expert, s))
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
        "stage_rates": {k: float(np.mean([r["stages"][k] for r in results])) for k in STAGE_RATE_NAMES},
        "mean_length": float(statistics.mean(r["length"] for r in results)),
        "failure_reasons": reasons,
        "per_episode": results,
    }
