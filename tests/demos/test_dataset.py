from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dexcraft_pb.demos.collect import record_episode, replay
from dexcraft_pb.demos.dataset import (
    DatasetError,
    DemoDataset,
    DemoWriter,
    relabel_subgoals,
    rule_labels,
    subgoal_rule,
)
from dexcraft_pb.demos.subgoals import stage_end_frames, subgoal_frames, subgoal_labels, subgoal_stages
from dexcraft_pb.registration import make


def test_subgoal_labels_on_a_synthetic_trajectory():
    stage = np.array([0, 0, 0, 1, 1, 2, 2, 2])
    kp = np.arange(8, dtype=float)[:, None, None] * np.ones((8, 16, 3))
    np.testing.assert_array_equal(subgoal_frames(stage), [3, 3, 3, 5, 5, 7, 7, 7])
    goal = subgoal_labels(kp, stage)
    assert goal[0, 0, 0] == 3 and goal[3, 0, 0] == 5 and goal[7, 0, 0] == 7
    assert stage_end_frames(stage) == [3, 5, 7]
    np.testing.assert_array_equal(subgoal_frames(np.zeros(4, int)), [3, 3, 3, 3])  # never grasped
    with pytest.raises(ValueError, match="non-decreasing"):
        subgoal_frames(np.array([0, 1, 0]))


def test_aligning_subgoal_runs_on_to_the_closest_approach():
    # The tool enters the 4 cm tolerance at frame 4 (stage 2) and comes closest to the goal at frame 6.
    stage = np.array([0, 0, 1, 1, 2, 2, 2, 2])
    distance = np.array([0.3, 0.3, 0.2, 0.1, 0.039, 0.02, 0.001, 0.005])
    tool = np.zeros((8, 7))
    tool[:, 0], tool[:, 6] = distance, 1.0
    goal = np.tile([0.0, 0, 0, 0, 0, 0, 1], (8, 1))
    np.testing.assert_array_equal(subgoal_stages(stage, tool, goal), [0, 0, 1, 1, 1, 1, 2, 2])
    kp = np.arange(8, dtype=float)[:, None, None] * np.ones((8, 16, 3))
    labels = subgoal_labels(kp, stage, "closest-approach", tool, goal)
    assert labels[0, 0, 0] == 2 and labels[2, 0, 0] == 6 and labels[5, 0, 0] == 6 and labels[6, 0, 0] == 7
    assert stage_end_frames(stage, "closest-approach", tool, goal) == [2, 6, 7]
    assert stage_end_frames(stage, "first-aligned", tool, goal) == stage_end_frames(stage) == [2, 4, 7]
    # Rotation counts in units of its tolerance (30°): frame 6 turned 20° off is farther than frame 5.
    tool[6, 3:] = [0.0, 0.0, np.sin(np.radians(10)), np.cos(np.radians(10))]
    assert stage_end_frames(stage, "closest-approach", tool, goal) == [2, 7]  # the last frame is the closest
    tool[7, 0] = 0.03
    assert stage_end_frames(stage, "closest-approach", tool, goal) == [2, 5, 7]
    with pytest.raises(ValueError, match="needs the tool and goal poses"):
        subgoal_labels(kp, stage, "closest-approach")
    with pytest.raises(ValueError, match="unknown sub-goal rule"):
        subgoal_labels(kp, stage, "middle")
    # Never aligned: the task's stages stand.
    np.testing.assert_array_equal(subgoal_stages(np.minimum(stage, 1), tool, goal), np.minimum(stage, 1))
    with pytest.raises(ValueError, match=r"\(T, 7\)"):
        subgoal_stages(stage, tool[:, :3], goal)


def _random_policy(seed: int):
    rng = np.random.default_rng(seed)
    return lambda obs, info: rng.uniform(-0.05, 0.05, size=22)


def _write(tmp_path, n=2, steps=12, obs_mode="pointcloud"):
    root = tmp_path / "ds"
    writer = DemoWriter(root, {"task": "lighter", "hand": "leap", "source": "random", "obs_mode": obs_mode})
    with make("lighter", obs_mode=obs_mode, max_episode_steps=steps) as env:
        for seed in range(n):
            traj, _ = record_episode(env, _random_policy(seed), seed)
            writer.add(traj)
    return root


def test_round_trip_and_slice_windows(tmp_path):
    from torchrl.data import LazyTensorStorage, SliceSampler, TensorDictReplayBuffer

    root = _write(tmp_path)
    ds = DemoDataset(root)
    assert len(ds) == 2 and ds.lengths() == [12, 12]
    td = ds.load_all()
    assert td.batch_size[0] == 24 and td["pointcloud"].dtype.is_floating_point
    assert td["pointcloud"].shape[1:] == (1024, 3) and td["goal_hand_kp"].shape[1:] == (16, 3)
    assert td["episode"].unique().tolist() == [0, 1]
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(len(td)), batch_size=8,
                                sampler=SliceSampler(slice_len=4, traj_key="episode"))
    rb.extend(td)
    batch = rb.sample().view(-1, 4)
    assert (batch["episode"] == batch["episode"][:, :1]).all()  # windows never cross trajectories
    assert ((batch["step"][:, 1:] - batch["step"][:, :-1]) == 1).all()


def test_replay_reproduces_observations(tmp_path):
    root = _write(tmp_path, n=1, steps=10, obs_mode="state")
    ds = DemoDataset(root)
    success, observations = replay(ds, 0)
    stored = ds.trajectory(0)
    assert success == bool(stored["success"][-1])
    for t, obs in enumerate(observations):
        np.testing.assert_array_equal(obs["qpos"], stored["qpos"][t].numpy())
        np.testing.assert_array_equal(obs["hand_kp"], stored["hand_kp"][t].numpy())


def test_relabel_rewrites_stale_labels_in_place(tmp_path):
    from learning.cli.main import main

    root = _write(tmp_path, n=2, steps=6, obs_mode="state")
    assert DemoDataset(root).meta["subgoals"] == "first-aligned"
    fresh = DemoDataset(root).trajectory(1)["goal_hand_kp"].numpy()
    label_file = root / "traj_000001" / "goal_hand_kp.memmap"
    label_file.write_bytes(bytes(label_file.stat().st_size))  # stale labels: all zeros
    assert relabel_subgoals(root) == 1
    np.testing.assert_array_equal(DemoDataset(root).trajectory(1)["goal_hand_kp"].numpy(), fresh)
    assert not list(root.rglob(".tmp-*"))
    # Random episodes never align, so the closest-approach rule gives the same labels; the rule is recorded.
    assert main(["demos", "relabel", str(root), "--rule", "closest-approach", "--json"]) == 0
    assert DemoDataset(root).meta["subgoals"] == "closest-approach"
    assert relabel_subgoals(root, "first-aligned") == 0
    with pytest.raises(DatasetError, match="unknown sub-goal rule"):
        relabel_subgoals(root, "middle")


def test_a_relabelled_set_keeps_its_rule_when_collection_resumes(tmp_path):
    from dexcraft_pb.demos.collect import collect_expert_demos

    root = tmp_path / "demos"
    collect_expert_demos("pliers", 1, root, obs_mode="state", progress=False)
    relabel_subgoals(root, "closest-approach")
    collect_expert_demos("pliers", 2, root, obs_mode="state", progress=False)
    dataset = DemoDataset(root)
    assert len(dataset) == 2 and subgoal_rule(dataset.meta) == "closest-approach"
    added = dataset.trajectory(1)
    expected = rule_labels(added, "closest-approach")
    assert not np.array_equal(expected, rule_labels(added, "first-aligned"))  # the rules disagree on this demo
    np.testing.assert_array_equal(added["goal_hand_kp"].numpy(), expected)
    assert relabel_subgoals(root, "closest-approach") == 0  # nothing was left to relabel


def test_truncated_and_foreign_folders_fail_clearly(tmp_path):
    with pytest.raises(DatasetError, match=r"no meta\.json"):
        DemoDataset(tmp_path)
    (tmp_path / "meta.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(DatasetError, match="not a dexcraft demo dataset"):
        DemoDataset(tmp_path)
    root = _write(tmp_path, n=1, steps=5, obs_mode="state")
    victim = next((root / "traj_000000").rglob("qpos.memmap"))
    victim.write_bytes(victim.read_bytes()[:10])
    with pytest.raises(DatasetError, match="truncated or corrupt"):
        DemoDataset(root).trajectory(0)


def test_writer_resumes_and_drops_partial_trajectories(tmp_path):
    root = _write(tmp_path, n=1, steps=5, obs_mode="state")
    (root / ".tmp-000001-999").mkdir()  # what a killed writer leaves behind
    writer = DemoWriter(root, {"task": "lighter", "hand": "leap", "source": "random", "obs_mode": "state"})
    assert len(writer) == 1 and not list(root.glob(".tmp-*"))
    with pytest.raises(DatasetError, match="task"):
        DemoWriter(root, {"task": "pen", "hand": "leap", "source": "random", "obs_mode": "state"})


def test_reobserve_renders_clouds_and_refuses_a_changed_scene(tmp_path):
    from dexcraft_pb.demos.collect import reobserve_demos

    root = _write(tmp_path, n=2, steps=8, obs_mode="state")
    out = tmp_path / "clouds"
    summary = reobserve_demos(root, out, obs_mode="pointcloud", progress=False)
    assert summary["num_trajectories"] == 2
    clouds, states = DemoDataset(out, required_keys=("pointcloud", "point_labels")), DemoDataset(root)
    assert clouds.meta["obs_mode"] == "pointcloud" and clouds.meta["seeds"] == states.meta["seeds"]
    for index in range(2):
        np.testing.assert_array_equal(clouds.trajectory(index)["qpos"], states.trajectory(index)["qpos"])
        np.testing.assert_array_equal(clouds.trajectory(index)["action"], states.trajectory(index)["action"])
    # A trajectory that no longer replays to its states (here: its seed was changed) is refused.
    meta = json.loads((root / "meta.json").read_text())
    meta["seeds"] = [s + 100 for s in meta["seeds"]]
    (root / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="does not replay"):
        reobserve_demos(root, tmp_path / "other", progress=False)


def test_a_dataset_written_to_a_relative_folder_reads_back(tmp_path, monkeypatch):
    from dexcraft_pb.demos.dataset import DemoDataset
    from tests.learning.random_demos import record_random_demos

    monkeypatch.chdir(tmp_path)  # tox and users pass relative --out folders
    record_random_demos(Path("relative_demos"), "pliers", episodes=1, steps=3)
    assert len(DemoDataset(tmp_path / "relative_demos")) == 1
