"""The DP3 baseline: the low level with its goal zeroed, trained and evaluated alone."""

from __future__ import annotations

import json

import pytest
import torch

from dexcraft_pb.demos.dataset import DemoDataset
from learning.cli.main import main
from learning.data.windows import DemoWindows
from learning.policies.dp3.config import DP3Config
from learning.policies.dp3.model import DP3Policy
from tests.learning.random_demos import record_random_demos


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    return record_random_demos(tmp_path_factory.mktemp("demos"), "pen", episodes=2, steps=12)


def test_dp3_never_reads_the_goal(demos):
    torch.manual_seed(0)
    policy = DP3Policy(DP3Config()).eval()
    windows = DemoWindows(DemoDataset(demos), batch_size=2)
    policy.fit_normalizers(windows.data)
    batch = windows.sample()
    chunks = [policy.predict_chunk(batch["obs"], goal, generator=torch.Generator().manual_seed(3))
              for goal in (batch["goal_hand_kp"], torch.randn(2, 16, 3), torch.zeros(2, 16, 3))]
    assert chunks[0].shape == (2, 4, 22)
    assert all(torch.equal(chunks[0], c) for c in chunks[1:])
    with pytest.raises(ValueError, match="zero_goal"):
        DP3Config(zero_goal=False)


def test_dp3_trains_and_evaluates_alone_from_the_cli(demos, tmp_path):
    run = tmp_path / "dp3"
    assert main(["train", "low", "--method", "dp3", "--task", "pen", "--demos", str(demos), "--out",
                 str(run / "low"), "--steps", "3", "--batch-size", "2", "--json"]) == 0
    assert main(["eval", "--method", "dp3", "--run", str(run), "--task", "pen", "--episodes", "2", "--max-steps",
                 "6", "--videos", "0", "--json"]) == 0
    info = json.loads((run / "eval_pen" / "eval_info.json").read_text())
    assert info["method"] == "dp3" and [r["length"] for r in info["per_episode"]] == [6, 6]
    # an HP-Scratch low level is not a DP3 run, and a DP3 run has no high level to evaluate as HP-Scratch
    hp = tmp_path / "hp"
    assert main(["train", "low", "--task", "pen", "--demos", str(demos), "--out", str(hp / "low"), "--steps", "2",
                 "--batch-size", "2", "--json"]) == 0
    assert main(["eval", "--method", "dp3", "--run", str(hp), "--task", "pen", "--episodes", "1"]) == 2
    assert main(["eval", "--run", str(run), "--task", "pen", "--episodes", "1"]) == 2
