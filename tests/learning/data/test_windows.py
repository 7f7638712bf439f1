from __future__ import annotations

import pytest
import torch

from dexcraft_pb.demos.dataset import DemoDataset
from learning.data.normalizer import MinMaxNormalizer
from learning.data.windows import DemoWindows, pad_trajectory, state_vector
from tests.learning.random_demos import record_random_demos


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return DemoDataset(record_random_demos(tmp_path_factory.mktemp("ds"), "pen", episodes=3, steps=20))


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


def test_state_normalizer_does_not_blow_up_features_the_demos_held_still():
    from learning.policies.goal_diffusion import GoalDiffusionPolicy, GoalDiffusionPolicyConfig

    policy = GoalDiffusionPolicy(GoalDiffusionPolicyConfig(preset="laptop"))
    states = torch.zeros(50, 73)
    states[:, 0] = torch.linspace(-1.0, 1.0, 50)  # one moving joint, 72 that never move
    policy.state_norm.fit(states)
    drifted = torch.zeros(1, 73)
    drifted[0, 1:] = 0.005  # a few milliradians of drift in a rollout
    assert policy.state_norm.normalize(drifted)[0, 1:].abs().max() <= 0.1 + 1e-6
    assert policy.state_norm.normalize(states)[:, 0].abs().max() <= 1 + 1e-6


def test_random_point_subset_keeps_one_subset_per_window():
    from learning.data.augment import jitter, random_point_subset

    points = torch.randn(3, 2, 50, 3)
    points[:, 1] = points[:, 0] + 1.0  # frame 1 is frame 0 shifted: a shared subset keeps the shift
    labels = torch.nn.functional.one_hot(torch.randint(0, 2, (3, 2, 50)), 2).float()
    sub, sub_labels = random_point_subset(points, labels, 20, torch.Generator().manual_seed(0))
    assert sub.shape == (3, 2, 20, 3) and sub_labels.shape == (3, 2, 20, 2)
    torch.testing.assert_close(sub[:, 1], sub[:, 0] + 1.0)
    for b in range(3):  # every kept point (and its label) is a distinct point of its own cloud
        match = (sub[b, 0][:, None] == points[b, 0][None]).all(-1)
        assert (match.sum(1) == 1).all() and len(set(match.float().argmax(1).tolist())) == 20
        torch.testing.assert_close(sub_labels[b, 0], labels[b, 0][match.float().argmax(1)])
    again, _ = random_point_subset(points, labels, 20, torch.Generator().manual_seed(0))
    torch.testing.assert_close(again, sub)  # same generator, same subset
    assert random_point_subset(points, labels, 0)[0] is points and random_point_subset(points, labels, 99)[0] is points
    assert jitter(points, 0.0) is points and not torch.equal(jitter(points, 0.01), points)


@pytest.mark.parametrize("n_object, expected_objects", [(4, 4), (30, 10), (95, 15)])
def test_object_share_reserves_object_points(n_object, expected_objects):
    from learning.data.augment import random_point_subset

    # 100-point clouds (two frames of one window) with n_object object points: keep 20, half for objects
    is_object = torch.zeros(1, 2, 100, dtype=torch.long)
    is_object[..., :n_object] = 1
    labels = torch.stack([is_object, 1 - is_object], -1).float()
    points = torch.randn(1, 2, 100, 3)
    sub, sub_labels = random_point_subset(points, labels, 20, torch.Generator().manual_seed(0), object_share=0.5)
    assert sub.shape == (1, 2, 20, 3)
    # up to 10 reserved object points; 95 objects leave only 5 other points, so objects fill the rest
    assert sub_labels[..., 0].sum(-1).tolist() == [[expected_objects, expected_objects]]
    for f in range(2):  # distinct points of the frame's own cloud, labels carried along
        match = (sub[0, f][:, None] == points[0, f][None]).all(-1)
        assert (match.sum(1) == 1).all() and len(set(match.float().argmax(1).tolist())) == 20
        torch.testing.assert_close(sub_labels[0, f], labels[0, f][match.float().argmax(1)])
    again, _ = random_point_subset(points, labels, 20, torch.Generator().manual_seed(0), object_share=0.5)
    torch.testing.assert_close(again, sub)
    other, _ = random_point_subset(points, labels, 20, torch.Generator().manual_seed(1), object_share=0.5)
    assert not torch.equal(other, sub)  # the reserved points are drawn at random, not the first ones


def test_goal_perturbation_is_a_rigid_motion_of_the_requested_size():
    from learning.data.augment import perturb_keypoints

    keypoints = 0.05 * torch.randn(2000, 16, 3)
    assert perturb_keypoints(keypoints, 0.0, 0.0) is keypoints
    moved = perturb_keypoints(keypoints, 0.03, 10.0, torch.Generator().manual_seed(0))
    # rigid: the hand's shape is kept, only its pose changes
    torch.testing.assert_close(torch.cdist(moved, moved), torch.cdist(keypoints, keypoints), atol=1e-5, rtol=0)
    shift = moved.mean(1) - keypoints.mean(1)
    assert abs(shift.std().item() - 0.03) < 0.002 and abs(shift.mean().item()) < 0.002
    turned = perturb_keypoints(keypoints, 0.0, 10.0, torch.Generator().manual_seed(0))
    torch.testing.assert_close(turned.mean(1), keypoints.mean(1), atol=1e-6, rtol=0)  # about the centroid
    centred, turned_centred = keypoints - keypoints.mean(1, keepdim=True), turned - turned.mean(1, keepdim=True)
    # the best-fit rotation angle of each set: Gaussian angles of std 10 deg have an RMS of 10 deg
    u, _, vt = torch.linalg.svd(centred.transpose(1, 2) @ turned_centred)
    rotation = u @ vt
    angle = torch.rad2deg(torch.arccos(((rotation.diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2).clamp(-1, 1)))
    assert abs(angle.pow(2).mean().sqrt().item() - 10.0) < 1.0
    again = perturb_keypoints(keypoints, 0.03, 10.0, torch.Generator().manual_seed(0))
    torch.testing.assert_close(again, moved)  # same generator, same perturbation
