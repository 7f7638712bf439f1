"""The hierarchical policy at rollout time: a new sub-goal each action chunk, then the low level's chunk.

Shared by the hierarchical methods (``hp_scratch``, ``oracle``): they differ in where the levels come from.

Both levels run at the same rate (the paper's inference): every ``n_action`` steps the high level predicts a
16-keypoint sub-goal from the current observation, the low level samples an action chunk conditioned on it
and the last ``n_obs`` observations, and the first ``n_action`` actions are executed.

Options:
- ``subgoal_filter="kalman"`` smooths successive sub-goals with a constant-position Kalman filter (filterpy).
  A new sub-goal far from the filtered one (mean keypoint distance above ``stage_gate``) means the task has
  moved to its next stage, and the filter restarts there instead of averaging across stages.
- ``subgoal_mode``: the most likely anchor's sub-goal instead of a sampled anchor's (the paper samples).
- ``execute_steps``: execute only the first ``k <= n_action`` actions of each chunk before predicting the next
  sub-goal and chunk (tighter closed loop, ``n_action / k`` times the policy calls).
- ``oracle``: ground-truth sub-goals of a demonstration (its stage-end keypoints) instead of the high level,
  switched by ``oracle_rule``: ``"reach"`` (the paper's, appendix D.3) moves to the next sub-goal once the
  end-effector (the palm keypoint) is within ``oracle_threshold`` (default 2 cm; the paper gives no value) of the
  current one's; ``"stage"`` also moves on once the task's stage has passed it, and measures "reached" as a mean
  keypoint distance (default 1 cm) — it reads the task's stage signal, a privileged input.
- no high level and no oracle: a low level trained without goals (``zero_goal``, the DP3 baseline) runs on
  its own; its goal input is all zeros.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from filterpy.kalman import KalmanFilter
from tensordict import TensorDict
from torch import Tensor

from dexcraft_pb.errors import DexcraftError
from learning.data.keys import LOW_OBS_KEYS
from learning.policies.dense_gmm import SubgoalPolicy
from learning.policies.goal_diffusion import GoalDiffusionPolicy

# Oracle sub-goal switching rules -> their default "reached" distance, m.
ORACLE_RULES = {"reach": 0.02, "stage": 0.01}


class SubgoalKalman:
    """Constant-position Kalman filter over the flattened K×3 sub-goal, with a stage-change gate."""

    def __init__(self, dim: int, process_std: float = 0.005, measurement_std: float = 0.02,
                 stage_gate: float = 0.05) -> None:
        self.dim, self.stage_gate = dim, stage_gate
        self.process_var, self.measurement_var = process_std**2, measurement_std**2
        self.kf: KalmanFilter | None = None

    def reset(self) -> None:
        self.kf = None

    def _start(self, z: np.ndarray) -> None:
        kf = KalmanFilter(dim_x=self.dim, dim_z=self.dim)
        kf.x = z.reshape(-1, 1).copy()
        kf.F = np.eye(self.dim)
        kf.H = np.eye(self.dim)
        kf.P = np.eye(self.dim) * self.measurement_var
        kf.Q = np.eye(self.dim) * self.process_var
        kf.R = np.eye(self.dim) * self.measurement_var
        self.kf = kf

    def update(self, subgoal: np.ndarray) -> np.ndarray:
        """Filtered sub-goal (K, 3) after a new measurement (K, 3)."""
        z = np.asarray(subgoal, dtype=np.float64)
        if self.kf is not None:
            current = self.kf.x.reshape(z.shape)
            if np.linalg.norm(current - z, axis=-1).mean() > self.stage_gate:
                self.kf = None  # a new stage: start over rather than blend two different sub-goals
        if self.kf is None:
            self._start(z)
        else:
            self.kf.predict()
            self.kf.update(z.reshape(-1, 1))
        return self.kf.x.reshape(z.shape).copy()


@dataclass
class EpisodeState:
    """What one episode of a hierarchical policy carries between steps (several run side by side when batched)."""

    history: deque[dict[str, np.ndarray]]
    generator: torch.Generator  # the episode's own sampling noise
    oracle: np.ndarray | None = None
    filter: SubgoalKalman | None = None
    queue: list[np.ndarray] = field(default_factory=list)
    oracle_index: int = 0
    subgoal: np.ndarray | None = None


def _pad_rows(tensor: Tensor, rows: int) -> Tensor:
    """``tensor`` (k, ...) grown to ``rows`` rows by repeating its first row (the extra rows are discarded)."""
    extra = rows - tensor.shape[0]
    return tensor if extra <= 0 else torch.cat([tensor, tensor[:1].expand(extra, *tensor.shape[1:])])


class HierarchicalPolicy:
    """``reset()`` / ``act(obs, info)`` over a trained high level (or an oracle) and a trained low level.

    ``new_episode`` / ``act_batch`` run several episodes through one network call per chunk (batched
    evaluation). The networks are then always called with ``rows`` rows (the evaluation's slot count), real
    episodes first and copies after: a network's rounding may depend on the batch shape, but at a fixed shape
    each row's result depends on that row alone, so an episode acts exactly as it does in any other company.
    ``act`` is ``act_batch`` with one row.

    ``oracle``: one sub-goal sequence (K-keypoint arrays, in order) for every episode, or a mapping from episode
    seed to the sequence recorded from that seed.
    """

    def __init__(self, low: GoalDiffusionPolicy, high: SubgoalPolicy | None = None,
                 subgoal_filter: str | None = None, oracle: np.ndarray | Mapping[int, np.ndarray] | None = None,
                 oracle_threshold: float | None = None, seed: int = 0, subgoal_mode: bool = False,
                 execute_steps: int | None = None, oracle_rule: str = "reach") -> None:
        if high is None and oracle is None and not low.config.zero_goal:
            raise ValueError("a hierarchical policy needs a high level or oracle sub-goals (or a goal-free low level)")
        if oracle_rule not in ORACLE_RULES:
            raise ValueError(f"unknown oracle rule {oracle_rule!r}; rules: {', '.join(ORACLE_RULES)}")
        self.low, self.high = low, high
        self.n_obs = low.config.network.n_obs_steps
        n_action = low.config.network.n_action_steps
        if execute_steps is not None and not 1 <= execute_steps <= n_action:
            raise ValueError(f"execute_steps must be in 1..{n_action} (the low level's n_action), got {execute_steps}")
        self.execute_steps = execute_steps or n_action
        self.subgoal_filter = subgoal_filter
        self.oracle = oracle
        self.oracle_rule = oracle_rule
        self.oracle_threshold = ORACLE_RULES[oracle_rule] if oracle_threshold is None else oracle_threshold
        self.subgoal_mode = subgoal_mode
        self.seed = seed
        self.state: EpisodeState | None = None
        self.reset()

    def new_episode(self, episode_seed: int | None = None) -> EpisodeState:
        """A fresh episode; its sampling noise comes from (policy seed, episode seed), so episodes differ."""
        streams = [self.seed] if episode_seed is None else [self.seed, episode_seed]
        generator = torch.Generator().manual_seed(int(np.random.SeedSequence(streams).generate_state(1)[0]))
        oracle = self.oracle
        if isinstance(oracle, Mapping):
            if episode_seed not in oracle:
                raise DexcraftError(f"oracle mode needs a demo recorded from seed {episode_seed}; "
                                    "evaluate on the demo seeds")
            oracle = oracle[episode_seed]
        kalman = SubgoalKalman(3 * self.low.config.num_keypoints) if self.subgoal_filter == "kalman" else None
        return EpisodeState(deque(maxlen=self.n_obs), generator, oracle, kalman)

    def reset(self, episode_seed: int | None = None) -> None:
        """Start the episode ``act`` drives."""
        by_seed = isinstance(self.oracle, Mapping)  # a seed-keyed oracle needs the seed to start
        self.state = None if by_seed and episode_seed is None else self.new_episode(episode_seed)

    @property
    def generator(self) -> torch.Generator:
        """The sampling noise of the episode ``act`` drives."""
        assert self.state is not None
        return self.state.generator

    @property
    def subgoal(self) -> np.ndarray | None:
        """The sub-goal the episode ``act`` drives is following."""
        return None if self.state is None else self.state.subgoal

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> np.ndarray:
        if self.state is None:
            raise ValueError("reset(episode_seed) first: the oracle's sub-goals are looked up by episode seed")
        return self.act_batch([self.state], [obs], [info])[0]

    def act_batch(self, states: Sequence[EpisodeState], observations: Sequence[dict[str, np.ndarray]],
                  infos: Sequence[dict[str, Any] | None], rows: int | None = None) -> list[np.ndarray]:
        """One action per episode; the episodes whose chunk ran out plan a new one together (``rows`` rows)."""
        for state, obs in zip(states, observations, strict=True):
            state.history.append(obs)
            while len(state.history) < self.n_obs:
                state.history.appendleft(obs)  # episode start: repeat the first frame, as the training padding does
        planning = [i for i, state in enumerate(states) if not state.queue]
        if planning:
            rows = max(rows or len(planning), len(planning))
            self._plan([states[i] for i in planning], [observations[i] for i in planning],
                       [infos[i] for i in planning], rows)
        return [state.queue.pop(0) for state in states]

    def _plan(self, states: list[EpisodeState], observations: list[dict[str, np.ndarray]],
              infos: list[dict[str, Any] | None], rows: int) -> None:
        """A sub-goal and an action chunk for each of ``states`` (networks called with ``rows`` rows)."""
        # rows past the real episodes draw from throwaway generators, never from an episode's
        generators = [state.generator for state in states] + [torch.Generator() for _ in range(rows - len(states))]
        subgoals = self._subgoals(states, observations, infos, generators)
        window = TensorDict({key: _pad_rows(torch.as_tensor(np.stack([np.stack([o[key] for o in state.history])
                                                                      for state in states])), rows)
                             for key in LOW_OBS_KEYS}, batch_size=[rows])
        goal = _pad_rows(torch.as_tensor(np.stack(subgoals), dtype=torch.float32), rows)
        chunks = self.low.predict_chunk(window, goal, generator=generators)[:len(states)].numpy()
        for state, subgoal, chunk in zip(states, subgoals, chunks, strict=True):
            state.subgoal = subgoal
            state.queue = list(chunk[:self.execute_steps].astype(np.float64))

    def _subgoals(self, states: list[EpisodeState], observations: list[dict[str, np.ndarray]],
                  infos: list[dict[str, Any] | None], generators: list[torch.Generator]) -> list[np.ndarray]:
        if self.oracle is not None:
            return [self._oracle_subgoal(state, obs, info)
                    for state, obs, info in zip(states, observations, infos, strict=True)]
        if self.high is None:  # a goal-free low level: it ignores the goal, which is zeros
            return [np.zeros((self.low.config.num_keypoints, 3), dtype=np.float32) for _ in states]
        rows = len(generators)

        def stacked(key: str) -> Tensor:
            return _pad_rows(torch.as_tensor(np.stack([obs[key] for obs in observations])), rows)

        goals = self.high.predict(stacked("pointcloud"), stacked("point_labels"), stacked("hand_kp"),
                                  mode=self.subgoal_mode, generator=generators)[:len(states)].numpy()
        return [state.filter.update(goal) if state.filter is not None else goal
                for state, goal in zip(states, goals, strict=True)]

    def _oracle_subgoal(self, state: EpisodeState, obs: dict[str, np.ndarray],
                        info: dict[str, Any] | None) -> np.ndarray:
        oracle = state.oracle
        assert oracle is not None
        hand = obs["hand_kp"]
        if self.oracle_rule == "stage":
            if info is not None and "stage" in info:  # the task already moved on: so does the oracle
                state.oracle_index = max(state.oracle_index, min(int(info["stage"]), len(oracle) - 1))
            while (state.oracle_index < len(oracle) - 1 and np.linalg.norm(
                    hand - oracle[state.oracle_index], axis=-1).mean() < self.oracle_threshold):
                state.oracle_index += 1
        else:  # reach: the end-effector (palm keypoint, index 0) at the current sub-goal's
            while (state.oracle_index < len(oracle) - 1 and np.linalg.norm(
                    hand[0] - oracle[state.oracle_index][0]) < self.oracle_threshold):
                state.oracle_index += 1
        return oracle[state.oracle_index]
