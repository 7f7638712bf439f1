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
from typing import Any

import numpy as np
import torch
from filterpy.kalman import KalmanFilter
from tensordict import TensorDict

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


class HierarchicalPolicy:
    """``reset()`` / ``act(obs, info)`` over a trained high level (or an oracle) and a trained low level."""

    def __init__(self, low: GoalDiffusionPolicy, high: SubgoalPolicy | None = None,
                 subgoal_filter: str | None = None, oracle: np.ndarray | None = None,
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
        self.filter = SubgoalKalman(3 * low.config.num_keypoints) if subgoal_filter == "kalman" else None
        self.oracle = oracle
        self.oracle_rule = oracle_rule
        self.oracle_threshold = ORACLE_RULES[oracle_rule] if oracle_threshold is None else oracle_threshold
        self.subgoal_mode = subgoal_mode
        self.seed = seed
        self.reset()

    def reset(self, episode_seed: int | None = None) -> None:
        """Start an episode; its sampling noise comes from (policy seed, episode seed), so episodes differ."""
        self.history: deque[dict[str, np.ndarray]] = deque(maxlen=self.n_obs)
        self.queue: list[np.ndarray] = []
        streams = [self.seed] if episode_seed is None else [self.seed, episode_seed]
        self.generator = torch.Generator().manual_seed(int(np.random.SeedSequence(streams).generate_state(1)[0]))
        self.oracle_index = 0
        self.subgoal: np.ndarray | None = None
        if self.filter is not None:
            self.filter.reset()

    def _subgoal(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> np.ndarray:
        if self.oracle is not None:
            hand = obs["hand_kp"]
            if self.oracle_rule == "stage":
                if info is not None and "stage" in info:  # the task already moved on: so does the oracle
                    self.oracle_index = max(self.oracle_index, min(int(info["stage"]), len(self.oracle) - 1))
                while (self.oracle_index < len(self.oracle) - 1 and np.linalg.norm(
                        hand - self.oracle[self.oracle_index], axis=-1).mean() < self.oracle_threshold):
                    self.oracle_index += 1
            else:  # reach: the end-effector (palm keypoint, index 0) at the current sub-goal's
                while (self.oracle_index < len(self.oracle) - 1 and np.linalg.norm(
                        hand[0] - self.oracle[self.oracle_index][0]) < self.oracle_threshold):
                    self.oracle_index += 1
            return self.oracle[self.oracle_index]
        if self.high is None:  # a goal-free low level: it ignores the goal, which is zeros
            return np.zeros((self.low.config.num_keypoints, 3), dtype=np.float32)
        goal = self.high.predict(torch.as_tensor(obs["pointcloud"])[None], torch.as_tensor(obs["point_labels"])[None],
                                 torch.as_tensor(obs["hand_kp"])[None], mode=self.subgoal_mode,
                                 generator=self.generator)[0].numpy()
        return self.filter.update(goal) if self.filter is not None else goal

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> np.ndarray:
        self.history.append(obs)
        while len(self.history) < self.n_obs:
            self.history.appendleft(obs)  # episode start: repeat the first frame, as the training padding does
        if not self.queue:
            self.subgoal = self._subgoal(obs, info)
            window = TensorDict({key: torch.as_tensor(np.stack([o[key] for o in self.history]))[None]
                                 for key in LOW_OBS_KEYS}, batch_size=[1])
            goal = torch.as_tensor(self.subgoal, dtype=torch.float32)[None]
            chunk = self.low.predict_chunk(window, goal, generator=self.generator)[0].numpy()
            self.queue = list(chunk[:self.execute_steps].astype(np.float64))
        return self.queue.pop(0)
