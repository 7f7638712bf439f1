from __future__ import annotations

import numpy as np
import pytest
import torch

from dexcraft_pb.demos.collect import record_episode
from dexcraft_pb.demos.dataset import DemoDataset, DemoWriter
from dexcraft_pb.registration import make
from learning.data.normalizer import MinMaxNormalizer
from learning.data.windows import DemoWindows, pad_trajectory, state_vector


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    writer = DemoWriter(root, {"task": "pen", "hand": "leap", "source": "random", "obs_mode": "pointcloud"})
    with make("pen", obs_mode="pointcloud", max_episode_steps=20) as env:
        for seed in range(3):
            rng = np.random.default_rng(seed)
            traj, _ = record_episode(env, lambda o, i, r=rng: r.uniform(-0.05, 0.05, 22), seed)
            writer.add(traj)
    return DemoDataset(root)


def test_padding_keeps_every_real_step_and_flags_the_rest(dataset):
    td = dataset.trajectory(0)
    padded = pad_trajectory(td, n_obs=2, horizon=16)
    assert padded.batch_size[0] == 1 + 20 + 14
    assert padded["is_pad"].sum() == 15 and not padded["is_pad"][1:21].any()
    torch.testing.assert_close(padded["qpos"][1:21], td["qpos"])
    assert (padded["action"][21:] == 0).all()
    # The last real step is the current observation (index n_obs - 1) of the last full window.
    last_window_start = padded.batch_size[0] - 16
    assert last_window_start + 1 == 20


def test_windows_have_the_batch_layout_and_stay_in_one_trajectory(dataset):
    torch.manual_seed(0)
    windows = DemoWindows(dataset, n_obs=2, horizon=16, batch_size=8)
    batch = windows.sample()
    assert batch["obs", "pointcloud"].shape == (8, 2, 1024, 3)
    assert batch["obs", "qpos"].shape == (8, 2, 22)
    assert batch["action"].shape == (8, 16, 22) and batch["goal_hand_kp"].shape == (8, 16, 3)
    flat = windows.buffer.sample().view(8, 16)
    assert (flat["episode"] == flat["episode"][:, :1]).all()
    assert ((flat["step"][:, 1:] - flat["step"][:, :-1]) == 1).all()
    assert state_vector(batch["obs"]).shape == (8, 2, 73)


def test_normalizer_maps_to_unit_range_and_back():
    data = torch.randn(100, 5) * torch.tensor([1.0, 10.0, 0.1, 0.0, 3.0]) + 2.0
    norm = MinMaxNormalizer(5).fit(data)
    z = norm.normalize(data)
    assert z.min() >= -1 - 1e-5 and z.max() <= 1 + 1e-5
    torch.testing.assert_close(norm.unnormalize(z), data, atol=1e-4, rtol=1e-4)
    state = MinMaxNormalizer(5)
    state.load_state_dict(norm.state_dict())
    torch.testing.assert_close(state.normalize(data), z)
    with pytest.raises(ValueError, match="NaN"):
        MinMaxNormalizer(2).fit(torch.tensor([[float("nan"), 0.0]]))
