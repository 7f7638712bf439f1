"""`dexcraft report`: a fixture tree of evaluations becomes Table 1, the stage rates, plots, CSV and JSON."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from dexcraft_pb.registration import TASK_NAMES
from learning.cli.main import main
from learning.report.paper import paper_success


def _write_eval(root: Path, method: str, task: str, demos: int, seed: int, successes: int, episodes: int) -> None:
    run = root / task / f"{method}_{demos}_s{seed}"
    (run / "low").mkdir(parents=True)
    (run / "low" / "run.json").write_text(json.dumps({"num_demos": demos, "train_config": {"seed": seed}}))
    per_episode = [{"seed": 100000 + i, "success": i < successes,
                    "stages": {"grasp": True, "align": i < successes + 1, "trigger": i < successes}}
                   for i in range(episodes)]
    (run / f"eval_{task}").mkdir()
    (run / f"eval_{task}" / "eval_info.json").write_text(json.dumps(
        {"task": task, "method": method, "run": "/elsewhere/not/here", "per_episode": per_episode,
         "aggregated": {}}))


def test_report_builds_table1_from_a_tree(tmp_path, capsys):
    root = tmp_path / "experiments"
    for task in TASK_NAMES:  # hp_scratch at 100 demos on all six tasks: the average exists
        _write_eval(root, "hp_scratch", task, 100, 0, successes=5, episodes=10)
    _write_eval(root, "hp_scratch", "pliers", 20, 0, successes=2, episodes=10)
    _write_eval(root, "hp_scratch", "pliers", 20, 1, successes=4, episodes=10)  # a second training seed
    _write_eval(root, "dp3", "pen", 50, 0, successes=1, episodes=10)
    (root / "junk").mkdir()
    (root / "junk" / "eval_info.json").write_text("{not json")
    assert main(["report", str(root), "--out", str(tmp_path / "report"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    cells = {(c["method"], c["task"], c["demos"]): c for c in out["cells"]}
    assert len(cells) == 8 and len(out["skipped"]) == 1
    two_seeds = cells[("hp_scratch", "pliers", 20)]
    assert two_seeds["seeds"] == [0, 1] and two_seeds["pc_success"] == 30.0 and two_seeds["episodes"] == 20
    assert two_seeds["spread"] == [20.0, 40.0] and two_seeds["ci95"][0] < 30.0 < two_seeds["ci95"][1]
    assert two_seeds["paper_pc_success"] == paper_success("hp_scratch", "pliers", 20) == 31.6
    assert cells[("hp_scratch", "pen", 100)]["stage_rates"] == {"grasp": 1.0, "align": 0.6, "trigger": 0.5}
    # the average exists where all six tasks were measured, and only there
    assert out["averages"] == [{"method": "hp_scratch", "demos": 100, "pc_success": 50.0, "paper_pc_success": 58.0}]
    report = tmp_path / "report"
    table = (report / "table1.md").read_text()
    assert "| HP-Scratch |" in table and "| DP3 |" in table
    dp3_row = next(line for line in table.splitlines() if line.startswith("| DP3 |"))
    assert "10.0" in dp3_row and "–" in dp3_row and " 0.0 " not in dp3_row  # missing cells are not zeros
    rows = list(csv.DictReader((report / "table1.csv").open()))
    assert len(rows) == 8 and {r["method"] for r in rows} == {"hp_scratch", "dp3"}
    stages = (report / "stages.md").read_text()
    assert "| method | task | demos | episodes | grasp | align | trigger |" in stages
    assert "| HP-Scratch | pen | 100 | 10 | 100.0 | 60.0 | 50.0 |" in stages
    assert (report / "success_pliers.png").stat().st_size > 0 and (report / "success_average.png").is_file()
    assert main(["report", str(tmp_path / "missing")]) == 2
