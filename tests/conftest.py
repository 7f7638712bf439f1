"""Shared fixtures: one fresh DIRECT PyBullet client per test, torch on one thread for steady timings."""

from __future__ import annotations

import os

import pytest
import torch

os.environ.setdefault("RL_WARNINGS", "0")
torch.set_num_threads(1)


@pytest.fixture
def client():
    from dexcraft_pb.sim.client import make_client

    c = make_client()
    yield c
    c.disconnect()
