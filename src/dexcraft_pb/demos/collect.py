"""Collect demonstrations through the action interface, and replay them.

Episodes run on seeds ``seed, seed+1, ...``; only successful ones are kept (a demonstration is a success).
Every attempted seed is recorded in ``meta.json``, so a killed collection resumes at the next untried seed and
reaches exactly ``num`` trajectories; resuming with another first seed is refused. The dataset writer holds the
folder's lock for the whole collection: a second collection into the same folder waits for the first, then
resumes what it left (and typically has nothing left to do), so no seed is ever stored twice.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import Any

import numpy as np

from dexcraft_pb.demos.dataset import DatasetError, DemoDataset, DemoWriter, Trajectory, read_meta, trajectory_bytes
from dexcraft_pb.episodes import Episode, FunctionAgent, Recorder, Transition, run_episode
from dexcraft_pb.keys import observation_keys
from dexcraft_pb.registration import make
from dexcraft_pb.tasks.base import DexToolTask

Policy = Callable[[dict[str, np.ndarray], dict[str, Any]], np.ndarray]


class TrajectoryRecorder(Recorder):
    """The demo rows of an episode: the observation each action was chosen on, the action, the signals after the
    step, and the tool and goal poses before it."""

    def __init__(self) -> None:
        self.trajectory = Trajectory(seed=0)
        self._poses: tuple[np.ndarray, np.ndarray] | None = None

    def on_reset(self, env: DexToolTask, obs: dict[str, np.ndarray], info: dict[str, Any]) -> None:
        self.trajectory = Trajectory(seed=int(env.seed))

    def before_step(self, env: DexToolTask, obs: dict[str, np.ndarray], action: np.ndarray) -> None:
        self._poses = (env.tool.pose().as_array(), env.goal.as_array())

    def on_step(self, env: DexToolTask, step: Transition) -> None:
        tool, goal = self._poses
        self.trajectory.add(step.obs, step.action, step.info, tool, goal)


def record_episode(env: DexToolTask, policy: Policy, seed: int) -> tuple[Trajectory, dict[str, Any]]:
    """Run one episode from ``seed``; the trajectory holds (observation, action, signals after the step)."""
    recorder = TrajectoryRecorder()
    outcome = run_episode(env, FunctionAgent(policy), seed, [recorder])
    return recorder.trajectory, outcome.info


def progress_bar(enabled: bool, **options: Any) -> AbstractContextManager[Any]:
    """A tqdm bar (None when not ``enabled``) that is closed however its block ends, so an error message after
    it starts on a line of its own."""
    if not enabled:
        return nullcontext()
    from tqdm import tqdm

    return tqdm(**options)


def first_seed(meta: dict[str, Any]) -> int | None:
    """The seed a resumable folder's episodes started from (None while it records no attempt)."""
    tried = [*meta.get("attempted_seeds", []), *meta.get("seeds", [])]
    return min(tried) if tried else None


def refuse_another_seed(writer: DemoWriter, seed: int) -> None:
    """A folder resumes from its own first seed: asking for another one is an error, not silently ignored."""
    first = first_seed(writer.meta)
    if first is not None and first != seed:
        raise DatasetError(f"{writer.root}: was started with --seed {first}, not {seed}; resume it with --seed "
                           f"{first}, or use another --out")


def first_demo_bytes(task: str | None = None, obs_mode: str | None = None,
                     like: str | Path | None = None) -> int:
    """About the size of the first trajectory a command writes (``dataset.trajectory_bytes`` at the task's
    episode length), for the free-space check before it runs; ``task`` and ``obs_mode`` default to those of the
    dataset folder ``like`` (the one it reads), and to the longest task and ``"all"`` where that is unreadable."""
    from dexcraft_pb.registration import REGISTRY, task_names

    if like is not None and (task is None or obs_mode is None):
        try:
            meta = read_meta(like)
        except DatasetError:
            meta = {}
        task = task or meta.get("task")
        obs_mode = obs_mode or meta.get("obs_mode")
    known = task_names()
    steps = (REGISTRY.entry(task).max_episode_steps if task in known
             else max(REGISTRY.entry(name).max_episode_steps for name in known))
    try:
        return trajectory_bytes(obs_mode or "all", steps)
    except KeyError:  # an unknown obs mode: the command itself reports it
        return trajectory_bytes("all", steps)


def collect_expert_demos(task: str, num: int, out: str | Path, seed: int = 0, obs_mode: str = "pointcloud",
                         max_attempts: int | None = None, progress: bool = True) -> dict[str, Any]:
    """Keep ``num`` successful expert episodes in ``out`` (resumes a partial folder); returns a summary."""
    from dexcraft_pb.experts import expert_for
    from dexcraft_pb.experts.runner import ExpertAgent

    with DemoWriter(out, {"task": task, "hand": "leap", "source": "expert", "obs_mode": obs_mode}) as writer:
        refuse_another_seed(writer, seed)
        attempted = list(writer.meta.get("attempted_seeds", []))
        # Stored trajectories count as attempted even if the run died before recording the attempt.
        tried = set(attempted) | set(writer.seeds())
        next_seed = max(tried) + 1 if tried else seed
        max_attempts = max_attempts or 10 * num
        with (progress_bar(progress, total=num, initial=len(writer), desc=f"collect {task}", unit="demo") as bar,
              make(task, obs_mode=obs_mode) as env):
            agent = ExpertAgent(expert_for(task)(env))
            while len(writer) < num and len(attempted) < max_attempts:
                s = next_seed
                next_seed += 1
                recorder = TrajectoryRecorder()
                outcome = run_episode(env, agent, s, [recorder])
                attempted.append(s)
                if outcome.success:
                    writer.add(recorder.trajectory)
                    if bar is not None:
                        bar.update(1)
                writer.update_meta(attempted_seeds=attempted)
        return {"task": task, "num_trajectories": len(writer), "attempted": len(attempted),
                "generation_success_rate": len(writer) / max(len(attempted), 1), "out": str(out)}


def replay_actions(env: DexToolTask, seed: int, actions: np.ndarray) -> tuple[Trajectory, dict[str, Any]]:
    """Re-run ``actions`` from a fresh episode on ``seed`` in ``env`` (any obs mode); returns what it recorded.

    Episodes are deterministic (``reset`` rebuilds the scene, actions are float32 quantities), so replaying a
    stored trajectory's actions reproduces its states bitwise — in whatever observation mode ``env`` has. The
    replay stops where the episode terminates, or when the actions run out.
    """
    recorder = TrajectoryRecorder()
    episode = Episode(env, seed, [recorder])
    for action in np.asarray(actions):
        if episode.step(action):
            break
    return recorder.trajectory, episode.finish().info


def replay(dataset: DemoDataset, index: int) -> tuple[bool, list[dict[str, np.ndarray]]]:
    """Re-run trajectory ``index``'s actions from its seed; returns (success, observations seen)."""
    td = dataset.trajectory(index)
    seed = dataset.meta["seeds"][index]
    obs_mode = dataset.meta.get("obs_mode", "state")
    with make(dataset.meta["task"], obs_mode=obs_mode) as env:
        trajectory, info = replay_actions(env, seed, td["action"].numpy())
    keys = [k for k in observation_keys(obs_mode) if trajectory.steps and k in trajectory.steps[0]]
    return bool(info["success"]), [{k: row[k] for k in keys} for row in trajectory.steps]


def reobserve_demos(source: str | Path, out: str | Path, obs_mode: str = "pointcloud",
                    progress: bool = True) -> dict[str, Any]:
    """Re-record a dataset's observations: replay every trajectory's actions from its seed in ``obs_mode``.

    Physics does not depend on what the cameras see, so the replayed states are the stored ones; a replay whose
    joint positions, tool poses or outcome differ from the stored trajectory is an error (the scene changed since it was
    recorded). Use it to render clouds of demos collected in ``state`` mode, to add the camera images the image
    Diffusion Policy baseline reads (``rgb``: state + images; ``all``: clouds + images), or to refresh them after
    the observation changed. ``out`` resumes where a killed run stopped.
    """
    dataset = DemoDataset(source).validate()  # a bad trajectory refuses the input before `out` exists
    meta = {k: v for k, v in dataset.meta.items()
            if k not in ("format", "version", "num_trajectories", "num_steps", "seeds")}
    meta.update(obs_mode=obs_mode, reobserved_from=str(source))
    with DemoWriter(out, meta) as writer:
        with (progress_bar(progress, total=len(dataset), initial=len(writer),
                           desc=f"reobserve {dataset.meta['task']}", unit="demo") as bar,
              make(dataset.meta["task"], obs_mode=obs_mode) as env):
            for index in range(len(writer), len(dataset)):
                td = dataset.trajectory(index)
                seed = int(dataset.meta["seeds"][index])
                trajectory, info = replay_actions(env, seed, td["action"].numpy())
                same = all(np.array_equal(np.stack([row[key] for row in trajectory.steps]), td[key].numpy())
                           for key in ("qpos", "tool_pose")) if len(trajectory) == len(td) else False
                if not same or bool(info["success"]) != bool(td["success"][-1]):
                    raise DatasetError(f"{source}: trajectory {index} (seed {seed}) does not replay to its "
                                       "stored states")
                writer.add(trajectory)
                if bar is not None:
                    bar.update(1)
        return {"task": dataset.meta["task"], "num_trajectories": len(writer), "obs_mode": obs_mode,
                "out": str(out)}
