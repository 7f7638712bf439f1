"""The contract every trainable policy model follows, so one trainer, one loader and the registry serve all.

A policy model is an ``nn.Module`` with a config dataclass (architecture *and* a ``training`` preset, laptop and
paper) that:
- declares which stored keys it reads (``required_keys``) and how its training batches are drawn from a demo set
  (``make_sampler``), and fits whatever it derives from the data (``prepare``: normalisers);
- computes its training loss (``compute_loss(batch)``), which ``learning.train.trainer.train`` minimises;
- loads itself from a run folder (``from_run``), checking that the run is one of its kind and task, onto a
  device; its inference methods take CPU tensors and hand back CPU tensors wherever it runs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar, Protocol, Self

import torch
from tensordict import TensorDict
from torch import Tensor, nn

from dexcraft_pb.demos.dataset import DemoDataset
from dexcraft_pb.errors import DexcraftError
from learning.checkpoints import checkpoint_meta, checkpoint_path, load_checkpoint


class BatchSampler(Protocol):
    """What ``make_sampler`` returns: ``sample()`` draws a training batch; ``data`` holds every stored frame."""

    data: TensorDict

    def sample(self) -> Any: ...


class PolicyConfig(Protocol):
    """A policy config dataclass: ``preset``, a ``training`` preset, and a JSON round trip."""

    preset: str

    def to_dict(self) -> dict[str, Any]: ...

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Self: ...


class PolicyModel(nn.Module):
    """Base of the trainable policies. Subclasses set the class attributes and implement ``compute_loss``.

    Class attributes:
        kind: what the run folder holds, stored in its checkpoint (``"low"``, ``"high"``, ...); ``from_run``
            refuses a run of another kind.
        config_class: the config dataclass (``from_dict`` rebuilds it from a checkpoint).
        required_keys: stored per-step keys a demo set must hold for this policy to train on it.
        fine_tunes: training on task demos starts from a pretraining run (``--init-from``), never from scratch
            (a cell of the pretrained methods trained from scratch would carry the wrong name).
    """

    kind: ClassVar[str]
    config_class: ClassVar[type]
    required_keys: ClassVar[tuple[str, ...]]
    fine_tunes: ClassVar[bool] = False

    def __init__(self, config: Any) -> None:
        super().__init__()
        self.config = config

    @classmethod
    def make_sampler(cls, dataset: DemoDataset, config: Any, batch_size: int) -> BatchSampler:
        raise NotImplementedError

    def prepare(self, sampler: BatchSampler) -> None:
        """Fit what the policy derives from its training data (normalisers) before the first step."""

    def compute_loss(self, batch: Any) -> Tensor:
        raise NotImplementedError

    @property
    def device(self) -> torch.device:
        """Where the policy's weights are (inference moves its inputs there)."""
        return next(self.parameters()).device

    @classmethod
    def from_run(cls, run: str | Path, task: str | None = None, use_ema: bool = True,
                 device: str | torch.device | None = None) -> Self:
        """The trained policy of a run folder (EMA weights where the run kept them), in eval mode, on ``device``
        (None: the CPU). The checkpoint loads onto the CPU whatever device trained it."""
        state = load_checkpoint(checkpoint_path(run))
        meta = checkpoint_meta(state)
        if meta.get("kind") != cls.kind:
            raise DexcraftError(f"{run}: not a {cls.kind}-level run (kind {meta.get('kind')!r})")
        if task is not None and meta.get("task") != task:
            raise DexcraftError(f"{run}: trained on {meta.get('task')!r}, not {task!r}")
        policy = cls(cls.config_class.from_dict(meta["policy_config"]))
        weights = state["ema"] if use_ema and state["ema"] else state["model"]
        try:
            policy.load_state_dict(weights)
        except RuntimeError as err:
            raise DexcraftError(f"{run}: checkpoint does not match its config ({str(err).splitlines()[0]})") from None
        return policy.to(device or "cpu").eval()
