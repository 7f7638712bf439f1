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
import queue
import time
from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from dexcraft_pb.episodes import ClosestApproach, Episode, EpisodeOutcome, FrameRecorder, Recorder, run_episode
from dexcraft_pb.errors import DexcraftError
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
    if frames is not None and video is not None:
        frames.extend(video.frames)
    return _result(outcome, closest)


def _result(outcome: EpisodeOutcome, closest: ClosestApproach) -> dict[str, Any]:
    """An episode's record in ``eval_info.json``."""
    position, rotation_deg = closest.errors()
    return {"seed": outcome.seed, "success": outcome.success, "furthest_stage": outcome.furthest_stage,
            "stages": outcome.stages, "length": outcome.length, "fail_reason": outcome.fail_reason,
            "sum_reward": float(np.sum(outcome.rewards)), "max_reward": float(np.max(outcome.rewards)),
            "closest_position_error": position, "closest_rotation_error_deg": rotation_deg}


def _median(values: Any) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.median(kept)) if kept else None


def _aggregate(results: list[dict[str, Any]], elapsed: float, resumed: int) -> dict[str, Any]:
    n = len(results)
    k = sum(r["success"] for r in results)
    lo, hi = wilson_interval(k, n)
    return {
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
        # wall time of this call; episodes taken over from an interrupted evaluation are not in it
        "eval_s": round(elapsed, 2),
        "eval_ep_s": round(elapsed / max(n - resumed, 1), 3),
        "resumed_episodes": resumed,
    }


def evaluate(task: str, factory: PolicyFactory, episodes: int, seed: int = 0, workers: int = 1,
             out_dir: str | Path | None = None, n_videos: int = 2,
             meta: dict[str, Any] | None = None, obs_mode: str = "state",
             max_episode_steps: int | None = None, batch_envs: int = 1, progress: bool = False,
             only_seeds: Collection[int] | None = None, ray: str | None = None) -> dict[str, Any]:
    """Run ``episodes`` seeded episodes with ``workers`` processes; returns (and writes) the eval info.

    ``only_seeds``: evaluate only the seeds of ``seed .. seed + episodes - 1`` in this set (the oracle's
    demonstrations exist only for the seeds its expert solved); ``skipped_seeds`` in the info counts the rest.
    With ``ray`` (a cluster address, or ``"auto"``) the ``workers`` chunks of seeds run as Ray tasks instead
    (``learning.eval.ray_eval``); every result comes back to this process, which writes the folder as here.

    Each worker steps ``batch_envs`` environments together; a policy with ``act_batch`` (the hierarchical
    methods) then plans all of them in one call (``HierarchicalPolicy``), others act one by one. An episode's
    result depends on its seed and ``batch_envs`` only, never on the worker count or its neighbours.

    With ``out_dir`` every finished episode goes to ``episodes.jsonl`` at once, so a rerun of the same
    evaluation after a kill resumes: finished episodes are read back, never rerun. The folder is locked while
    the evaluation runs (``dexcraft_pb.io.FolderLock``): a second evaluation into it waits for this one. A
    video or ``eval_info.json`` that cannot be written raises ``OutputError``.
    """
    if batch_envs < 1:
        raise ValueError(f"batch_envs must be at least 1, got {batch_envs}")
    with writing_folder(out_dir) if out_dir is not None else contextlib.nullcontext():
        seeds = [s for s in range(seed, seed + episodes) if only_seeds is None or s in only_seeds]
        if not seeds:
            raise DexcraftError(f"none of the seeds {seed}..{seed + episodes - 1} is among the seeds to evaluate")
        env_kwargs = {"obs_mode": obs_mode, **({"max_episode_steps": max_episode_steps} if max_episode_steps else {})}
        # what an episode's result depends on (the number of episodes and the first seed do not matter)
        identity = {"task": task, "meta": meta or {}, "env": env_kwargs, "batch_envs": batch_envs}
        journal = EpisodeJournal(Path(out_dir) / JOURNAL_NAME, identity) if out_dir is not None else None
        done = {r["seed"]: r for r in journal.read() if r["seed"] in set(seeds)} if journal is not None else {}
        todo = [s for s in seeds if s not in done]
        video_dir = str(Path(out_dir) / "videos") if out_dir is not None and n_videos > 0 else None
        video_seeds = set(seeds[:n_videos]) if video_dir else set()
        # The bar appears with the first finished episode: a policy that fails to load leaves one error line only.
        bar: list[Any] = []
        new: list[dict[str, Any]] = []

        def finished(result: dict[str, Any]) -> None:
            if journal is not None:
                journal.append(result)
            new.append(result)
            if progress and not bar:
                bar.append(_progress_bar(len(seeds), done.values()))
            if bar:
                _advance(bar[0], [*done.values(), *new])

        start = time.perf_counter()
        try:
            if ray is None:
                _run_all(task, factory, todo, workers, video_dir, video_seeds, env_kwargs, batch_envs, finished)
            else:
                from learning.eval.ray_eval import ray_run_all

                ray_run_all(ray, task, factory, _chunks(todo, workers), video_dir, video_seeds, env_kwargs,
                            batch_envs, finished)
        finally:
            if bar:
                bar[0].close()
        elapsed = time.perf_counter() - start
        results = sorted([*done.values(), *new], key=lambda r: r["seed"])
        info = {
            "task": task,
            "seeds": seeds,
            **(meta or {}),
            "batch_envs": batch_envs,
            **({"skipped_seeds": episodes - len(seeds)} if only_seeds is not None else {}),
            "per_episode": [{"episode_ix": i, **r} for i, r in enumerate(results)],
            "aggregated": _aggregate(results, elapsed, len(done)),
            "video_paths": [r["video"] for r in results if "video" in r],
        }
        if out_dir is not None:
            write_atomic(Path(out_dir) / "eval_info.json", json.dumps(info, indent=2) + "\n")
        return info


JOURNAL_NAME = "episodes.jsonl"


class EpisodeJournal:
    """The finished episodes of one evaluation, one JSON line each after a line with what they depend on.

    A journal of another evaluation (another run, options or batch size) is started over. A line a kill cut
    short is dropped: that episode runs again.
    """

    def __init__(self, path: Path, identity: dict[str, Any]) -> None:
        self.path = path
        self.identity = json.loads(json.dumps(identity))
        self.kept: list[dict[str, Any]] | None = [{"identity": self.identity}]

    def read(self) -> list[dict[str, Any]]:
        """The episodes already finished (none for a journal of another evaluation); writes nothing."""
        lines = self.path.read_text().splitlines() if self.path.is_file() else []
        records = []
        for line in lines:
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError:
                break  # the line being written when the evaluation was killed, and anything after it
        if not records or records[0] != {"identity": self.identity}:
            records = [{"identity": self.identity}]
        self.kept = records
        return records[1:]

    def append(self, result: dict[str, Any]) -> None:
        try:
            if self.kept is not None:  # the first new episode: rewrite what was kept, so no torn line precedes it
                write_atomic(self.path, "".join(json.dumps(r) + "\n" for r in self.kept))
                self.kept = None
            with self.path.open("a") as f:
                f.write(json.dumps(result) + "\n")
                f.flush()
                os.fsync(f.fileno())
        except OSError as err:
            raise output_error(self.path, err) from None


def _progress_bar(total: int, done: Any) -> Any:
    from tqdm import tqdm

    bar = tqdm(total=total, desc="eval", unit="ep")
    _advance(bar, list(done))
    return bar


def _advance(bar: Any, results: list[dict[str, Any]]) -> None:
    """Move the bar to ``results`` episodes and show the running success rate."""
    bar.update(len(results) - bar.n)
    if results:
        wins = sum(r["success"] for r in results)
        bar.set_postfix(success=f"{wins}/{len(results)} ({100 * wins / len(results):.0f}%)")


def _run_all(task: str, factory: PolicyFactory, seeds: list[int], workers: int, video_dir: str | None,
             video_seeds: set[int], env_kwargs: dict[str, Any], batch_envs: int,
             finished: Callable[[dict[str, Any]], None]) -> None:
    """Every episode of ``seeds``, each handed to ``finished`` as it ends (in the order episodes end)."""
    if not seeds:
        return
    chunks = _chunks(seeds, workers)
    workers = len(chunks)
    jobs = [(task, factory, chunk, video_dir, video_seeds & set(chunk), env_kwargs, batch_envs) for chunk in chunks]
    if workers == 1:
        _run_seeds(*jobs[0], finished)
        return
    context = mp.get_context("spawn")
    results = context.Queue()
    processes = [context.Process(target=_worker, args=(job, results, os.getpid()), daemon=True) for job in jobs]
    for process in processes:
        process.start()
    try:
        running = len(processes)
        while running:
            try:
                kind, payload = results.get(timeout=1.0)
            except queue.Empty:
                if any(p.exitcode not in (None, 0) for p in processes):
                    raise RuntimeError("an evaluation worker died") from None
                continue
            if kind == "result":
                finished(payload)
            elif kind == "done":
                running -= 1
            elif kind == "user_error":
                raise DexcraftError(payload)
            else:
                raise RuntimeError(f"an evaluation worker failed:\n{payload}")
    finally:
        for process in processes:
            if process.is_alive():
                process.terminate()
            process.join()


def _chunks(seeds: list[int], workers: int) -> list[list[int]]:
    """Round-robin split into at most ``workers`` chunks; the first n_videos seeds record GIFs (in whichever
    worker runs them)."""
    workers = max(1, min(workers, len(seeds)))
    return [seeds[i::workers] for i in range(workers)] if seeds else []


def _worker(job: tuple[Any, ...], results: Any, parent: int) -> None:
    exit_with_parent(parent)
    try:
        _run_seeds(*job, lambda result: results.put(("result", result)))
    except DexcraftError as err:
        results.put(("user_error", str(err)))
    except Exception:
        import traceback

        results.put(("error", traceback.format_exc()))
    else:
        results.put(("done", None))


class _Slot:
    """One of a worker's environments and the episode running in it."""

    def __init__(self, env: Any, policy: Any) -> None:
        self.env, self.policy = env, policy
        self.episode: Episode | None = None
        self.state: Any = None
        self.closest = ClosestApproach()
        self.video: FrameRecorder | None = None


def _run_seeds(task: str, factory: PolicyFactory, seeds: list[int], video_dir: str | None, video_seeds: set[int],
               env_kwargs: dict[str, Any], batch_envs: int, finished: Callable[[dict[str, Any]], None]) -> None:
    """``seeds`` on ``batch_envs`` environments stepped together, each result handed to ``finished``."""
    for result in episode_stream(task, factory, seeds, video_dir, video_seeds, env_kwargs, batch_envs):
        finished(result)


def episode_stream(task: str, factory: PolicyFactory, seeds: list[int], video_dir: str | None,
                   video_seeds: set[int], env_kwargs: dict[str, Any], batch_envs: int) -> Iterator[dict[str, Any]]:
    """The results of ``seeds`` on ``batch_envs`` environments stepped together (episodes start as slots free
    up), each as its episode ends."""
    import torch

    torch.set_num_threads(1)
    pending = list(reversed(seeds))
    with contextlib.ExitStack() as stack:
        envs = [stack.enter_context(make(task, **env_kwargs)) for _ in range(min(batch_envs, len(seeds)))]
        shared = factory(envs[0])
        batched = hasattr(shared, "act_batch")
        slots = [_Slot(env, shared if batched or i == 0 else factory(env)) for i, env in enumerate(envs)]
        # A batched policy plans every `period` steps; episodes start on that beat so their plans coincide.
        period = getattr(shared, "execute_steps", 1) if batched else 1
        step = 0
        while pending or any(slot.episode is not None for slot in slots):
            if step % period == 0:
                for slot in slots:
                    if slot.episode is None and pending:
                        _start(slot, pending.pop(), video_seeds, batched)
            active = [slot for slot in slots if slot.episode is not None]
            if batched:
                actions = shared.act_batch([s.state for s in active], [s.episode.obs for s in active],
                                           [s.episode.info for s in active], rows=batch_envs)
            else:
                actions = [s.policy.act(s.episode.obs, s.episode.info) for s in active]
            for slot, action in zip(active, actions, strict=True):
                if slot.episode.step(action):
                    yield _finish(slot, video_dir)
            step += 1


def _start(slot: _Slot, seed: int, video_seeds: set[int], batched: bool) -> None:
    slot.closest = ClosestApproach()
    slot.video = FrameRecorder(every=2, first=True) if seed in video_seeds else None
    recorders: list[Recorder] = [slot.closest] if slot.video is None else [slot.closest, slot.video]
    slot.episode = Episode(slot.env, seed, recorders)
    if batched:
        slot.state = slot.policy.new_episode(seed)
    else:
        slot.policy.reset(seed)


def _finish(slot: _Slot, video_dir: str | None) -> dict[str, Any]:
    assert slot.episode is not None
    outcome = slot.episode.finish()
    slot.episode, slot.state = None, None
    result = _result(outcome, slot.closest)
    if slot.video is not None and video_dir is not None:
        path = Path(video_dir) / f"eval_episode_{outcome.seed}.gif"
        try:
            write_gif(slot.video.frames, path)
        except OSError as err:  # a full disk: no half-written GIF stays behind
            path.unlink(missing_ok=True)
            raise output_error(path, err) from None
        result["video"] = str(path)
    return result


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
