from __future__ import annotations

import json
import subprocess
import sys

import pytest

from learning.cli.main import main


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "learning.cli.main", *args], capture_output=True, text=True,
                          timeout=300)


def test_quickstart_fast_runs_the_whole_pipeline(tmp_path):
    proc = run_cli("quickstart", "--fast", "--task", "spray_bottle", "--out", str(tmp_path / "qs"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = tmp_path / "qs"
    png = out / "robots.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    summary = json.loads((out / "kinematics.json").read_text())
    assert summary["xarm6_leap"]["keypoint_fk_vs_sim_max_err_m"] < 1e-5
    report = json.loads((out / "report.json").read_text())
    assert report["eval"]["n_episodes"] == 2 and "pc_success" in report["eval"]
    report_md = (out / "report.md").read_text()
    assert report_md.startswith("# dexcraft quickstart")
    assert "## Wall time per stage" in report_md  # one row per stage, then the total
    for stage in ("robots", "expert demos", "MimicGen", "low-level training", "high-level training", "evaluation"):
        assert f"| {stage} | " in report_md
    assert set(report["timings"]) >= {"mimicgen_s", "training_low_s", "training_high_s", "evaluation_s", "total_s"}
    assert (out / "run" / "low" / "checkpoints" / "last.pt").is_file()
    assert "[6/6] report" in proc.stdout


@pytest.mark.parametrize("argv", [["quickstart", "--task", "teapot"], ["bench", "robot", "--batch", "x"],
                                  ["expert", "--task", "teapot"], ["expert", "--task", "pen", "--episodes", "0"],
                                  ["view", "--task", "pen"],
                                  ["train", "low", "--task", "pen", "--demos", "d", "--out", "o",
                                   "--goal-noise", "nan"],
                                  ["train", "low", "--task", "pen", "--demos", "d", "--out", "o",
                                   "--goal-rotation-noise", "-1"],
                                  ["train", "high", "--task", "pen", "--demos", "d", "--out", "o",
                                   "--object-share", "1.5"],
                                  ["train", "high", "--task", "pen", "--demos", "d", "--out", "o",
                                   "--scene-points", "-3"],
                                  ["eval-subgoals", "--run", "r", "--task", "pen", "--demos", "d",
                                   "--stride", "0"],
                                  ["nonsense"], ["robots"]])
def test_bad_input_is_one_line_and_exit_2(argv):
    proc = run_cli(*argv)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip() and not ln.startswith("pybullet build time")]
    assert len(lines) == 1 and lines[0].startswith("dexcraft: error:"), proc.stderr
    assert "Traceback" not in proc.stderr


def test_cli_task_names_match_the_registry():
    from dexcraft_pb.registration import task_names
    from learning.cli.main import TASK_NAMES

    assert task_names() == TASK_NAMES


def test_tasks_command_lists_six(capsys):
    assert main(["tasks"]) == 0
    assert len(capsys.readouterr().out.strip().splitlines()) == 6


def test_bench_env_json(capsys):
    assert main(["bench", "env", "--task", "lighter", "--obs", "pointcloud", "--steps", "3", "--repeats", "1",
                 "--json"]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert figures["steps_per_s"] > 0 and figures["obs_mode"] == "pointcloud"
    assert figures["cpu_steps_per_s"] > 0  # steps per second of CPU time, next to the wall-clock figure


def test_unknown_task_lists_the_tasks(capsys):
    assert main(["quickstart", "--task", "teapot"]) == 2
    err = capsys.readouterr().err
    assert "spray_bottle" in err and "pen" in err


def test_bench_robot_json_is_the_last_line():
    proc = run_cli("bench", "robot", "--json", "--batch", "64", "--repeats", "2", "--steps", "5")
    assert proc.returncode == 0, proc.stderr
    figures = json.loads(proc.stdout.strip().splitlines()[-1])
    for key in ("fk_batch_ms", "steps_per_s_hold", "steps_per_s_grasp", "machine"):
        assert key in figures
    assert figures["steps_per_s_hold"] > 0 and figures["fk_batch_ms"] > 0


def test_bench_policy_json(capsys):
    assert main(["bench", "policy", "--repeats", "1", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert figures["chunk_ms"] >= figures["low_ms"] > 0 and figures["high_ms"] > 0
    # a method without a high level times its low level alone
    assert main(["bench", "policy", "--method", "oracle", "--repeats", "1", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert figures["method"] == "oracle" and "high_ms" not in figures and figures["chunk_ms"] == figures["low_ms"]


def test_bench_train_uses_the_training_batch_sizes(capsys):
    assert main(["bench", "train", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (figures["batch_size"], figures["high_batch_size"]) == (64, 16)  # what `dexcraft train` uses
    assert figures["low_samples_per_s"] > 0 and figures["high_samples_per_s"] > 0
    assert main(["bench", "train", "--batch-size", "4", "--high-batch-size", "2", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (figures["batch_size"], figures["high_batch_size"]) == (4, 2)
