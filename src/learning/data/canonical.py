"""Training windows in the canonical hand space: LEAP demo windows converted, and G2D-Pretrain windows streamed.

Both samplers return the batch layout of ``learning.data.keys`` with the state keys and the action in the
canonical layout (``dexcraft_pb.robots.canonical``: 28-D ``qpos``/``qvel``/``prev_target``/``action``), so a G2D
batch and a LEAP batch have the same shapes and feed the same network.

:class:`PretrainWindows` never concatenates a dataset in memory: it indexes the trajectories of one or more
G2D-Pretrain folders (mixed sources mix: every trajectory of every folder is drawn in proportion to its length)
and reads each window's frames from the trajectory's memmapped files. Its windows follow
:class:`~learning.data.windows.DemoWindows` exactly (the first frame repeated in front, zero hold actions past
the end, both flagged ``is_pad``). Window starts come from torch's global generator, which the trainer seeds
and saves in its checkpoints, so a resumed run draws the batches an uninterrupted one would.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from dexcraft_pb.demos.dataset import DemoDataset
from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.keys import QPOS, TOOL_POSE
from dexcraft_pb.robots.canonical import action_to_canonical, state_to_canonical
from learning.data.keys import (
    ACTION,
    GOAL_HAND_KP,
    IS_PAD,
    LOW_OBS_KEYS,
    OBS,
    POINT_LABELS,
    POINTCLOUD,
    POLICY_STATE_KEYS,
    STAGE,
)
from learning.data.windows import DemoWindows

# Trajectories the pretraining normalisers are fitted on, spread evenly over the data: actions are clipped to
# the hand's per-step bounds and states stay inside the workspace, so a few thousand trajectories give the
# ranges of all of them without reading 355k trajectories' files before the first step.
NORMALIZER_TRAJECTORIES = 4096
OPEN_TRAJECTORIES = 64  # memmapped trajectories kept open between batches
# What a window reads from a trajectory: stored clouds, or the state the renderer poses the scene from.
WINDOW_KEYS = (*LOW_OBS_KEYS, ACTION, GOAL_HAND_KP, STAGE)
RENDER_KEYS = (*(k for k in WINDOW_KEYS if k not in (POINTCLOUD, POINT_LABELS)), TOOL_POSE)
_NUMPY_DTYPES = {"torch.float32": np.float32, "torch.float16": np.float16, "torch.int64": np.int64,
                 "torch.bool": np.bool_, "torch.uint8": np.uint8, "torch.float64": np.float64}


def to_canonical(td: TensorDictBase, hand: str) -> TensorDict:
    """A batch (``obs/*`` + ``action``) or a frame TensorDict in the canonical layout (other keys unchanged)."""
    out = td.clone(recurse=False)
    present = set(td.keys())  # no `in` on a TensorDict
    if OBS in present:
        obs = td[OBS].clone(recurse=False)
        for key, value in state_to_canonical({k: obs[k] for k in POLICY_STATE_KEYS}, hand).items():
            obs[key] = value
        out[OBS] = obs
    elif present.issuperset(POLICY_STATE_KEYS):
        for key, value in state_to_canonical({k: td[k] for k in POLICY_STATE_KEYS}, hand).items():
            out[key] = value
    out[ACTION] = action_to_canonical(td[ACTION].to(torch.float32), hand)
    return out


class CanonicalDemoWindows:
    """:class:`DemoWindows` of a LEAP demo set with every batch (and ``data``) in the canonical layout."""

    def __init__(self, dataset: DemoDataset, n_obs: int = 2, horizon: int = 16, batch_size: int = 32) -> None:
        self.windows = DemoWindows(dataset, n_obs=n_obs, horizon=horizon, batch_size=batch_size)
        self.data = to_canonical(self.windows.data.select(ACTION, IS_PAD, *POLICY_STATE_KEYS), "leap")

    def sample(self) -> TensorDict:
        return to_canonical(self.windows.sample(), "leap")


def open_trajectory(path: Path, keys: tuple[str, ...]) -> dict[str, np.memmap]:
    """``keys`` of a stored trajectory folder (a memmapped TensorDict) as read-only numpy memmaps.

    Reads the folder's ``meta.json`` and maps only the files asked for: about a third of the cost of
    ``TensorDict.load_memmap`` (which maps all ~22), and window sampling opens one trajectory per window.
    """
    try:
        meta = json.loads((path / "meta.json").read_text())
        return {key: np.memmap(path / f"{key}.memmap", mode="r", shape=tuple(meta[key]["shape"]),
                               dtype=_NUMPY_DTYPES[meta[key]["dtype"]]) for key in keys}
    except (OSError, ValueError, KeyError) as err:
        raise DexcraftError(f"{path}: unreadable trajectory ({type(err).__name__}: {err})") from None


class _Trajectory:
    """Where one stored trajectory is: its folder, its length, and the G2D folder and index it belongs to."""

    __slots__ = ("folder", "index", "length", "path")

    def __init__(self, path: Path, length: int, folder: int, index: int) -> None:
        self.path, self.length, self.folder, self.index = path, length, folder, index


class PretrainWindows:
    """(n_obs, horizon) windows drawn from G2D-Pretrain folders, read from their memmaps batch by batch.

    Args:
        roots: G2D-Pretrain folders (``dexcraft pretrain-data generate`` output); several folders mix.
        n_obs, horizon, batch_size: as :class:`DemoWindows`.

    Folders that store no point clouds get them re-rendered for the sampled frames
    (:class:`~dexcraft_pb.pretrain.reader.PretrainDataset`, ~3 ms per frame); ``--store-pointcloud`` at
    generation time avoids that cost in training.
    """

    def __init__(self, roots: Sequence[str | Path], n_obs: int = 2, horizon: int = 16, batch_size: int = 32) -> None:
        from dexcraft_pb.pretrain.reader import PretrainDataset, dataset_shards

        if horizon < n_obs:
            raise ValueError(f"horizon ({horizon}) must be at least n_obs ({n_obs})")
        if not roots:
            raise DexcraftError("pretraining needs at least one G2D-Pretrain folder (--data)")
        self.n_obs, self.horizon, self.batch_size = n_obs, horizon, batch_size
        self.roots = [Path(r) for r in roots]
        self.trajectories: list[_Trajectory] = []
        self._datasets: list[PretrainDataset | None] = []
        for f, root in enumerate(self.roots):
            shards = [DemoDataset(s) for s in dataset_shards(root)]
            count = 0
            for shard in shards:
                if shard.meta.get("hand") != "shadow":
                    raise DexcraftError(f"{shard.root}: holds {shard.meta.get('hand')!r}-hand data, not G2D "
                                        "(Shadow) trajectories")
                for name, length in zip(shard.names, shard.lengths(), strict=True):
                    self.trajectories.append(_Trajectory(shard.root / name, length, f, count))
                    count += 1
            stored = count and (self.trajectories[-1].path / f"{POINTCLOUD}.memmap").is_file()
            self._datasets.append(None if stored else PretrainDataset(root))
        if not self.trajectories:
            raise DexcraftError(f"{', '.join(map(str, self.roots))}: no trajectories to pretrain on")
        lengths = torch.tensor([t.length for t in self.trajectories], dtype=torch.int64)
        self.num_frames = int(lengths.sum())
        self._ends = lengths.cumsum(0)
        self._open: OrderedDict[Path, dict[str, np.memmap]] = OrderedDict()
        self._data: TensorDict | None = None

    def __len__(self) -> int:
        return len(self.trajectories)

    def _memmap(self, traj: _Trajectory) -> dict[str, np.memmap]:
        """The trajectory's files of the keys a window reads, memory-mapped (kept open for a while)."""
        path = traj.path
        arrays = self._open.get(path)
        if arrays is None:
            arrays = open_trajectory(path, WINDOW_KEYS if self._datasets[traj.folder] is None else RENDER_KEYS)
            self._open[path] = arrays
            if len(self._open) > OPEN_TRAJECTORIES:
                self._open.popitem(last=False)
        else:
            self._open.move_to_end(path)
        return arrays

    @property
    def data(self) -> TensorDict:
        """Action and state frames (canonical) of up to ``NORMALIZER_TRAJECTORIES`` evenly spread trajectories,
        for fitting the normalisers (``PolicyModel.prepare``)."""
        if self._data is None:
            n = len(self.trajectories)
            picks = np.unique(np.linspace(0, n - 1, min(n, NORMALIZER_TRAJECTORIES)).round().astype(int))
            keys = (ACTION, *POLICY_STATE_KEYS)
            frames = [open_trajectory(self.trajectories[i].path, keys) for i in picks]
            data = TensorDict({k: torch.cat([torch.from_numpy(np.array(f[k], dtype=np.float32)) for f in frames])
                               for k in keys}, batch_size=[sum(len(f[ACTION]) for f in frames)])
            self._data = to_canonical(data, "shadow")
        return self._data

    def _window(self, traj: _Trajectory, start: int) -> dict[str, torch.Tensor]:
        td = self._memmap(traj)
        offsets = np.arange(self.horizon) + start - (self.n_obs - 1)  # frame of each window step
        frames = offsets.clip(0, traj.length - 1)
        obs_frames = frames[: self.n_obs]

        def read(key: str, index: np.ndarray | int) -> torch.Tensor:
            return torch.from_numpy(np.array(td[key][index], dtype=np.float32))  # a copy: memmaps are read-only

        out = {key: read(key, obs_frames) for key in LOW_OBS_KEYS if key not in (POINTCLOUD, POINT_LABELS)}
        dataset = self._datasets[traj.folder]
        if dataset is None:
            out[POINTCLOUD], out[POINT_LABELS] = read(POINTCLOUD, obs_frames), read(POINT_LABELS, obs_frames)
        else:
            points, labels = dataset.render(traj.index, np.asarray(td[QPOS][obs_frames]),
                                            np.asarray(td[TOOL_POSE][obs_frames]))
            out[POINTCLOUD], out[POINT_LABELS] = torch.as_tensor(points), torch.as_tensor(labels)
        past_end = torch.from_numpy(offsets >= traj.length)
        action = read(ACTION, frames)
        out[ACTION] = torch.where(past_end[:, None], torch.zeros_like(action), action)
        out[IS_PAD] = torch.from_numpy(offsets < 0) | past_end
        out[GOAL_HAND_KP] = read(GOAL_HAND_KP, start)
        out[STAGE] = torch.as_tensor(int(td[STAGE][start]), dtype=torch.int64)
        return out

    def sample(self) -> TensorDict:
        """A batch [B] in the canonical layout: ``obs/<key>`` (B, n_obs, ...), ``action`` (B, H, 28), ..."""
        picks = torch.randint(self.num_frames, (self.batch_size,))
        which = torch.searchsorted(self._ends, picks, right=True)
        windows = []
        for frame, t in zip(picks.tolist(), which.tolist(), strict=True):
            traj = self.trajectories[t]
            windows.append(self._window(traj, frame - int(self._ends[t]) + traj.length))
        stacked = {key: torch.stack([w[key] for w in windows]) for key in windows[0]}
        obs = TensorDict({key: stacked[key] for key in LOW_OBS_KEYS}, batch_size=[self.batch_size])
        batch = TensorDict({OBS: obs, ACTION: stacked[ACTION], GOAL_HAND_KP: stacked[GOAL_HAND_KP],
                            IS_PAD: stacked[IS_PAD], STAGE: stacked[STAGE]}, batch_size=[self.batch_size])
        return to_canonical(batch, "shadow")

    def close(self) -> None:
        for dataset in self._datasets:
            if dataset is not None:
                dataset.close()

