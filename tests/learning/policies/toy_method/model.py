"""The toy method's model (a linear map) and how it acts."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from dexcraft_pb.demos.dataset import DemoDataset
from learning.data.frames import DemoFrames
from learning.policies.base import PolicyModel
from learning.policies.registry import ActOptions
from tests.learning.policies.toy_method.config import ToyConfig


class ToyPolicy(PolicyModel):
    kind = "low"
    config_class = ToyConfig
    required_keys = ("qpos",)

    def __init__(self, config: ToyConfig) -> None:
        super().__init__(config)
        self.linear = nn.Linear(22, 22)

    @classmethod
    def make_sampler(cls, dataset: DemoDataset, config: ToyConfig, batch_size: int) -> DemoFrames:
        return DemoFrames(dataset, ("qpos", "action"), batch_size)

    def compute_loss(self, batch: Any) -> Tensor:
        return ((self.linear(batch["qpos"].float()) - batch["action"].float()) ** 2).mean()


class ToyActorFactory:
    def __init__(self, run: str, task: str, options: ActOptions) -> None:
        self.run, self.task = run, task

    def __call__(self, env: Any) -> Any:
        policy = ToyPolicy.from_run(Path(self.run) / "low", task=self.task)

        class Actor:
            def reset(self, episode_seed: int | None = None) -> None:
                pass

            def act(self, obs: dict[str, np.ndarray], info: Any = None) -> np.ndarray:
                with torch.no_grad():
                    return policy.linear(torch.as_tensor(obs["qpos"])).numpy().astype(np.float64)

        return Actor()
