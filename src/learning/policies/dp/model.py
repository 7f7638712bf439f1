"""The DP baseline's policy (normalisation around the network, its demo windows) and how it acts: alone, one chunk
at a time, on the env's camera images and robot state.

Batch layout (``learning.data.keys``): ``obs/rgb`` (B, To, V, 3, S, S) uint8, ``obs/<state key>`` (B, To, ...),
``action`` (B, H, Da). Actions and the ``POLICY_STATE_DIM``-D state are min-max normalised to [-1, 1] with ranges
fitted on the training data and stored as buffers, as the low level's.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from dexcraft_pb.demos.dataset import DemoDataset
from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.keys import observation_keys
from learning.data.keys import ACTION, OBS, POLICY_STATE_KEYS, RGB
from learning.data.normalizer import MinMaxNormalizer
from learning.data.windows import DemoWindows, state_vector
from learning.policies.base import BatchSampler, PolicyModel
from learning.policies.dp.config import DPConfig
from learning.policies.dp.network import ImageConditionedDiffusion
from learning.policies.goal_diffusion.model import STATE_MIN_SPAN, fit_action_state
from learning.policies.registry import ActOptions

# What DP reads of a demo set or an observation: the two camera images and the low level's robot state.
DP_OBS_KEYS: tuple[str, ...] = (RGB, *POLICY_STATE_KEYS)


def require_images(dataset: DemoDataset) -> None:
    """One clear error, naming the fix, for a demo set recorded without camera images."""
    mode = dataset.meta.get("obs_mode", "state")
    if RGB not in observation_keys(mode):
        raise DexcraftError(f"{dataset.root}: holds no camera images (obs mode {mode!r}); the dp method trains on "
                            f"RGB: add them with `dexcraft demos reobserve {dataset.root} --out DIR --obs rgb`")


class DPPolicy(PolicyModel):
    """(last To camera images + robot states) -> action chunk; runs of kind ``dp``."""

    kind = "dp"
    config_class = DPConfig
    required_keys = DP_OBS_KEYS
    config: DPConfig

    def __init__(self, config: DPConfig) -> None:
        super().__init__(config)
        self.net = ImageConditionedDiffusion(config.network)
        self.action_norm = MinMaxNormalizer(config.action_dim)
        self.state_norm = MinMaxNormalizer(config.network.encoder.state_dim, eps=STATE_MIN_SPAN)

    @classmethod
    def make_sampler(cls, dataset: DemoDataset, config: DPConfig, batch_size: int) -> DemoWindows:
        require_images(dataset)
        net = config.network
        return DemoWindows(dataset, n_obs=net.n_obs_steps, horizon=net.horizon, batch_size=batch_size,
                           obs_keys=DP_OBS_KEYS)

    def prepare(self, sampler: BatchSampler) -> None:
        self.fit_normalizers(sampler.data)

    def fit_normalizers(self, data: TensorDictBase) -> None:
        """Fit action and state ranges on the training frames (a TensorDict [N] of stored steps)."""
        fit_action_state(self.action_norm, self.state_norm, data)

    def compute_loss(self, batch: TensorDictBase, generator: torch.Generator | None = None) -> torch.Tensor:
        action = self.action_norm.normalize(batch[ACTION].to(torch.float32))
        obs = batch[OBS]
        return self.net.compute_loss(action, obs[RGB], self.state_norm.normalize(state_vector(obs)), generator)

    def predict_chunk(self, obs: TensorDictBase, generator: torch.Generator | None = None) -> torch.Tensor:
        """(B, n_action, Da) actions to execute, in physical units."""
        chunk = self.net.sample_actions(obs[RGB], self.state_norm.normalize(state_vector(obs)), generator=generator)
        return self.action_norm.unnormalize(chunk[:, self.net.action_slice])


class DPRunner:
    """``reset()`` / ``act(obs, info)``: a chunk from the last ``n_obs`` observations every ``execute_steps``."""

    def __init__(self, policy: DPPolicy, seed: int = 0, execute_steps: int | None = None) -> None:
        self.policy, self.seed = policy, seed
        net = policy.config.network
        self.n_obs = net.n_obs_steps
        if execute_steps is not None and not 1 <= execute_steps <= net.n_action_steps:
            raise ValueError(f"execute_steps must be in 1..{net.n_action_steps} (n_action), got {execute_steps}")
        self.execute_steps = execute_steps or net.n_action_steps
        self.reset()

    def reset(self, episode_seed: int | None = None) -> None:
        """Start an episode; its sampling noise comes from (policy seed, episode seed), so episodes differ."""
        self.history: deque[dict[str, np.ndarray]] = deque(maxlen=self.n_obs)
        self.queue: list[np.ndarray] = []
        streams = [self.seed] if episode_seed is None else [self.seed, episode_seed]
        self.generator = torch.Generator().manual_seed(int(np.random.SeedSequence(streams).generate_state(1)[0]))

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> np.ndarray:
        if RGB not in obs:
            raise DexcraftError("the dp policy needs camera images: run the env with obs_mode 'rgb' or 'all'")
        self.history.append(obs)
        while len(self.history) < self.n_obs:
            self.history.appendleft(obs)  # episode start: repeat the first frame, as the training padding does
        if not self.queue:
            window = TensorDict({key: torch.as_tensor(np.stack([o[key] for o in self.history]))[None]
                                 for key in DP_OBS_KEYS}, batch_size=[1])
            chunk = self.policy.predict_chunk(window, generator=self.generator)[0].numpy()
            self.queue = list(chunk[:self.execute_steps].astype(np.float64))
        return self.queue.pop(0)


class DPFactory:
    """Picklable policy factory for ``learning.eval.rollout.evaluate``: ``RUN/low``, no high level."""

    def __init__(self, run: str, task: str, options: ActOptions | None = None) -> None:
        self.run, self.task, self.options = run, task, options or ActOptions()

    def __call__(self, env: Any) -> DPRunner:
        torch.set_num_threads(1)
        policy = DPPolicy.from_run(Path(self.run) / "low", task=self.task)
        return DPRunner(policy, seed=self.options.seed, execute_steps=self.options.execute_steps)
