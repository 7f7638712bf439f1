"""Evaluate a policy on seeded episodes, in parallel worker processes, and write ``eval_info.json``.

A policy is built in each worker by a picklable factory ``factory(env) -> policy`` where the policy has
``reset(episode_seed)`` and ``act(obs, info) -> action (22,)``. Episode ``i`` always uses seed ``seed + i`` and results
are sorted by seed, so the output does not depend on the number of workers.

``eval_info.json`` follows the layout LeRobot users know: ``per_episode`` (one record per episode) and
``aggregated`` with ``pc_success`` (percent), ``stage_rates`` (grasp, align, trigger), ``ci95`` (the Wilson
95% interval of the success rate, in percent), mean rewards and timings; GIFs of the first episodes go to
``videos/`` and are listed in ``video_paths``.
"""

from __future__ import annotations

import contextlib
import json
import math
import multiprocessing as mp
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dexcraft_pb.episodes import ClosestApproach, FrameRecorder, Recorder, run_episode
from dexcraft_pb.experts.runner import ExpertAgent
from dexcraft_pb.io import output_error, write_atomic, writing_folder
from dexcraft_pb.keys import STAGE_RATE_NAMES
from dexcraft_pb.processes import exit_with_parent
from dexcraft_pb.registration import make
from dexcraft_pb.sim.video import write_gif

PolicyFactory = Callable[[Any], Any]


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95% for the default z)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def run_policy_episode(env: Any, policy: Any, seed: int, frames: list[np.ndarray] | None = None) -> dict[str, Any]:
    """One episode of ``policy`` from ``seed`` (``episodes.run_episode``); appends its video frames to ``frames``."""
    closest = ClosestApproach()
    video = FrameRecorder(every=2, first=True) if frames is not None else None
    recorders: list[Recorder] = [closest] if video is None else [closest, video]
    outcome = run_episode(env, policy, seed, recorders)
    if frames is not None:
        frames.extend(video.frames)
    position, rotation_deg = closest.errors()
    return {"seed": seed, "success": outcome.success, "furthest_stage": outcome.furthest_stage,
            "stages": outcome.stages, "length": outcome.length, "fail_reason": outcome.fail_reason,
            "sum_reward": float(np.sum(outcome.rewards)), "max_reward": float(np.max(outcome.rewards)),
            "closest_position_error": position, "closest_rotation_error_deg": rotation_deg}


def _median(values: Any) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.median(kept)) if kept else None


def evaluate(task: str, factory: PolicyFactory, episodes: int, seed: int = 0, workers: int = 1,
             out_dir: str | Path | None = None, n_videos: int = 2,
             meta: dict[str, Any] | None = None, obs_mode: str = "state",
             max_episode_steps: int | None = None) -> dict[str, Any]:
    """Run ``episodes`` seeded episodes with ``workers`` processes; returns (and writes) the eval info.

    ``out_dir`` is locked while the evaluation runs (``dexcraft_pb.io.FolderLock``): a second evaluation into the
    same folder waits for this one. A video or ``eval_info.json`` that cannot be written raises ``OutputError``.
    """
    with writing_folder(out_dir) if out_dir is not None else contextlib.nullcontext():
        seeds = list(range(seed, seed + episodes))
        workers = max(1, min(workers, episodes))
        video_dir = str(Path(out_dir) / "videos") if out_dir is not None and n_videos > 0 else None
        video_seeds = set(seeds[:n_videos]) if video_dir else set()
        # Round-robin split; the first n_videos seeds record GIFs (in whichever worker runs them).
        chunks = [seeds[i::workers] for i in range(workers)]
        env_kwargs = {"obs_mode": obs_mode, **({"max_episode_steps": max_episode_steps} if max_episode_steps else {})}
        jobs = [(task, factory, chunk, video_dir if set(chunk) & video_seeds else None, env_kwargs)
                for chunk in chunks]
        start = time.perf_counter()
        if workers == 1:
            parts = [_run_chunk(jobs[0], video_seeds)]
        else:
            with mp.get_context("spawn").Pool(workers, initializer=exit_with_parent,
                                              initargs=(os.getpid(),)) as pool:
                parts = pool.starmap(_run_chunk, [(job, video_seeds) for job in jobs])
        elapsed = time.perf_counter() - start
        results = sorted((r for part in parts for r in part), key=lambda r: r["seed"])
        n = len(results)
        k = sum(r["success"] for r in results)
        lo, hi = wilson_interval(k, n)
        info = {
            "task": task,
            "seeds": seeds,
            **(meta or {}),
            "per_episode": [{"episode_ix": i, **r} for i, r in enumerate(results)],
            "aggregated": {
                "n_episodes": n,
                "pc_success": 100.0 * k / n,
                "ci95": [100.0 * lo, 100.0 * hi],
                "stage_rates": {s: float(np.mean([r["stages"][s] for r in results])) for s in STAGE_RATE_NAMES},
                "avg_sum_reward": float(np.mean([r["sum_reward"] for r in results])),
                "avg_max_reward": float(np.mean([r["max_reward"] for r in results])),
                "mean_length": float(np.mean([r["length"] for r in results])),
                # medians over the episodes that grasped (None when none did)
                "median_closest_position_error": _median(r["closest_position_error"] for r in results),
                "median_closest_rotation_error_deg": _median(r["closest_rotation_error_deg"] for r in results),
                "eval_s": round(elapsed, 2),
                "eval_ep_s": round(elapsed / n, 3),
            },
            "video_paths": [r["video"] for r in results if "video" in r],
        }
        if out_dir is not None:
            write_atomic(Path(out_dir) / "eval_info.json", json.dumps(info, indent=2) + "\n")
        return info


def _run_chunk(job: tuple[str, PolicyFactory, list[int], str | None, dict[str, Any]],
               video_seeds: set[int]) -> list[dict]:
    task, factory, seeds, video_dir, env_kwargs = job
    import torch

    torch.set_num_threads(1)
    results = []
    with make(task, **env_kwargs) as env:
        policy = factory(env)
        for s in seeds:
            frames: list[np.ndarray] | None = [] if (video_dir and s in video_seeds) else None
            result = run_policy_episode(env, policy, s, frames)
            if frames:
                path = Path(video_dir) / f"eval_episode_{s}.gif"
                try:
                    write_gif(frames, path)
                except OSError as err:  # a full disk: no half-written GIF stays behind
                    path.unlink(missing_ok=True)
                    raise output_error(path, err) from None
                result["video"] = str(path)
            results.append(result)
    return results


class ExpertPolicy(ExpertAgent):
    """The task's scripted expert behind the policy interface (a baseline and a test of the evaluator)."""

    def __init__(self, env: Any) -> None:
        from dexcraft_pb.experts import expert_for

        super().__init__(expert_for(env.task_name)(env))


class ZeroPolicy:
    """Holds still (a baseline that must never succeed)."""

    def __init__(self, env: Any) -> None:
        pass

    def reset(self, episode_seed: int | None = None) -> None:
        pass

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        return np.zeros(22)
