"""The experiment matrix in tox.ini: exactly the paper's envs, commands the CLI accepts, one demo set per task whose
budgets are nested prefixes (``--num-demos``), the evaluation protocol from the environment, and a smoke label
that stays out of ``experiments/``."""

from __future__ import annotations

import configparser
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from dexcraft_pb.tasks import TASK_NAMES
from learning.cli.main import build_parser, main
from learning.data.demos import open_demos
from learning.data.keys import HIGH_FRAME_KEYS
from learning.policies.registry import method_names
from learning.train.run import level_config, level_policy
from tests.learning.random_demos import record_random_demos

pytest.importorskip("tox")

ROOT = Path(__file__).resolve().parents[1]
TOX_INI = ROOT / "tox.ini"
# the matrix's method factor names
METHODS = ("hpscratch", "hppretrain", "dp3", "dp3pt", "oracle", "hpgraspxl", "hpcond5", "dp")
# the goal-conditioned pretraining (hppretrain), the goal-zeroed one (dp3pt), the graspxl-style one (hpgraspxl)
PRETRAIN_ENVS = {"pretrain", "pretrain-dp3", "pretrain-graspxl"}
BUDGETS = {"d20": 20, "d50": 50, "d100": 100}
PROTOCOL_VARS = ("EPISODES", "EVAL_SEED", "TRAIN_SEED", "STEPS_LOW", "STEPS_HIGH")
TUNING_SEEDS = range(100_000, 100_100)


def _tox(*args: str, **env: str) -> str:
    clean = {k: v for k, v in os.environ.items() if k not in PROTOCOL_VARS and not k.startswith("TOX")}
    done = subprocess.run([sys.executable, "-m", "tox", "-c", str(TOX_INI), *args], capture_output=True, text=True,
                          env={**clean, **env}, cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout


def _config(**env: str) -> dict[str, dict[str, list[str]]]:
    """``tox config`` of every env: name -> key -> values (one per line; commands shell-quoted)."""
    envs: dict[str, dict[str, list[str]]] = {}
    key = ""
    for line in _tox("config", "-e", "ALL", "-k", "commands", "depends", "labels", **env).splitlines():
        if match := re.fullmatch(r"\[testenv:(.+)\]", line):
            current = envs.setdefault(match[1], {})
        elif match := re.fullmatch(r"(\w+) =\s?(.*)", line):
            key = match[1]
            current[key] = [match[2]] if match[2] else []
        elif line.startswith("  "):
            current[key].append(line.strip())
    return {name: env for name, env in envs.items() if not name.startswith(".")}  # .pkg: tox's packaging env


@pytest.fixture(scope="module")
def config() -> dict[str, dict[str, list[str]]]:
    return _config()


def _commands(env: dict[str, list[str]], prefix: str = "dexcraft") -> list[list[str]]:
    return [argv for argv in map(shlex.split, env["commands"]) if argv[0] == "dexcraft" and
            " ".join(argv).startswith(prefix)]


def _option(argv: list[str], name: str) -> str | None:
    return argv[argv.index(name) + 1] if name in argv else None


def _matrix(method: str) -> set[str]:
    return {f"{method}-{task}-{budget}" for task in TASK_NAMES for budget in BUDGETS}


def test_tox_lists_exactly_the_matrix_and_the_named_envs():
    """`tox -a`: the factor product per method and the named envs, nothing else (a "word:" in a description or
    comment would add a phantom env)."""
    listed = _tox("-a").split()
    assert len(listed) == len(set(listed))
    per_task = {f"{kind}-{task}" for kind in ("expert", "sources", "mimicgen") for task in TASK_NAMES}
    methods = set().union(*map(_matrix, METHODS))
    smoke = {f"smoke-{method}" for method in METHODS}
    assert set(listed) == {"py311", "lint"} | PRETRAIN_ENVS | per_task | methods | smoke
    # factor names are the CLI's method names without underscores
    assert set(METHODS) <= {name.replace("_", "") for name in method_names()}


def test_labels_select_the_table_and_the_smoke_runs(config):
    labelled = {label: {name for name, env in config.items() if label in env["labels"]} for label in
                ("table1", "smoke")}
    prerequisites = PRETRAIN_ENVS | {f"{kind}-{task}" for kind in ("sources", "mimicgen") for task in TASK_NAMES}
    assert labelled["table1"] == set().union(*map(_matrix, METHODS)) | prerequisites
    assert labelled["smoke"] == {f"smoke-{method}" for method in METHODS}


@pytest.mark.parametrize("env", [{}, {"EPISODES": "500", "EVAL_SEED": "300000", "TRAIN_SEED": "3",
                                      "STEPS_LOW": "7", "STEPS_HIGH": "9"}])
def test_every_command_parses_as_a_cli_invocation(env):
    parser = build_parser()
    commands = [argv for entry in _config(**env).values() for argv in _commands(entry)]
    assert len(commands) > 400
    for argv in commands:
        parser.parse_args(argv[1:])  # exits 2 on an unknown option or a bad value


def test_factor_conditional_commands_stay_on_one_line():
    """tox applies a factor condition to a command's first physical line only, not to its continuation."""
    text = TOX_INI.read_text()
    assert not [line for line in text.splitlines() if re.match(r"^\s*!?[\w,]+:\s*dexcraft", line)
                and line.rstrip().endswith("\\")]
    parser = configparser.ConfigParser(interpolation=None)
    parser.read(TOX_INI)  # an ini tox reads is an ini configparser reads


@pytest.mark.parametrize("method", METHODS)
def test_budgets_are_prefixes_of_one_set_per_task(config, method):
    """Every budget trains on the one MimicGen set of its task (augmented once, to 100) with --num-demos."""
    for task in TASK_NAMES:
        for budget, count in BUDGETS.items():
            env = config[f"{method}-{task}-{budget}"]
            (augment,) = _commands(env, "dexcraft demos augment")
            assert _option(augment, "--num") == "100" and _option(augment, "--out") == f"experiments/{task}/mimicgen"
            (sources,) = [a for a in _commands(env, "dexcraft demos collect") if "sources" in _option(a, "--out")]
            assert (_option(sources, "--num"), _option(sources, "--seed")) == ("5", "0")
            trains = _commands(env, "dexcraft train")
            demos = f"experiments/{task}/mimicgen"
            if method == "dp":  # the image policy trains on that set replayed with camera images, same order
                (replay,) = _commands(env, "dexcraft demos reobserve")
                assert replay[3] == demos and _option(replay, "--obs") == "rgb"
                demos = _option(replay, "--out")
            assert trains and all(_option(a, "--demos") == demos and
                                  _option(a, "--num-demos") == str(count) for a in trains)
            assert all(f"_d{count}_s0/" in _option(a, "--out") for a in trains)
            # tox -p runs the set's own env first (the oracle waits for HP-Scratch's, which waits for it)
            wanted = f"hpscratch-{task}-{budget}" if method == "oracle" else f"mimicgen-{task}"
            assert wanted in env["depends"]


@pytest.mark.parametrize(("env", "episodes", "eval_seed", "train_seed", "steps"), [
    ({}, 100, 200_000, 0, {}),
    ({"EPISODES": "500", "EVAL_SEED": "300000", "TRAIN_SEED": "3", "STEPS_LOW": "7", "STEPS_HIGH": "9"},
     500, 300_000, 3, {"low": "7", "high": "9"}),
])
def test_the_protocol_comes_from_the_environment(env, episodes, eval_seed, train_seed, steps):
    config = _config(**env)
    for method in METHODS:
        for name in _matrix(method):
            evals = _commands(config[name], "dexcraft eval")
            assert len(evals) == 1
            seed, count = int(_option(evals[0], "--seed")), int(_option(evals[0], "--episodes"))
            assert (seed, count) == (eval_seed, episodes) and "--max-steps" not in evals[0]  # the task's length
            assert not set(range(seed, seed + count)) & set(TUNING_SEEDS)
            assert _option(evals[0], "--out").endswith(f"_s{train_seed}/eval_{eval_seed}" +
                                                       ("_oracle" if method == "oracle" else ""))
            for train in _commands(config[name], "dexcraft train"):
                assert _option(train, "--seed") == str(train_seed) and f"_s{train_seed}/" in _option(train, "--out")
                assert _option(train, "--steps") == steps.get(train[2])


def test_spray_bottle_trains_its_hp_low_levels_on_perturbed_subgoals(config):
    for method in ("hpscratch", "hppretrain", "oracle", "dp3", "dp3pt", "hpgraspxl", "hpcond5", "dp"):
        for name in _matrix(method):
            (low,) = _commands(config[name], "dexcraft train low")
            noisy = _option(low, "--goal-noise") == "0.03" and _option(low, "--goal-rotation-noise") == "10"
            assert noisy == (name.split("-")[1] == "spray_bottle" and method not in ("dp3", "dp3pt", "dp")), name


def test_methods_share_the_runs_they_build_on(config):
    """hppretrain starts from the one pretraining run and dp3pt from the goal-zeroed one on the same G2D-Pretrain
    set; the oracle evaluates HP-Scratch's low level of the same budget (its training command is HP-Scratch's, so
    it resumes that run) on expert demos of its own eval seeds."""
    (pretrain,) = _commands(config["pretrain"], "dexcraft pretrain --data")
    (zero_goal,) = _commands(config["pretrain-dp3"], "dexcraft pretrain --zero-goal")
    assert _option(zero_goal, "--data") == _option(pretrain, "--data") and "--zero-goal" not in pretrain
    assert _option(zero_goal, "--out") != _option(pretrain, "--out")
    assert _commands(config["pretrain-dp3"], "dexcraft pretrain-data") == _commands(config["pretrain"],
                                                                                    "dexcraft pretrain-data")
    for method, env, run in (("hppretrain", "pretrain", pretrain), ("dp3pt", "pretrain-dp3", zero_goal)):
        for name in _matrix(method):
            (low,) = _commands(config[name], "dexcraft train low")
            assert _option(low, "--init-from") == _option(run, "--out") and env in config[name]["depends"]
            assert _option(low, "--transfer") == "full" and _commands(config[name], "dexcraft pretrain ") == [run]
    for name in _matrix("oracle"):
        hpscratch = config[name.replace("oracle", "hpscratch")]
        assert config[name]["depends"] == [name.replace("oracle", "hpscratch")]
        assert _commands(config[name], "dexcraft train low") == _commands(hpscratch, "dexcraft train low")
        (evaluation,) = _commands(config[name], "dexcraft eval")
        assert _option(evaluation, "--method") == "oracle"
        assert _option(evaluation, "--run") == _option(_commands(hpscratch, "dexcraft eval")[0], "--run")
        (demos,) = [a for a in _commands(config[name], "dexcraft demos collect") if a != _commands(
            hpscratch, "dexcraft demos collect")[0]]
        assert _option(demos, "--out") == _option(evaluation, "--oracle")
        assert (_option(demos, "--seed"), _option(demos, "--num")) == (_option(evaluation, "--seed"),
                                                                       _option(evaluation, "--episodes"))


def test_hpgraspxl_pretrains_on_as_many_graspxl_style_trajectories_and_transfers_the_encoder(config):
    """GraspXL-PT: its own shared pretraining env on the graspxl-style source, as many trajectories as the G2D
    set, and every fine-tuning with --transfer encoder from that run (appendix C.3)."""
    (g2d,) = _commands(config["pretrain"], "dexcraft pretrain-data generate")
    (style,) = _commands(config["pretrain-graspxl"], "dexcraft pretrain-data generate")
    assert _option(style, "--source") == "graspxl-style" and _option(g2d, "--source") == "synth"
    assert _option(style, "--num") == _option(g2d, "--num") and _option(style, "--out") != _option(g2d, "--out")
    (pretrain,) = _commands(config["pretrain-graspxl"], "dexcraft pretrain --data")
    assert _option(pretrain, "--data") == _option(style, "--out")
    assert _option(pretrain, "--out") != _option(_commands(config["pretrain"], "dexcraft pretrain --data")[0], "--out")
    for name in _matrix("hpgraspxl"):
        (low,) = _commands(config[name], "dexcraft train low")
        assert _option(low, "--method") == "hp_graspxl" and _option(low, "--transfer") == "encoder"
        assert _option(low, "--init-from") == _option(pretrain, "--out")
        assert "pretrain-graspxl" in config[name]["depends"]
        (evaluation,) = _commands(config[name], "dexcraft eval")
        assert _option(evaluation, "--method") == "hp_graspxl"


def test_smoke_runs_are_tiny_and_stay_out_of_experiments(config):
    for method in METHODS:
        env = config[f"smoke-{method}"]
        paths = [value for argv in _commands(env) for flag in ("--out", "--demos", "--run", "--sources",
                                                                  "--init-from", "--oracle", "--data")
                 if (value := _option(argv, flag)) is not None]
        assert paths and all(Path(p).is_relative_to(ROOT / ".tox" / "smoke") for p in paths), paths
        assert all(_option(a, "--steps") == "2" for a in _commands(env, "dexcraft train"))
        assert all(_option(a, "--episodes") == "2" and _option(a, "--max-steps") == "30"
                   for a in _commands(env, "dexcraft eval"))
        assert all(int(_option(a, "--num")) <= 4 for a in _commands(env, "dexcraft demos") + _commands(
            env, "dexcraft pretrain-data generate") if "--num" in a)


# --- --num-demos: the prefix view the budgets rely on ---------------------------------------------------------

@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> Path:
    return record_random_demos(tmp_path_factory.mktemp("shared") / "demos", "pen", episodes=3, steps=8)


def _train(demos: Path, out: Path, count: int, level: str = "low") -> int:
    return main(["train", level, "--task", "pen", "--demos", str(demos), "--out", str(out), "--num-demos", str(count),
                 "--steps", "2", "--batch-size", "4", "--threads", "1", "--json"])


def test_a_budget_sees_only_the_first_trajectories(demos, tmp_path):
    full = open_demos(demos, "pen")
    lengths = full.lengths()
    for count in (1, 2):
        assert _train(demos, tmp_path / f"n{count}" / "low", count) == 0
        assert json.loads((tmp_path / f"n{count}" / "low" / "run.json").read_text())["num_demos"] == count
        part = open_demos(demos, "pen", num_demos=count)
        assert len(part) == count and part.meta["seeds"] == full.meta["seeds"][:count]
        low = level_policy("hp_scratch", "low")
        windows = low.make_sampler(part, level_config(low), 4)
        assert set(windows.data["episode"].tolist()) == set(range(count))
        high = level_policy("hp_scratch", "high")
        frames = high.make_sampler(open_demos(demos, "pen", HIGH_FRAME_KEYS, count), level_config(high), 4)
        assert frames.data.batch_size[0] == sum(lengths[:count])
    # the prefix is the set's own first trajectory, not a copy or a draw
    assert (open_demos(demos, "pen", num_demos=1).trajectory(0)["action"] == full.trajectory(0)["action"]).all()


def test_two_budgets_train_at_once_from_the_one_set(demos, tmp_path):
    before = (demos / "meta.json").read_bytes()
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "OMP_NUM_THREADS": "1", "RL_WARNINGS": "0"}
    runs = {count: tmp_path / f"d{count}" / "high" for count in (1, 2)}
    procs = [subprocess.Popen([sys.executable, "-m", "learning.cli.main", "train", "high", "--task", "pen",
                               "--demos", str(demos), "--out", str(out), "--num-demos", str(count), "--steps", "2",
                               "--batch-size", "4", "--threads", "1", "--json"], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for count, out in runs.items()]
    for proc in procs:
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
    for count, out in runs.items():
        assert json.loads((out / "run.json").read_text())["num_demos"] == count
    assert (demos / "meta.json").read_bytes() == before and len(open_demos(demos, "pen")) == 3


def test_too_many_demos_is_one_clear_error(demos, tmp_path, capsys):
    assert _train(demos, tmp_path / "big", 4) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--num-demos 4" in err and "holds only 3" in err
    assert not (tmp_path / "big").exists()
    assert main(["train", "low", "--task", "pen", "--demos", str(demos), "--out", str(tmp_path / "zero"),
                 "--num-demos", "0"]) == 2
    assert "--num-demos: must be a positive integer, got 0" in capsys.readouterr().err


def test_a_run_resumes_only_on_its_own_count(demos, tmp_path, capsys):
    assert _train(demos, tmp_path / "low", 1) == 0
    assert _train(demos, tmp_path / "low", 2) == 2
    assert "trained on 1 demos, not 2" in capsys.readouterr().err
