from __future__ import annotations

from pathlib import Path

import numpy as np

from dexcraft_pb.demos.collect import record_episode
from dexcraft_pb.demos.dataset import DemoWriter
from dexcraft_pb.registration import make


def record_random_demos(root: Path, task: str, episodes: int, steps: int) -> Path:
    """A small point-cloud demo dataset of ``task``: seeded random arm and hand motions, ``steps`` long."""
    writer = DemoWriter(root, {"task": task, "hand": "leap", "source": "random", "obs_mode": "pointcloud"})
    with make(task, obs_mode="pointcloud", max_episode_steps=steps) as env:
        for seed in range(episodes):
            rng = np.random.default_rng(seed)
            traj, _ = record_episode(env, lambda o, i, r=rng: r.uniform(-0.05, 0.05, 22), seed)
            writer.add(traj)
    return root
