"""The Cond-5 ablation (``hp_cond5``): 5 keypoints by FK of the recorded joint states, trained and evaluated."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from dexcraft_pb.demos.collect import collect_expert_demos
from dexcraft_pb.demos.dataset import DemoDataset, subgoal_rule
from dexcraft_pb.demos.subgoals import subgoal_frames
from dexcraft_pb.episodes import Episode, Recorder
from dexcraft_pb.registration import make
from dexcraft_pb.robots.joint_orders import LEAP_KEYPOINT_LINKS
from learning.cli.main import main
from learning.data.cond5 import COND5_LINKS, Cond5Demos, QposKeypoints
from learning.policies.dense_gmm import SubgoalPolicyConfig
from learning.policies.goal_diffusion import GoalDiffusionPolicyConfig
from learning.policies.hp_cond5.config import Cond5DiffusionConfig, Cond5SubgoalConfig
from learning.policies.hp_cond5.model import Cond5DiffusionPolicy, Cond5SubgoalPolicy
from tests.learning.random_demos import record_random_demos

TOL_M = 1e-5


@pytest.fixture(scope="module")
def expert_demo(tmp_path_factory):
    """One recorded expert episode of pliers (state observations: the keypoints and joint states)."""
    root = tmp_path_factory.mktemp("expert")
    collect_expert_demos("pliers", 1, root, obs_mode="state", progress=False)
    return DemoDataset(root)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    return record_random_demos(tmp_path_factory.mktemp("demos"), "pen", episodes=2, steps=12)


class LinkPositions(Recorder):
    """The simulator's own world positions of links (PyBullet ``getLinkState``) at each observation."""

    def __init__(self, links: tuple[str, ...]) -> None:
        self.links, self.qpos, self.positions = links, [], []

    def before_step(self, env, obs, action) -> None:
        self.qpos.append(obs["qpos"].copy())
        self.positions.append(env.robot.link_positions(self.links))


def test_the_five_keypoints_are_fk_of_the_recorded_joint_states(expert_demo):
    td = expert_demo.trajectory(0)
    qpos, stored = td["qpos"], td["hand_kp"].numpy()
    five = QposKeypoints()(qpos).numpy()
    assert five.shape == (len(td), 5, 3) and five.dtype == np.float32
    # only the palm is among the stored 16: those hold the distal links' origins, not the fingertip frames
    shared = [link for link in COND5_LINKS if link in LEAP_KEYPOINT_LINKS]
    assert shared == ["palm_lower"]
    for link in shared:
        assert np.abs(five[:, COND5_LINKS.index(link)] - stored[:, LEAP_KEYPOINT_LINKS.index(link)]).max() < TOL_M
    # the same FK with the 16 links reproduces every stored keypoint
    assert np.abs(QposKeypoints(16)(qpos).numpy() - stored).max() < TOL_M
    # the tip frames: replaying the episode's actions from its seed, FK of qpos = PyBullet's link positions
    tips = tuple(link for link in COND5_LINKS if link not in LEAP_KEYPOINT_LINKS)
    sim = LinkPositions(tips)
    with make("pliers", obs_mode="state") as env:
        episode = Episode(env, expert_demo.meta["seeds"][0], [sim])
        for action in td["action"].numpy():
            if episode.step(action):
                break
    assert np.array_equal(np.stack(sim.qpos), qpos.numpy())  # the replay is that episode
    tip_index = [COND5_LINKS.index(link) for link in tips]
    assert np.abs(five[:, tip_index] - np.stack(sim.positions)).max() < TOL_M
    # the tips are not the distal origins the 16 hold (centimetres apart)
    assert np.linalg.norm(five[:, 1] - stored[:, LEAP_KEYPOINT_LINKS.index("fingertip")], axis=-1).min() > 0.03


def test_the_sub_goal_labels_are_the_five_keypoints_at_the_sets_sub_goal_frames(expert_demo):
    td = expert_demo.trajectory(0)
    cond5 = Cond5Demos(expert_demo).trajectory(0)
    five = QposKeypoints()(td["qpos"])
    assert torch.equal(cond5["hand_kp"], five)
    assert subgoal_rule(expert_demo.meta) == "first-aligned"  # the set's rule: the task's own stages
    frames = subgoal_frames(td["stage"].numpy())
    assert len(set(frames.tolist())) == 3  # grasp, align, trigger sub-goals
    assert torch.equal(cond5["goal_hand_kp"], five[frames])
    # the same frames as the stored 16-keypoint labels: their palms agree
    assert (cond5["goal_hand_kp"][:, 0] - td["goal_hand_kp"][:, 0]).abs().max() < TOL_M
    assert torch.equal(cond5["action"], td["action"])


@pytest.mark.parametrize("preset", ["laptop", "paper"])
def test_the_presets_are_hp_scratchs_but_for_the_keypoint_count(preset):
    def flat(d, prefix=""):
        return {k: v for key, value in d.items()
                for k, v in (flat(value, f"{prefix}{key}.").items() if isinstance(value, dict)
                             else {f"{prefix}{key}": value}.items())}

    for cond5, scratch in ((Cond5SubgoalConfig(preset=preset), SubgoalPolicyConfig(preset=preset)),
                           (Cond5DiffusionConfig(preset=preset), GoalDiffusionPolicyConfig(preset=preset))):
        a, b = flat(cond5.to_dict()), flat(scratch.to_dict())
        assert a.keys() == b.keys()
        differ = {key for key in a if a[key] != b[key]}
        assert differ and all(key.endswith("num_keypoints") for key in differ)
        assert all(a[key] == 5 and b[key] == 16 for key in differ)
        assert type(cond5).from_dict(json.loads(json.dumps(cond5.to_dict()))).to_dict() == cond5.to_dict()
        assert cond5.training == scratch.training
    with pytest.raises(ValueError, match="5 keypoints"):
        Cond5DiffusionConfig(num_keypoints=16)
    with pytest.raises(ValueError, match="5 keypoints"):
        dataclasses.replace(Cond5SubgoalConfig(), num_keypoints=16)


def test_both_levels_train_on_the_five_keypoints_of_the_demos(demos):
    dataset = DemoDataset(demos)
    fk = QposKeypoints()
    frames = Cond5SubgoalPolicy.make_sampler(dataset, Cond5SubgoalConfig(), batch_size=4)
    assert torch.equal(frames.data["hand_kp"], fk(torch.cat([td["qpos"] for td in dataset])))
    assert frames.sample()["goal_hand_kp"].shape == (4, 5, 3)
    windows = Cond5DiffusionPolicy.make_sampler(dataset, Cond5DiffusionConfig(), batch_size=3)
    batch = windows.sample()
    assert batch["obs", "hand_kp"].shape == (3, 2, 5, 3) and batch["goal_hand_kp"].shape == (3, 5, 3)
    assert torch.equal(batch["obs", "hand_kp"], fk(batch["obs", "qpos"]))
    torch.manual_seed(0)
    high = Cond5SubgoalPolicy(Cond5SubgoalConfig())
    assert high.net.head.num_keypoints == 5 and torch.isfinite(high.compute_loss(frames.sample()))
    low = Cond5DiffusionPolicy(Cond5DiffusionConfig())
    low.prepare(windows)
    assert low.net.encoder.config.num_keypoints == 5 and torch.isfinite(low.compute_loss(batch))


def _layout(value):
    """The nesting of a JSON value: keys of objects (recursively), not the values."""
    if isinstance(value, dict):
        return {key: _layout(v) for key, v in value.items()}
    if isinstance(value, list):
        return [_layout(v) for v in value[:1]]
    return None


def test_hp_cond5_trains_and_evaluates_from_the_cli(demos, tmp_path, capsys):
    runs = {}
    for method in ("hp_cond5", "hp_scratch"):
        run = runs[method] = tmp_path / method
        for level in ("high", "low"):
            assert main(["train", level, "--method", method, "--task", "pen", "--demos", str(demos), "--out",
                         str(run / level), "--steps", "2", "--batch-size", "2", "--json"]) == 0
        assert main(["eval", "--method", method, "--run", str(run), "--task", "pen", "--episodes", "2",
                     "--max-steps", "6", "--videos", "0", "--json"]) == 0
    infos = {m: json.loads((run / "eval_pen" / "eval_info.json").read_text()) for m, run in runs.items()}
    assert infos["hp_cond5"]["method"] == "hp_cond5"
    assert [r["length"] for r in infos["hp_cond5"]["per_episode"]] == [6, 6]
    assert _layout(infos["hp_cond5"]) == _layout(infos["hp_scratch"])
    saved = json.loads((runs["hp_cond5"] / "low" / "run.json").read_text())
    assert saved["method"] == "hp_cond5" and saved["policy_config"]["num_keypoints"] == 5
    # a 16-keypoint run is not evaluated as Cond-5, nor the other way round: one clear error each
    capsys.readouterr()
    assert main(["eval", "--method", "hp_cond5", "--run", str(runs["hp_scratch"]), "--task", "pen",
                 "--episodes", "1", "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()  # refused before anything is written
    assert capsys.readouterr().err.strip() == (f"dexcraft: error: {runs['hp_scratch'] / 'low'}: not a cond5_low-level "
                                               "run (kind 'low')")
    assert main(["eval", "--method", "hp_scratch", "--run", str(runs["hp_cond5"]), "--task", "pen",
                 "--episodes", "1", "--out", str(tmp_path / "y")]) == 2
    assert capsys.readouterr().err.strip().endswith("not a low-level run (kind 'cond5_low')")


def test_the_benchmarks_time_the_five_keypoint_levels(capsys):
    assert main(["bench", "policy", "--method", "hp_cond5", "--repeats", "1", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert figures["method"] == "hp_cond5" and figures["num_keypoints"] == 5
    assert figures["chunk_ms"] >= figures["low_ms"] > 0 and figures["high_ms"] > 0
    assert main(["bench", "train", "--method", "hp_cond5", "--batch-size", "2", "--high-batch-size", "2",
                 "--json"]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert figures["num_keypoints"] == 5 and figures["low_samples_per_s"] > 0 and figures["high_samples_per_s"] > 0
