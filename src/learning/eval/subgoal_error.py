"""How far a high level's sub-goals land from a demo dataset's labels, per task stage.

Run on demos the high level never saw (e.g. expert demos collected from the evaluation seeds), this is the high
level's validation error; on its own training demos, how well it fits them. Each frame's sub-goal label is the
demo's ``goal_hand_kp`` (the hand keypoints at the end of the frame's stage); the error is the mean distance
over the 16 keypoints and the distance between the keypoint centroids, in metres.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from dexcraft_pb.demos.dataset import DemoDataset
from dexcraft_pb.keys import STAGE_NAMES
from learning.data.keys import GOAL_HAND_KP, HAND_KP, POINT_LABELS, POINTCLOUD, STAGE
from learning.policies.dense_gmm import SubgoalPolicy

FRAME_KEYS = (POINTCLOUD, POINT_LABELS, HAND_KP, GOAL_HAND_KP, STAGE)


@torch.no_grad()
def subgoal_errors(policy: SubgoalPolicy, dataset: DemoDataset, stride: int = 10, mode: bool = False,
                   seed: int = 0, batch_size: int = 32) -> dict[str, Any]:
    """Sub-goal error of ``policy`` on every ``stride``-th frame of every trajectory of ``dataset``.

    ``mode``: the most likely anchor's sub-goal instead of a sampled one. Same seed, same figures.
    Returns ``{"n_frames", "stride", "subgoal", "all": {...}, "stages": {name: {...}}}`` where each ``{...}`` is
    ``{"n", "keypoint_m", "centroid_m"}`` (means; None for a stage with no frames).
    """
    if stride < 1:
        raise ValueError(f"stride must be at least 1, got {stride}")
    generator = torch.Generator().manual_seed(seed)
    keypoint, centroid, stages = [], [], []
    for trajectory in dataset:
        frames = trajectory.select(*FRAME_KEYS)[::stride]
        for start in range(0, frames.shape[0], batch_size):
            part = frames[start:start + batch_size]
            predicted = policy.predict(part[POINTCLOUD], part[POINT_LABELS], part[HAND_KP], mode=mode,
                                       generator=generator)
            label = part[GOAL_HAND_KP].to(torch.float32)
            keypoint.append((predicted - label).norm(dim=-1).mean(-1))
            centroid.append((predicted.mean(-2) - label.mean(-2)).norm(dim=-1))
            stages.append(part[STAGE])
    if not keypoint:
        raise ValueError("the dataset holds no frames")
    keypoint_m, centroid_m = torch.cat(keypoint).numpy(), torch.cat(centroid).numpy()
    stage = torch.cat(stages).numpy()

    def summary(mask: np.ndarray) -> dict[str, Any]:
        n = int(mask.sum())
        return {"n": n, "keypoint_m": float(keypoint_m[mask].mean()) if n else None,
                "centroid_m": float(centroid_m[mask].mean()) if n else None}

    return {"n_frames": len(stage), "stride": stride, "subgoal": "mode" if mode else "sample",
            "all": summary(np.ones(len(stage), dtype=bool)),
            "stages": {name: summary(stage == s) for s, name in enumerate(STAGE_NAMES)}}
