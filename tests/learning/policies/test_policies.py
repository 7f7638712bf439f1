from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dexcraft_pb.demos.collect import record_episode
from dexcraft_pb.demos.dataset import DemoWriter
from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.registration import make
from learning.policies.dense_gmm import SubgoalPolicy
from learning.policies.goal_diffusion import GoalDiffusionPolicy
from learning.train.run import train_level
from tests.learning.random_demos import record_random_demos

load_low_level = GoalDiffusionPolicy.from_run
load_high_level = SubgoalPolicy.from_run


def train_low_level(task, demos, out, steps, batch_size=None, progress=False, **overrides):
    return train_level(task, demos, out, "low", steps=steps, batch_size=batch_size, progress=progress,
                       overrides=overrides)


def train_high_level(task, demos, out, steps, batch_size=None, progress=False, **overrides):
    return train_level(task, demos, out, "high", steps=steps, batch_size=batch_size, progress=progress,
                       overrides=overrides)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    return record_random_demos(tmp_path_factory.mktemp("demos"), "lighter", episodes=2, steps=20)


def test_low_level_trains_loads_and_predicts(demos, tmp_path):
    summary = train_low_level("lighter", demos, tmp_path / "run", steps=30, batch_size=4, progress=False)
    assert summary["done"] and np.isfinite(summary["final_loss"])
    rows = (tmp_path / "run" / "loss.csv").read_text().strip().splitlines()[1:]
    losses = [float(r.split(",")[1]) for r in rows]
    assert losses[-1] < losses[0]
    policy = load_low_level(tmp_path / "run", task="lighter")
    from dexcraft_pb.demos.dataset import DemoDataset
    from learning.data.windows import DemoWindows

    batch = DemoWindows(DemoDataset(demos), batch_size=2).sample()
    chunk = policy.predict_chunk(batch["obs"], batch["goal_hand_kp"], generator=torch.Generator().manual_seed(0))
    again = policy.predict_chunk(batch["obs"], batch["goal_hand_kp"], generator=torch.Generator().manual_seed(0))
    assert chunk.shape == (2, 4, 22) and torch.equal(chunk, again)
    with pytest.raises(DexcraftError, match="trained on 'lighter'"):
        load_low_level(tmp_path / "run", task="pen")
    with pytest.raises(DexcraftError, match="another policy config"):  # resuming keeps the policy's config
        train_low_level("lighter", demos, tmp_path / "run", steps=30, batch_size=4, progress=False, goal_noise=0.03)


def test_goal_noise_perturbs_only_the_sub_goals_of_the_later_stages(demos):
    from dexcraft_pb.demos.dataset import DemoDataset
    from learning.data.windows import DemoWindows
    from learning.policies.goal_diffusion import GoalDiffusionPolicy, GoalDiffusionPolicyConfig

    torch.manual_seed(0)
    policy = GoalDiffusionPolicy(GoalDiffusionPolicyConfig(goal_noise=0.03, goal_rotation_noise_deg=10.0,
                                                           goal_noise_min_stage=1))
    windows = DemoWindows(DemoDataset(demos), batch_size=6)
    policy.fit_normalizers(windows.data)
    batch = windows.sample()
    batch["stage"] = torch.tensor([0, 0, 0, 1, 1, 2])
    seen = {}
    policy.net.compute_loss = lambda action, **inputs: seen.update(inputs) or torch.zeros(())
    policy.compute_loss(batch)
    goal = batch["goal_hand_kp"].to(torch.float32)
    assert torch.equal(seen["goal_hand_kp"][:3], goal[:3])  # grasp-stage sub-goals are left as recorded
    moved = (seen["goal_hand_kp"][3:] - goal[3:]).norm(dim=-1).mean(-1)
    assert (moved > 1e-4).all() and (moved < 0.2).all()


def test_bad_demo_folders(demos, tmp_path):
    with pytest.raises(DexcraftError, match="not 'pen'"):
        train_low_level("pen", demos, tmp_path / "x", steps=1, progress=False)
    meta = json.loads((demos / "meta.json").read_text())
    other = tmp_path / "shadow"
    other.mkdir()
    (other / "meta.json").write_text(json.dumps({**meta, "hand": "shadow", "num_trajectories": 0, "seeds": []}))
    with pytest.raises(DexcraftError, match="'shadow'-hand"):
        train_low_level("lighter", other, tmp_path / "y", steps=1, progress=False)


def test_demos_without_point_clouds_are_refused(tmp_path):
    root = tmp_path / "state_only"
    writer = DemoWriter(root, {"task": "pen", "hand": "leap", "source": "random", "obs_mode": "state"})
    with make("pen", max_episode_steps=5) as env:
        traj, _ = record_episode(env, lambda o, i: np.zeros(22), 0)
        writer.add(traj)
    with pytest.raises(DexcraftError, match="missing keys"):
        train_low_level("pen", root, tmp_path / "z", steps=1, progress=False)


def test_high_level_trains_and_predicts(demos, tmp_path):
    summary = train_high_level("lighter", demos, tmp_path / "high", steps=20, batch_size=2, progress=False)
    assert summary["done"] and np.isfinite(summary["final_loss"])
    policy = load_high_level(tmp_path / "high", task="lighter")
    from dexcraft_pb.demos.dataset import DemoDataset

    td = DemoDataset(demos).trajectory(0)[:3]
    gen = torch.Generator().manual_seed(1)
    goal = policy.predict(td["pointcloud"], td["point_labels"], td["hand_kp"], generator=gen)
    assert goal.shape == (3, 16, 3) and torch.isfinite(goal).all()
    with pytest.raises(DexcraftError, match="not a high-level run"):
        load_high_level(_low_run(demos, tmp_path))


def test_scene_point_choices_are_saved_and_kept_on_resume(demos, tmp_path):
    train_high_level("lighter", demos, tmp_path / "high", steps=2, batch_size=2, progress=False, scene_points=0)
    policy = load_high_level(tmp_path / "high")
    assert policy.config.scene_points == 0  # the whole cloud, not the laptop preset's 512
    from dexcraft_pb.demos.dataset import DemoDataset

    td = DemoDataset(demos).trajectory(0)[:2]
    goal = policy.predict(td["pointcloud"], td["point_labels"], td["hand_kp"], generator=torch.Generator())
    assert goal.shape == (2, 16, 3) and torch.isfinite(goal).all()
    with pytest.raises(DexcraftError, match="another policy config"):
        train_high_level("lighter", demos, tmp_path / "high", steps=4, batch_size=2, progress=False)
    train_low_level("lighter", demos, tmp_path / "low", steps=2, batch_size=2, progress=False, scene_points=128,
                    object_share=0.5)
    low = load_low_level(tmp_path / "low")
    assert (low.config.scene_points, low.config.object_share) == (128, 0.5)
    with pytest.raises(DexcraftError, match="another policy config"):
        train_low_level("lighter", demos, tmp_path / "low", steps=4, batch_size=2, progress=False)


def _low_run(demos, tmp_path):
    train_low_level("lighter", demos, tmp_path / "low", steps=2, batch_size=2, progress=False)
    return tmp_path / "low"


def test_train_and_eval_cli_end_to_end(demos, tmp_path):
    from learning.cli.main import main

    run = tmp_path / "run"
    for level in ("high", "low"):
        assert main(["train", level, "--task", "lighter", "--demos", str(demos), "--out", str(run / level),
                     "--steps", "3", "--batch-size", "2", "--json"]) == 0
    assert main(["eval", "--run", str(run), "--task", "lighter", "--episodes", "2", "--max-steps", "8",
                 "--subgoal-filter", "kalman", "--videos", "1", "--json"]) == 0
    info = json.loads((run / "eval_lighter" / "eval_info.json").read_text())
    assert info["aggregated"]["n_episodes"] == 2 and len(info["per_episode"]) == 2
    assert info["per_episode"][0]["length"] == 8 and info["video_paths"]
    # the same seeds give the same episodes
    assert main(["eval", "--run", str(run), "--task", "lighter", "--episodes", "2", "--max-steps", "8",
                 "--subgoal-filter", "kalman", "--videos", "0", "--out", str(tmp_path / "again")]) == 0
    again = json.loads((tmp_path / "again" / "eval_info.json").read_text())
    assert [r["sum_reward"] for r in again["per_episode"]] == [r["sum_reward"] for r in info["per_episode"]]
    # the most likely sub-goal instead of a sampled one
    assert main(["eval", "--run", str(run), "--task", "lighter", "--episodes", "1", "--max-steps", "8",
                 "--subgoal", "mode", "--videos", "0", "--out", str(tmp_path / "mode")]) == 0
    assert json.loads((tmp_path / "mode" / "eval_info.json").read_text())["subgoal"] == "mode"
    # replanning after 2 of the 4 actions of each chunk; more than n_action is refused
    assert main(["eval", "--run", str(run), "--task", "lighter", "--episodes", "1", "--max-steps", "8",
                 "--execute-steps", "2", "--videos", "0", "--out", str(tmp_path / "exec2")]) == 0
    assert json.loads((tmp_path / "exec2" / "eval_info.json").read_text())["execute_steps"] == 2
    assert main(["eval", "--run", str(run), "--task", "lighter", "--episodes", "1",
                 "--execute-steps", "5", "--out", str(tmp_path / "exec5")]) == 2
    assert not (tmp_path / "exec5").exists()
    # ground-truth sub-goals of the demos recorded from the same seeds, in a folder of their own
    # (seed 2 has no demo, as where the expert failed: it is skipped and counted, not an error)
    assert main(["eval", "--run", str(run), "--task", "lighter", "--episodes", "3", "--max-steps", "8",
                 "--seed", "0", "--oracle", str(demos), "--videos", "0"]) == 0
    oracle = json.loads((run / "eval_lighter_oracle" / "eval_info.json").read_text())
    assert oracle["oracle"] == str(demos) and oracle["seeds"] == [0, 1] and oracle["skipped_seeds"] == 1
    assert main(["eval", "--run", str(run), "--task", "lighter", "--episodes", "2", "--seed", "5",
                 "--oracle", str(demos), "--out", str(tmp_path / "no_demo")]) == 2  # no seed with a demo
    assert json.loads((run / "eval_lighter" / "eval_info.json").read_text()) == info


def test_kalman_smooths_and_restarts_on_a_stage_change():
    from learning.policies.hierarchical import SubgoalKalman

    kf = SubgoalKalman(48, stage_gate=0.05)
    rng = np.random.default_rng(0)
    truth = np.zeros((16, 3))
    filtered = [kf.update(truth + rng.normal(0, 0.01, (16, 3))) for _ in range(30)]
    assert np.abs(filtered[-1]).mean() < 0.006  # well below the 0.01 measurement noise
    jump = np.full((16, 3), 0.3)
    np.testing.assert_allclose(kf.update(jump), jump)  # a new stage: no blending with the old sub-goal


def test_oracle_sub_goals_follow_the_hand_and_the_task_stage():
    from learning.policies.goal_diffusion import GoalDiffusionPolicy, GoalDiffusionPolicyConfig
    from learning.policies.hierarchical import HierarchicalPolicy

    low = GoalDiffusionPolicy(GoalDiffusionPolicyConfig(preset="laptop"))
    oracle = np.stack([np.full((16, 3), v) for v in (0.0, 1.0, 2.0)])
    policy = HierarchicalPolicy(low, oracle=oracle, oracle_threshold=0.03, oracle_rule="stage")

    def subgoal(obs, info):
        return policy._oracle_subgoal(policy.state, obs, info)

    far = {"hand_kp": np.full((16, 3), 5.0)}
    assert subgoal(far, {"stage": 0})[0, 0] == 0.0  # not there yet: keep the first sub-goal
    assert subgoal({"hand_kp": np.full((16, 3), 0.01)}, {"stage": 0})[0, 0] == 1.0  # reached it
    assert subgoal(far, {"stage": 2})[0, 0] == 2.0  # the task moved on: so does the oracle
    assert subgoal(far, {"stage": 1})[0, 0] == 2.0  # never back
    policy.reset()
    assert subgoal(far, None)[0, 0] == 0.0


def test_execute_steps_replans_after_k_actions_of_each_chunk():
    from learning.policies.goal_diffusion import GoalDiffusionPolicy, GoalDiffusionPolicyConfig
    from learning.policies.hierarchical import HierarchicalPolicy

    low = GoalDiffusionPolicy(GoalDiffusionPolicyConfig(preset="laptop"))
    calls = []

    def chunk(window, goal, generator=None):  # action i of call c is c + i / 10
        calls.append(len(calls))
        return torch.tensor([[[len(calls) - 1 + i / 10] * 22 for i in range(4)]])

    low.predict_chunk = chunk
    obs = {key: np.zeros(shape) for key, shape in (("pointcloud", (8, 3)), ("point_labels", (8, 2)),
           ("hand_kp", (16, 3)), ("qpos", (22,)), ("qvel", (22,)), ("prev_target", (22,)), ("eef_pose", (7,)))}
    oracle = np.full((1, 16, 3), 1.0)
    for k, expected in ((None, [0.0, 0.1, 0.2, 0.3, 1.0, 1.1]), (2, [0.0, 0.1, 1.0, 1.1, 2.0, 2.1])):
        calls.clear()
        policy = HierarchicalPolicy(low, oracle=oracle, execute_steps=k)
        np.testing.assert_allclose([policy.act(obs, {"stage": 0})[0] for _ in range(6)], expected, atol=1e-6)
    with pytest.raises(ValueError, match="execute_steps"):
        HierarchicalPolicy(low, oracle=oracle, execute_steps=5)


def test_each_episode_draws_its_own_sampling_noise():
    from learning.policies.goal_diffusion import GoalDiffusionPolicy, GoalDiffusionPolicyConfig
    from learning.policies.hierarchical import HierarchicalPolicy

    low = GoalDiffusionPolicy(GoalDiffusionPolicyConfig(preset="laptop"))

    def first_draw(episode_seed, policy_seed=3):
        policy = HierarchicalPolicy(low, oracle=np.zeros((1, 16, 3)), seed=policy_seed)
        policy.reset(episode_seed)
        return torch.randn(4, generator=policy.generator)

    assert torch.equal(first_draw(100), first_draw(100))  # the same episode replays exactly
    assert not torch.equal(first_draw(100), first_draw(101))  # the next episode is not a copy of it
    assert not torch.equal(first_draw(100), first_draw(100, policy_seed=4))  # nor is another policy seed's


def test_the_papers_oracle_rule_follows_the_end_effector_only():
    from learning.policies.goal_diffusion import GoalDiffusionPolicy, GoalDiffusionPolicyConfig
    from learning.policies.hierarchical import HierarchicalPolicy

    low = GoalDiffusionPolicy(GoalDiffusionPolicyConfig(preset="laptop"))
    oracle = np.stack([np.full((16, 3), v) for v in (0.0, 1.0, 2.0)])
    policy = HierarchicalPolicy(low, oracle=oracle)  # "reach", 2 cm on the palm keypoint

    def subgoal(obs, info):
        return policy._oracle_subgoal(policy.state, obs, info)
    far = np.full((16, 3), 5.0)
    assert subgoal({"hand_kp": far}, {"stage": 2})[0, 0] == 0.0  # the task's stage is not read
    palm_there = far.copy()
    palm_there[0] = (0.015, 0.0, 0.0)  # the end-effector within 2 cm, the fingers elsewhere
    assert subgoal({"hand_kp": palm_there}, None)[0, 0] == 1.0
    assert subgoal({"hand_kp": far}, None)[0, 0] == 1.0  # never back
