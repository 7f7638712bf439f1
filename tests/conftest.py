"""Shared fixtures: one fresh DIRECT PyBullet client per test, torch on one thread for steady timings; tests
marked ``cuda`` skip where torch sees no CUDA GPU."""

from __future__ import annotations

import os

import pytest
import torch

os.environ.setdefault("RL_WARNINGS", "0")
torch.set_num_threads(1)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if torch.cuda.is_available():
        return
    skip = pytest.mark.skip(reason="needs a CUDA GPU (torch.cuda.is_available() is False)")
    for item in items:
        if item.get_closest_marker("cuda") is not None:
            item.add_marker(skip)


@pytest.fixture
def client():
    from dexcraft_pb.sim.client import make_client

    c = make_client()
    yield c
    c.disconnect()
