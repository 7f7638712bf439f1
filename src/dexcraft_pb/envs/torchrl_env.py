"""The DexCraft tasks as a TorchRL ``EnvBase`` with full specs.

Action: 22-D float32. With ``normalized_actions=False`` (default) it is in physical units — 6-D TCP delta (m,
rad about world axes; each entry in [-0.1, 0.1]) + 16 LEAP finger-target deltas (rad, [-0.1, 0.1]) — exactly
what ``DexToolTask.step`` takes. With ``normalized_actions=True`` every entry is in [-1, 1] and is scaled by
those bounds before it reaches the task.

Observations are the task's keys (``dexcraft_pb.keys``) plus the evaluation signals ``success``, ``grasp``,
``align``, ``trigger`` (bool) and ``stage`` (int64). Episode seeds come from the env's own generator, seeded by
``set_seed`` — the same seed gives the same sequence of episodes.

The class deliberately has no attribute named ``frame_skip``: TorchRL would wrap such an env in a frame-skip
transform on top of the task's own 12 physics substeps.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from dexcraft_pb.keys import N_STAGES, STAGE_NAMES, SUCCESS, observation_keys
from dexcraft_pb.registration import make
from dexcraft_pb.robots.controllers import EEFDeltaConfig, JointDeltaConfig, action_bounds, denormalize_action

# The task's boolean signals (``keys.SIGNAL_KEYS``) in the order the env has always listed them, success first.
_SIGNAL_ORDER = (SUCCESS, *STAGE_NAMES)


class DexCraftEnv(EnvBase):
    """A TorchRL env over one DexCraft task.

    Args:
        task: task name (``dexcraft tasks`` lists them).
        obs_mode: "state", "pointcloud", "rgb" or "all".
        normalized_actions: actions in [-1, 1] instead of physical units.
        seed: seed of the episode-seed generator.
        task_kwargs: passed to the task constructor (JSON-serializable).
    """

    def __init__(self, task: str = "spray_bottle", obs_mode: str = "state", normalized_actions: bool = False,
                 seed: int = 0, device: str | torch.device = "cpu", **task_kwargs: Any) -> None:
        super().__init__(device=device, batch_size=torch.Size([]))
        self.task_name = task
        self.task = make(task, obs_mode=obs_mode, **task_kwargs)
        self.normalized_actions = normalized_actions
        self._episode_rng = np.random.default_rng(seed)
        self._build_specs(obs_mode)

    def _build_specs(self, obs_mode: str) -> None:
        obs = {}
        for name, spec in observation_keys(obs_mode).items():
            dtype = torch.uint8 if spec.dtype == np.uint8 else torch.float32
            if dtype == torch.uint8:
                obs[name] = Bounded(low=0, high=255, shape=spec.shape, dtype=torch.uint8, device=self.device)
            else:
                obs[name] = Unbounded(shape=spec.shape, dtype=dtype, device=self.device)
        for name in _SIGNAL_ORDER:
            obs[name] = Categorical(2, shape=(1,), dtype=torch.bool, device=self.device)
        obs["stage"] = Categorical(N_STAGES, shape=(1,), dtype=torch.int64, device=self.device)
        self.observation_spec = Composite(obs, device=self.device)
        bounds = action_bounds(16, EEFDeltaConfig(), JointDeltaConfig())
        self._bounds = bounds
        high = torch.ones(22) if self.normalized_actions else torch.as_tensor(bounds, dtype=torch.float32)
        self.action_spec = Bounded(low=-high, high=high, shape=(22,), dtype=torch.float32, device=self.device)
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32, device=self.device)
        self.done_spec = Composite(
            {name: Categorical(2, shape=(1,), dtype=torch.bool, device=self.device)
             for name in ("done", "terminated", "truncated")},
            device=self.device,
        )

    def _to_td(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> dict[str, torch.Tensor]:
        out = {name: torch.as_tensor(value, device=self.device) for name, value in obs.items()}
        for name in _SIGNAL_ORDER:
            out[name] = torch.tensor([bool(info[name])], device=self.device)
        out["stage"] = torch.tensor([int(info["stage"])], dtype=torch.int64, device=self.device)
        return out

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        seed = int(self._episode_rng.integers(0, 2**31 - 1))
        obs, info = self.task.reset(seed=seed)
        return TensorDict(self._to_td(obs, info), batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict["action"].detach().cpu().numpy().astype(np.float64)
        if self.normalized_actions:
            action = denormalize_action(action, self._bounds)
        obs, reward, terminated, truncated, info = self.task.step(action)
        out = self._to_td(obs, info)
        out["reward"] = torch.tensor([reward], dtype=torch.float32, device=self.device)
        out["terminated"] = torch.tensor([terminated], device=self.device)
        out["truncated"] = torch.tensor([truncated], device=self.device)
        out["done"] = torch.tensor([terminated or truncated], device=self.device)
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        self._episode_rng = np.random.default_rng(seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.task.close()
        super().close(raise_if_closed=raise_if_closed)
