"""The method registry: methods by name, the one training path, and a new method added from outside."""

from __future__ import annotations

import json

import pytest

from dexcraft_pb.errors import DexcraftError
from learning.policies import registry
from learning.policies.registry import get_method, method_names, register_method
from tests.learning.random_demos import record_random_demos


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    return record_random_demos(tmp_path_factory.mktemp("demos"), "pen", episodes=2, steps=12)


def test_the_papers_methods_are_registered_with_their_levels():
    assert {"hp_scratch", "oracle"} <= set(method_names())
    hp = get_method("hp_scratch")
    assert set(hp.levels) == {"high", "low"} and hp.needed_levels() == ("high", "low")
    assert get_method("oracle").levels["low"] is hp.levels["low"]  # the oracle runs HP-Scratch's low level
    with pytest.raises(DexcraftError, match="unknown method 'nope'; methods: hp_scratch"):
        get_method("nope")


def test_a_toy_method_is_one_folder_and_one_registry_entry(demos, tmp_path, monkeypatch):
    from learning.cli.main import main

    monkeypatch.setattr(registry, "METHOD_PACKAGES", dict(registry.METHOD_PACKAGES))
    register_method("toy", "tests.learning.policies.toy_method")
    run = tmp_path / "run"
    assert main(["train", "low", "--method", "toy", "--task", "pen", "--demos", str(demos), "--out",
                 str(run / "low"), "--json"]) == 0
    saved = json.loads((run / "low" / "run.json").read_text())
    assert saved["method"] == "toy" and saved["train_config"]["steps"] == 20  # the toy preset's budget
    assert main(["eval", "--method", "toy", "--run", str(run), "--task", "pen", "--episodes", "2", "--max-steps",
                 "5", "--videos", "0", "--json"]) == 0
    info = json.loads((run / "eval_pen" / "eval_info.json").read_text())
    assert info["method"] == "toy" and [r["length"] for r in info["per_episode"]] == [5, 5]
    # options of another level's config are refused, not ignored
    assert main(["train", "low", "--method", "toy", "--task", "pen", "--demos", str(demos), "--out",
                 str(tmp_path / "x"), "--goal-noise", "0.1"]) == 2
    # --config paper trains with the paper preset's schedule and batch size
    assert main(["train", "low", "--method", "toy", "--task", "pen", "--demos", str(demos), "--out",
                 str(tmp_path / "paper"), "--config", "paper", "--json"]) == 0
    saved = json.loads((tmp_path / "paper" / "run.json").read_text())["train_config"]
    assert (saved["steps"], saved["batch_size"]) == (40, 16)
    # a level the method does not have
    assert main(["train", "high", "--method", "toy", "--task", "pen", "--demos", str(demos), "--out",
                 str(tmp_path / "y")]) == 2
