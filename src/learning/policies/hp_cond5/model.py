"""The Cond-5 levels (HP-Scratch's networks on 5 keypoints) and how a trained ``hp_cond5`` run acts."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dexcraft_pb.demos.dataset import DemoDataset
from learning.data.cond5 import Cond5Demos, QposKeypoints, cond5_observation
from learning.data.frames import DemoFrames
from learning.data.keys import HIGH_FRAME_KEYS, QPOS
from learning.data.windows import DemoWindows
from learning.policies.dense_gmm import SubgoalPolicy
from learning.policies.goal_diffusion import GoalDiffusionPolicy
from learning.policies.hierarchical import EpisodeState, HierarchicalPolicy
from learning.policies.hp_cond5.config import Cond5DiffusionConfig, Cond5SubgoalConfig
from learning.policies.registry import ActOptions


class Cond5SubgoalPolicy(SubgoalPolicy):
    """The dense-GMM high level on 5 keypoints: scene + 5 current keypoints -> 5 sub-goal keypoints. Its runs are
    of kind ``cond5_high``, so a 16-keypoint high level is never loaded as one (or the other way round)."""

    kind = "cond5_high"
    config_class = Cond5SubgoalConfig
    required_keys = (*HIGH_FRAME_KEYS, QPOS)  # the 5 keypoints come from qpos

    @classmethod
    def make_sampler(cls, dataset: DemoDataset, config: Cond5SubgoalConfig, batch_size: int) -> DemoFrames:
        return super().make_sampler(Cond5Demos(dataset), config, batch_size)  # type: ignore[arg-type]


class Cond5DiffusionPolicy(GoalDiffusionPolicy):
    """The goal-diffusion low level on 5 current and 5 goal keypoints; runs of kind ``cond5_low``."""

    kind = "cond5_low"
    config_class = Cond5DiffusionConfig

    @classmethod
    def make_sampler(cls, dataset: DemoDataset, config: Cond5DiffusionConfig, batch_size: int) -> DemoWindows:
        return super().make_sampler(Cond5Demos(dataset), config, batch_size)  # type: ignore[arg-type]


class Cond5Policy:
    """The hierarchical policy fed observations whose ``hand_kp`` are the 5 keypoints of their ``qpos``."""

    def __init__(self, inner: HierarchicalPolicy) -> None:
        self.inner = inner
        self.keypoints = QposKeypoints()

    def reset(self, episode_seed: int | None = None) -> None:
        self.inner.reset(episode_seed)

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> np.ndarray:
        return self.inner.act(cond5_observation(obs, self.keypoints), info)

    @property
    def execute_steps(self) -> int:
        return self.inner.execute_steps

    def new_episode(self, episode_seed: int | None = None) -> EpisodeState:
        return self.inner.new_episode(episode_seed)

    def act_batch(self, states: Sequence[EpisodeState], observations: Sequence[dict[str, np.ndarray]],
                  infos: Sequence[dict[str, Any] | None], rows: int | None = None) -> list[np.ndarray]:
        """``HierarchicalPolicy.act_batch`` on the 5-keypoint observations (batched evaluation)."""
        return self.inner.act_batch(states, [cond5_observation(o, self.keypoints) for o in observations], infos, rows)


class Cond5Factory:
    """Picklable policy factory for ``learning.eval.rollout.evaluate``: loads ``RUN/high`` and ``RUN/low``.

    Both levels are loaded once on construction too, so a run of another method (a 16-keypoint HP-Scratch run)
    is refused before an evaluation folder is made.
    """

    def __init__(self, run: str, task: str, options: ActOptions | None = None) -> None:
        self.run, self.task, self.options = run, task, options or ActOptions()
        self.levels()

    def levels(self) -> tuple[Cond5SubgoalPolicy, Cond5DiffusionPolicy]:
        """The run's trained (high, low) levels, or one clear error."""
        low = Cond5DiffusionPolicy.from_run(Path(self.run) / "low", task=self.task)
        return Cond5SubgoalPolicy.from_run(Path(self.run) / "high", task=self.task), low

    def __call__(self, env: Any) -> Cond5Policy:
        torch.set_num_threads(1)
        high, low = self.levels()
        o = self.options
        return Cond5Policy(HierarchicalPolicy(low, high, subgoal_filter=o.subgoal_filter, seed=o.seed,
                                              subgoal_mode=o.subgoal_mode, execute_steps=o.execute_steps))
