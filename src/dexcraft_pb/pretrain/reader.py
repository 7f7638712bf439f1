"""The reader of a G2D-Pretrain folder: :class:`PretrainDataset`, every shard's trajectories with point clouds.

Point clouds, by measurement (scripted power grasps, 94-step mean; ``dexcraft pretrain-data stats`` reports
the figures of any folder):

- every key but the clouds: 987 B per step, 92.7 kB per trajectory (file lengths; the measure ``demos
  inspect`` uses). On a 4 KiB-block file system the ~22 small files of a trajectory folder allocate 153 kB;
  packed (``tar`` of a shard) it is 113 kB, gzipped 42 kB.
- 1024-point clouds as float16 + uint8 labels (``store_pointcloud=True``): 9.2 kB per step, 863 kB per
  trajectory. Keeping every k-th frame would need k ~ 90 (one frame per trajectory) to stay under 100 kB.

So clouds are regenerated at load time: :class:`PretrainDataset` re-renders the recorded state (hand root and
joints from ``qpos``, object from ``tool_pose``, its mesh from ``objects/``) with the same cameras, masks and
sampling as the simulation (:class:`~dexcraft_pb.pretrain.renderer.SceneRenderer`): about 3 ms of CPU per frame on
one core, the same surfaces as the clouds seen while recording (tested to 4 mm at the 95th percentile; the
farthest-point sample may pick other points).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from dexcraft_pb.demos.dataset import DemoDataset, read_meta, read_traj_info
from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.pretrain.folder import META_FILE, read_pretrain_meta
from dexcraft_pb.pretrain.renderer import SceneRenderer


class PretrainDataset:
    """A G2D-Pretrain folder: every shard's trajectories in order, with point clouds added on request.

    Args:
        root: the folder.
        pointcloud: add ``pointcloud`` (N, 3) and ``point_labels`` (N, 2), float32, to every trajectory
            (re-rendered unless the folder stores them).
    """

    def __init__(self, root: str | Path, pointcloud: bool = True) -> None:
        self.root = Path(root)
        self.meta = read_pretrain_meta(self.root)
        self.shards = [DemoDataset(self.root / name) for name in self.meta["shards"]]
        self.pointcloud = pointcloud
        self._renderer: SceneRenderer | None = None
        self._index = [(s, i) for s, shard in enumerate(self.shards) for i in range(len(shard))]
        if len(self._index) != self.meta["num_trajectories"]:
            raise DexcraftError(f"{self.root}: {META_FILE} lists {self.meta['num_trajectories']} trajectories, the "
                                f"shards hold {len(self._index)} (an interrupted run: rerun generate to finish it)")

    def __len__(self) -> int:
        return len(self._index)

    def info(self, index: int) -> dict[str, Any]:
        shard, i = self._index[index]
        return read_traj_info(self.shards[shard].root / self.shards[shard].names[i])

    def stored(self, index: int) -> Any:
        """Trajectory ``index`` as stored (float32 TensorDict [T], no clouds added)."""
        shard, i = self._index[index]
        return self.shards[shard].trajectory(i)

    def trajectory(self, index: int, frames: slice | None = None) -> Any:
        """Trajectory ``index`` as a float32 TensorDict [T] (or the ``frames`` slice of it)."""
        import torch

        td = self.stored(index)
        if frames is not None:
            td = td[frames]
        present = set(td.keys())
        if self.pointcloud and "pointcloud" not in present:
            points, labels = self.render(index, td["qpos"].numpy(), td["tool_pose"].numpy())
            td["pointcloud"] = torch.as_tensor(points)
            td["point_labels"] = torch.as_tensor(labels)
        return td

    def render(self, index: int, qpos: np.ndarray, tool_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Re-rendered clouds of trajectory ``index`` at the given states."""
        info = self.info(index)
        if self._renderer is None:
            self._renderer = SceneRenderer(self.root)
        return self._renderer.render(qpos, tool_pose, info["object"], info.get("support"))

    def __iter__(self) -> Iterator[Any]:
        for i in range(len(self)):
            yield self.trajectory(i)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def dataset_shards(root: str | Path) -> list[Path]:
    """The shard folders of a G2D-Pretrain folder (each readable by ``DemoDataset``)."""
    meta = read_pretrain_meta(root)
    for name in meta["shards"]:
        read_meta(Path(root) / name)
    return [Path(root) / name for name in meta["shards"]]
