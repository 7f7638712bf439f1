"""The seeded episode loop every user of a task shares: reset from a seed, act, step, and what the episode reached.

The expert runner, demo collection, MimicGen and policy evaluation all run their episodes through ``Episode``
(step by step, when the actions come from a plan being executed) or ``run_episode`` (an agent choosing each
action), so "the stage reached", success and the failure reason mean one thing everywhere. What a user keeps of
the steps — demo rows, video frames, the closest approach to the goal — is a ``Recorder`` it passes in.

Reached stages (``STAGE_NAMES``): grasp once the hand holds the tool, align once the held tool is on the goal
pose, trigger once the episode succeeded; beside them ``held`` once the grasped tool touched nothing else. An
episode that neither succeeded nor blew up fails for the stage after its furthest one (``SHORTFALL``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Final, Protocol

import numpy as np

from dexcraft_pb.keys import HELD, STAGE_NAMES, STAGE_RATE_NAMES, Stage, stage_name
from dexcraft_pb.tasks.base import DexToolTask

NO_STAGE: Final[str] = "none"
# The failure reason of an episode that ran out (or stopped) after reaching its furthest stage.
SHORTFALL: Final[dict[str, str]] = {
    NO_STAGE: "no_grasp",
    stage_name(Stage.GRASP): "not_aligned",
    stage_name(Stage.ALIGN): "not_triggered",
}


class Agent(Protocol):
    """What ``run_episode`` drives: ``reset(seed)`` after the task's reset, then ``act(obs, info)`` per step."""

    def reset(self, seed: int) -> None: ...

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray: ...


@dataclass(frozen=True)
class Transition:
    """One control step: the observation the action was chosen on, the action, and what the step returned."""

    obs: dict[str, np.ndarray]
    action: np.ndarray
    next_obs: dict[str, np.ndarray]
    reward: float
    info: dict[str, Any]
    terminated: bool
    truncated: bool


class Recorder:
    """What a user keeps of an episode; every hook does nothing here, subclasses override the ones they need."""

    def on_reset(self, env: DexToolTask, obs: dict[str, np.ndarray], info: dict[str, Any]) -> None:
        """After the task's reset, before the first action."""

    def before_step(self, env: DexToolTask, obs: dict[str, np.ndarray], action: np.ndarray) -> None:
        """With the action chosen, before the task steps (the state the action was chosen in)."""

    def on_step(self, env: DexToolTask, step: Transition) -> None:
        """After each control step."""

    def on_end(self, env: DexToolTask, outcome: EpisodeOutcome) -> None:
        """Once, when the episode's user finishes it."""


def reached_now(info: dict[str, Any]) -> dict[str, bool]:
    """The stages one step's signals show reached (the tool held, held on the goal pose, the task succeeded)."""
    return {
        stage_name(Stage.GRASP): bool(info["grasp"]),
        HELD: bool(info[HELD]),
        stage_name(Stage.ALIGN): bool(info["grasp"] and info["align"]),
        stage_name(Stage.TRIGGER): bool(info["success"]),
    }


def furthest_stage(reached: dict[str, bool]) -> str:
    """The name of the last stage in ``reached`` that was reached, or ``"none"``."""
    return next((name for name in reversed(STAGE_NAMES) if reached[name]), NO_STAGE)


@dataclass(frozen=True)
class EpisodeOutcome:
    """How an episode went: success, the stages it reached, its length and rewards, and why it failed."""

    seed: int
    success: bool
    length: int
    stages: dict[str, bool]
    furthest_stage: str
    fail_reason: str  # "" on success; a blow-up's reason, else the stage the episode fell short of (SHORTFALL)
    rewards: tuple[float, ...]
    info: dict[str, Any]  # the last step's signals (the reset's, for an episode that took no step)


class Episode:
    """One episode in progress: the task reset from ``seed``, then ``step`` once per action until ``done``.

    Args:
        env: the task (its reset rebuilds the scene, so the seed alone decides the episode).
        seed: the episode seed.
        recorders: what to keep of the episode, called in order at every hook.
    """

    def __init__(self, env: DexToolTask, seed: int, recorders: Sequence[Recorder] = ()) -> None:
        self.env = env
        self.seed = seed
        self.recorders = tuple(recorders)
        self.obs, self.info = env.reset(seed=seed)
        self.reached = dict.fromkeys(STAGE_RATE_NAMES, False)
        self.rewards: list[float] = []
        self.done = False
        for recorder in self.recorders:
            recorder.on_reset(env, self.obs, self.info)

    @property
    def length(self) -> int:
        """Control steps taken so far."""
        return len(self.rewards)

    def step(self, action: np.ndarray) -> bool:
        """Apply ``action`` for one control step; returns whether the episode terminated or was truncated."""
        action = np.asarray(action, dtype=np.float64)
        for recorder in self.recorders:
            recorder.before_step(self.env, self.obs, action)
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        self.rewards.append(reward)
        for name, now in reached_now(info).items():
            self.reached[name] |= now
        step = Transition(self.obs, action, next_obs, reward, info, bool(terminated), bool(truncated))
        self.obs, self.info = next_obs, info
        self.done = bool(terminated or truncated)
        for recorder in self.recorders:
            recorder.on_step(self.env, step)
        return self.done

    def finish(self) -> EpisodeOutcome:
        """The outcome so far (the episode need not be done: a plan may stop early); tells the recorders."""
        success = bool(self.info["success"])
        furthest = furthest_stage(self.reached)
        reason = self.info["fail_reason"] or ("" if success else SHORTFALL[furthest])
        outcome = EpisodeOutcome(self.seed, success, self.length, dict(self.reached), furthest, reason,
                                 tuple(self.rewards), self.info)
        for recorder in self.recorders:
            recorder.on_end(self.env, outcome)
        return outcome


class FunctionAgent:
    """A stateless policy, a plain function of ``(obs, info)``, behind the ``Agent`` interface."""

    def __init__(self, policy: Callable[[dict[str, np.ndarray], dict[str, Any]], np.ndarray]) -> None:
        self.policy = policy

    def reset(self, seed: int) -> None:
        pass

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        return self.policy(obs, info)


def run_episode(env: DexToolTask, agent: Agent, seed: int, recorders: Sequence[Recorder] = ()) -> EpisodeOutcome:
    """One episode from ``seed`` with ``agent`` choosing every action, until it terminates or is truncated."""
    episode = Episode(env, seed, recorders)
    agent.reset(seed)
    while not episode.done:
        episode.step(agent.act(episode.obs, episode.info))
    return episode.finish()


class FrameRecorder(Recorder):
    """Video frames (``env.render()``): optionally the first, one every ``every`` steps, optionally the last."""

    def __init__(self, every: int = 2, first: bool = False, last: bool = False) -> None:
        self.every, self.first, self.last = every, first, last
        self.frames: list[np.ndarray] = []
        self._steps = 0

    def on_reset(self, env: DexToolTask, obs: dict[str, np.ndarray], info: dict[str, Any]) -> None:
        self._steps = 0
        if self.first:
            self.frames.append(env.render())

    def on_step(self, env: DexToolTask, step: Transition) -> None:
        self._steps += 1
        if self._steps % self.every == 0:
            self.frames.append(env.render())

    def on_end(self, env: DexToolTask, outcome: EpisodeOutcome) -> None:
        if self.last:
            self.frames.append(env.render())


class ClosestApproach(Recorder):
    """The closest the grasped tool came to its goal pose (position and rotation apart): how far a miss missed."""

    def __init__(self) -> None:
        self._clear()

    def _clear(self) -> None:
        self.grasped = False
        self.position = np.inf
        self.rotation_deg = np.inf

    def on_reset(self, env: DexToolTask, obs: dict[str, np.ndarray], info: dict[str, Any]) -> None:
        self._clear()

    def on_step(self, env: DexToolTask, step: Transition) -> None:
        info = step.info
        if info["grasp"]:
            self.grasped = True
            self.position = min(self.position, float(info["position_error"]))
            self.rotation_deg = min(self.rotation_deg, float(info["rotation_error_deg"]))

    def errors(self) -> tuple[float | None, float | None]:
        """(position m, rotation deg) of the closest approach; (None, None) when the tool was never grasped."""
        return (self.position, self.rotation_deg) if self.grasped else (None, None)
