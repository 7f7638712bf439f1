from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dexcraft_pb.demos.dataset import DemoDataset
from learning.eval.subgoal_error import subgoal_errors
from tests.learning.random_demos import record_random_demos


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    return record_random_demos(tmp_path_factory.mktemp("demos"), "lighter", episodes=2, steps=24)


class CurrentHand:
    """A stand-in high level whose sub-goal is the current hand: its error is the hand's distance to the label."""

    def predict(self, pointcloud, point_labels, hand_kp, mode=False, generator=None):
        return hand_kp.to(torch.float32)


def test_errors_are_the_keypoint_and_centroid_distances_of_the_strided_frames(demos):
    dataset = DemoDataset(demos)
    figures = subgoal_errors(CurrentHand(), dataset, stride=5, batch_size=3)
    hand = np.concatenate([td["hand_kp"].numpy()[::5] for td in dataset])
    label = np.concatenate([td["goal_hand_kp"].numpy()[::5] for td in dataset])
    assert figures["n_frames"] == len(hand) == 2 * len(range(0, 24, 5))
    assert figures["all"]["keypoint_m"] == pytest.approx(np.linalg.norm(hand - label, axis=-1).mean(), rel=1e-5)
    assert figures["all"]["centroid_m"] == pytest.approx(
        np.linalg.norm(hand.mean(1) - label.mean(1), axis=-1).mean(), rel=1e-5)
    assert sum(row["n"] for row in figures["stages"].values()) == figures["n_frames"]
    assert figures["stages"]["trigger"] == {"n": 0, "keypoint_m": None, "centroid_m": None}
    with pytest.raises(ValueError, match="stride"):
        subgoal_errors(CurrentHand(), dataset, stride=0)


def test_a_trained_high_level_gives_the_same_figures_for_the_same_seed(demos, tmp_path):
    from learning.policies.dense_gmm import SubgoalPolicy
    from learning.train.run import train_level

    dataset = DemoDataset(demos)
    train_level("lighter", demos, tmp_path / "high", "high", steps=4, batch_size=2, progress=False)
    policy = SubgoalPolicy.from_run(tmp_path / "high")
    first = subgoal_errors(policy, dataset, stride=4, seed=3)
    assert subgoal_errors(policy, dataset, stride=4, seed=3) == first
    assert np.isfinite(first["all"]["keypoint_m"]) and first["all"]["keypoint_m"] >= first["all"]["centroid_m"]
    assert subgoal_errors(policy, dataset, stride=4, mode=True)["subgoal"] == "mode"


def test_cli_prints_json_and_refuses_demos_of_another_task(demos, tmp_path, capsys):
    from learning.cli.main import main
    from learning.train.run import train_level

    train_level("lighter", demos, tmp_path / "run" / "high", "high", steps=2, batch_size=2, progress=False)
    assert main(["eval-subgoals", "--run", str(tmp_path / "run"), "--task", "lighter", "--demos", str(demos),
                 "--stride", "6", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["n_frames"] == 2 * len(range(0, 24, 6)) and out["subgoal"] == "sample"
    assert main(["eval-subgoals", "--run", str(tmp_path / "run"), "--task", "pen", "--demos", str(demos)]) == 2
    assert "trained on 'lighter'" in capsys.readouterr().err
    assert main(["eval-subgoals", "--run", str(tmp_path / "nothing"), "--task", "lighter",
                 "--demos", str(demos)]) == 2
    assert "no trained high level" in capsys.readouterr().err
