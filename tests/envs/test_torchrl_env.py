from __future__ import annotations

import functools

import numpy as np
import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

from dexcraft_pb.envs.torchrl_env import DexCraftEnv
from dexcraft_pb.tasks import TASK_NAMES


@pytest.mark.parametrize("task", TASK_NAMES)
def test_check_env_specs_state(task):
    env = DexCraftEnv(task)
    try:
        check_env_specs(env, seed=0)
        assert type(env) is DexCraftEnv  # not silently wrapped (no frame_skip attribute)
    finally:
        env.close()


def test_check_env_specs_pointcloud_and_rgb():
    for mode in ("pointcloud", "rgb"):
        env = DexCraftEnv("pliers", obs_mode=mode)
        try:
            check_env_specs(env, seed=0)
        finally:
            env.close()


def test_normalized_actions_round_trip():
    raw, norm = DexCraftEnv("lighter"), DexCraftEnv("lighter", normalized_actions=True)
    try:
        assert torch.allclose(norm.action_spec.space.high, torch.ones(22))
        raw.set_seed(3)
        norm.set_seed(3)
        td_raw, td_norm = raw.reset(), norm.reset()
        action = torch.linspace(-0.1, 0.1, 22)
        td_raw["action"] = action
        td_norm["action"] = action / torch.as_tensor(raw._bounds, dtype=torch.float32)
        a = raw.step(td_raw)["next", "qpos"]
        b = norm.step(td_norm)["next", "qpos"]
        torch.testing.assert_close(a, b)
    finally:
        raw.close()
        norm.close()


def test_same_seed_same_rollout():
    outs = []
    for _ in range(2):
        env = DexCraftEnv("stapler")
        env.set_seed(7)
        torch.manual_seed(0)
        outs.append(env.rollout(6)["next", "qpos"])
        env.close()
    torch.testing.assert_close(outs[0], outs[1], rtol=0, atol=0)


def test_serial_parallel_and_collector():
    factory = functools.partial(DexCraftEnv, "dispenser")
    serial = SerialEnv(2, factory)
    try:
        check_env_specs(serial, seed=0)
    finally:
        serial.close()
    parallel = ParallelEnv(2, factory, mp_start_method="spawn")
    try:
        td = parallel.rollout(3)
        assert td.batch_size == torch.Size([2, 3])
        assert np.isfinite(td["next", "qpos"].numpy()).all()
    finally:
        parallel.close()
    collector = Collector(factory, policy=None, frames_per_batch=8, total_frames=16)
    try:
        batches = [b for b in collector]
        assert len(batches) == 2 and batches[0].numel() == 8
        assert "pointcloud" not in batches[0]
    finally:
        collector.shutdown()
