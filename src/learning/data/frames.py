"""Demo datasets as single frames drawn uniformly (the high level sees one observation, not a window)."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer

from dexcraft_pb.demos.dataset import DemoDataset


class DemoFrames:
    """A replay buffer of every stored frame (``keys`` only) of a dataset; ``sample()`` draws a batch [B]."""

    def __init__(self, dataset: DemoDataset, keys: tuple[str, ...], batch_size: int) -> None:
        self.data: TensorDict = torch.cat([td.select(*keys) for td in dataset], dim=0)
        self.buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(self.data.batch_size[0]),
                                             sampler=RandomSampler(), batch_size=batch_size)
        self.buffer.extend(self.data)

    def sample(self) -> TensorDict:
        return self.buffer.sample()
