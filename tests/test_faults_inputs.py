"""Bad input never escapes as a traceback.

Every refused input exits with status 2, prints exactly one stderr line starting with ``dexcraft: error:``, and
leaves the output folder as it was (not created, or byte for byte the same), the input folder too. Most rows run
``main([...])`` in this process on tiny fixtures; the rows about the process itself (PyBullet's banner, workers
outliving a killed parent) run real subprocesses.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from dexcraft_pb.errors import ActionError, DexcraftError
from learning.cli.main import main
from tests.learning.random_demos import record_random_demos

TASK = "pliers"


# ------------------------------------------------------------------------------------------------ fixtures

@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Pristine inputs, built once: a 2-trajectory demo set and a run with a 2-step low level (never modified)."""
    from learning.train.run import train_level

    root = tmp_path_factory.mktemp("faults")
    demos = record_random_demos(root / "demos", TASK, 2, 6)
    train_level(TASK, demos, root / "run" / "low", "low", steps=2, batch_size=2, progress=False)
    return {"demos": demos, "run": root / "run"}


@pytest.fixture(scope="module")
def g2d(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A one-trajectory G2D-Pretrain folder (never modified)."""
    from dexcraft_pb.pretrain.generator import GenerateConfig, generate
    from tests.pretrain.test_trajectories import write_scripted_dexonomy

    root = tmp_path_factory.mktemp("g2d")
    write_scripted_dexonomy(root / "dexonomy", 2, seed=0)
    generate(GenerateConfig(source="dexonomy", source_path=root / "dexonomy", num=1, out=root / "data", seed=0),
             progress=False)
    return root / "data"


class Case:
    """What one row builds in its own folder: the argv, and the folders that must come out unchanged."""

    def __init__(self, base: dict[str, Path], g2d: Callable[[], Path], tmp: Path) -> None:
        self.base, self._g2d, self.tmp = base, g2d, tmp
        self.out = tmp / "out"  # the output folder of every row that writes one; never created beforehand

    def demos(self, name: str = "demos") -> Path:
        """A private copy of the demo set."""
        return Path(shutil.copytree(self.base["demos"], self.tmp / name))

    def run(self) -> Path:
        return Path(shutil.copytree(self.base["run"], self.tmp / "run"))

    def g2d(self) -> Path:
        return Path(shutil.copytree(self._g2d(), self.tmp / "g2d"))


def _snapshot(path: Path) -> dict[str, bytes] | None:
    if not path.exists():
        return None
    if path.is_file():
        return {"": path.read_bytes()}
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def _rewrite_key(traj: Path, key: str, make: Callable[[torch.Tensor], torch.Tensor]) -> None:
    """Replace one stored array of a trajectory folder (memmap + its metadata), keeping its traj_info.json."""
    info = (traj / "traj_info.json").read_text()
    td = TensorDict.load_memmap(traj).to_tensordict()
    td[key] = make(td[key].clone())
    shutil.rmtree(traj)
    td.memmap(traj, num_threads=0)
    (traj / "traj_info.json").write_text(info)


def _set_entry(value: float) -> Callable[[torch.Tensor], torch.Tensor]:
    def make(tensor: torch.Tensor) -> torch.Tensor:
        tensor.view(-1)[7] = value
        return tensor
    return make


def _edit_meta(root: Path, **fields: Any) -> Path:
    meta = json.loads((root / "meta.json").read_text())
    meta.update(fields)
    (root / "meta.json").write_text(json.dumps(meta))
    return root


def _write_meta_text(root: Path, text: str | bytes) -> Path:
    if isinstance(text, bytes):
        (root / "meta.json").write_bytes(text)
    else:
        (root / "meta.json").write_text(text)
    return root


def _truncate(path: Path, size: int = 10) -> None:
    with path.open("r+b") as handle:
        handle.truncate(size)


class _RunsCode:
    """A pickle that would create its marker file when unpickled: ``weights_only`` loading must refuse it."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, ...]:
        return pathlib.Path.touch, (self.marker,)


def _bad_checkpoints(case: Case, kind: str) -> Path:
    """A run whose high and low levels both have a checkpoint file, truncated or a code-running pickle."""
    run = case.run()
    shutil.copytree(run / "low", run / "high")
    for level in ("low", "high"):
        path = run / level / "checkpoints" / "last.pt"
        if kind == "truncated":
            _truncate(path, path.stat().st_size // 2)
        else:
            torch.save({"meta": _RunsCode(case.tmp / "pwned")}, path)
    return run


def _edited_checkpoints(case: Case, edit: Callable[[dict[str, Any]], Any]) -> Path:
    """A run whose high and low levels hold the trained low level's checkpoint as ``edit`` changed it."""
    run = case.run()
    shutil.copytree(run / "low", run / "high")
    for level in ("low", "high"):
        path = run / level / "checkpoints" / "last.pt"
        torch.save(edit(torch.load(path, weights_only=True)), path)
    return run


def _nan_weights(state: dict[str, Any]) -> dict[str, Any]:
    name = next(k for k, v in state["model"].items() if v.is_floating_point() and v.numel())
    state["model"][name].view(-1)[0] = float("nan")
    return state


def _collected(case: Case) -> Path:
    """A demo set recorded as `demos collect` records them (so collect resumes it)."""
    return _edit_meta(case.demos(), source="expert", attempted_seeds=[0, 1])


def _empty_set(case: Case) -> Path:
    from dexcraft_pb.demos.dataset import DemoWriter

    root = case.tmp / "empty"
    DemoWriter(root, {"task": TASK, "hand": "leap", "source": "expert", "obs_mode": "pointcloud"})
    return root


def _train(demos: Path, out: Path, *extra: str, level: str = "low") -> list[str]:
    return ["train", level, "--task", TASK, "--demos", str(demos), "--out", str(out), "--steps", "2",
            "--batch-size", "2", *extra]


def _eval(run: Path, *extra: str) -> list[str]:
    return ["eval", "--run", str(run), "--task", TASK, "--episodes", "1", "--videos", "0", *extra]


def _augment(sources: Path, out: Path, task: str = TASK) -> list[str]:
    return ["demos", "augment", "--task", task, "--sources", str(sources), "--num", "1", "--out", str(out)]


def _reobserve(source: Path, out: Path) -> list[str]:
    return ["demos", "reobserve", str(source), "--out", str(out), "--obs", "state"]


def _with_nan_action(case: Case) -> Path:
    demos = case.demos()
    _rewrite_key(demos / "traj_000001", "action", _set_entry(float("nan")))
    return demos


def _with_inf_action(case: Case) -> Path:
    demos = case.demos()
    _rewrite_key(demos / "traj_000001", "action", _set_entry(float("inf")))
    return demos


def _with_nan_qpos(case: Case) -> Path:
    demos = case.demos()
    _rewrite_key(demos / "traj_000000", "qpos", _set_entry(float("nan")))
    return demos


def _with_narrow_action(case: Case) -> Path:
    demos = case.demos()
    _rewrite_key(demos / "traj_000001", "action", lambda a: a[:, :21].contiguous())
    return demos


def _with_complex_action(case: Case) -> Path:
    demos = case.demos()
    _rewrite_key(demos / "traj_000001", "action", lambda a: a.to(torch.complex64))
    return demos


def _with_truncated_memmap(case: Case) -> Path:
    demos = case.demos()
    _truncate(demos / "traj_000001" / "qpos.memmap")
    return demos


def _without_traj_info(case: Case) -> Path:
    demos = case.demos()
    (demos / "traj_000001" / "traj_info.json").unlink()
    return demos


# Each row: (argv builder, the text the error line must contain). The builder returns (argv, folders watched);
# every row's `case.out` is watched too.
Row = Callable[[Case], tuple[list[str], list[Path]]]

ROWS: dict[str, tuple[Row, str]] = {
    # --- rows found escaping as tracebacks (or leaving output behind) against 598d575
    "seed-negative-expert": (lambda c: (["expert", "--task", TASK, "--episodes", "1", "--seed", "-1"], []),
                             "--seed: must be an integer from 0"),
    "seed-negative-collect": (lambda c: (["demos", "collect", "--task", TASK, "--num", "1", "--out", str(c.out),
                                          "--seed", "-1"], []), "--seed: must be an integer from 0"),
    "seed-negative-train": (lambda c: (_train(c.base["demos"], c.out, "--seed", "-1"), []),
                            "--seed: must be an integer from 0"),
    "seed-over-32-bits-train": (lambda c: (_train(c.base["demos"], c.out, "--seed", str(2**32)), []),
                                "--seed: must be an integer from 0"),
    "seed-negative-pretrain": (lambda c: (["pretrain-data", "generate", "--source", "synth", "--num", "1", "--out",
                                           str(c.out), "--seed", "-5"], []), "--seed: must be an integer from 0"),
    "nan-action-train-low": (lambda c: (_train(d := _with_nan_action(c), c.out), [d]), "action holds NaN or inf"),
    "inf-action-train-low": (lambda c: (_train(d := _with_inf_action(c), c.out), [d]), "action holds NaN or inf"),
    "nan-qpos-train-high": (lambda c: (_train(d := _with_nan_qpos(c), c.out, level="high"), [d]),
                            "qpos holds NaN or inf"),
    "nan-action-augment": (lambda c: (_augment(d := _with_nan_action(c), c.out), [d]), "action holds NaN or inf"),
    "meta-json-list": (lambda c: (["demos", "inspect", str(d := _write_meta_text(c.demos(), "[]"))], [d]),
                       "a JSON list, not an object"),
    "meta-json-null": (lambda c: (_train(d := _write_meta_text(c.demos(), "null"), c.out), [d]),
                       "a JSON NoneType, not an object"),
    "meta-json-string": (lambda c: (_reobserve(d := _write_meta_text(c.demos(), '"demos"'), c.out), [d]),
                         "a JSON str, not an object"),
    "meta-task-not-a-string": (lambda c: (["demos", "inspect", str(d := _edit_meta(c.demos(), task=3))], [d]),
                               "task must be a task name"),
    "meta-seeds-not-a-list": (lambda c: (_reobserve(d := _edit_meta(c.demos(), seeds="0,1"), c.out), [d]),
                              "seeds must be a list of integers"),
    "meta-negative-seed": (lambda c: (_reobserve(d := _edit_meta(c.demos(), seeds=[0, -1]), c.out), [d]),
                           "seeds must be a list of integers"),
    "meta-unknown-obs-mode": (lambda c: (_augment(d := _edit_meta(c.demos(), obs_mode="x-ray"), c.out), [d]),
                              "obs_mode must be one of"),
    "meta-unknown-subgoal-rule": (lambda c: (_train(d := _edit_meta(c.demos(), subgoals=7), c.out), [d]),
                                  "subgoals must be one of"),
    "traj-info-missing-collect-resume": (lambda c: (["demos", "collect", "--task", TASK, "--num", "3", "--out",
                                                     str(d := _without_traj_info_of(_collected(c)))], [d]),
                                         "no traj_info.json"),
    "traj-info-missing-train": (lambda c: (_train(d := _without_traj_info(c), c.out), [d]), "no traj_info.json"),
    "traj-info-not-an-object": (lambda c: (["demos", "inspect", str(d := _traj_info_text(c.demos(), "[1]"))], [d]),
                                "traj_info.json: not a JSON object"),
    "augment-from-an-empty-set": (lambda c: (_augment(d := _empty_set(c), c.out), [d]), "holds no source demos"),
    "reobserve-a-truncated-set": (lambda c: (_reobserve(d := _with_truncated_memmap(c), c.out), [d]),
                                  "truncated or corrupt trajectory (qpos.memmap)"),
    "pretrain-meta-json-list": (lambda c: (["pretrain-data", "stats", str(d := _pretrain_meta(c.g2d(), "[]")),
                                            "--no-figures"], [d]), "not an object"),
    "pretrain-meta-shards-not-a-list": (lambda c: (["pretrain-data", "stats", str(d := _pretrain_fields(
        c.g2d(), shards="shard_00000")), "--no-figures"], [d]), "shards must be a list"),
    "pretrain-traj-info-missing": (lambda c: (["pretrain-data", "stats", str(d := _without_pretrain_traj_info(
        c.g2d())), "--no-figures"], [d]), "no traj_info.json"),
    "complex-action-train-low": (lambda c: (_train(d := _with_complex_action(c), c.out), [d]), "complex numbers"),
    "wrong-shape-action-train-low": (lambda c: (_train(d := _with_narrow_action(c), c.out), [d]),
                                     "action has per-step shape (21,), expected (22,)"),
    "wrong-shape-action-reobserve": (lambda c: (_reobserve(d := _with_narrow_action(c), c.out), [d]),
                                     "action has per-step shape (21,)"),
    "wrong-shape-action-augment": (lambda c: (_augment(d := _with_narrow_action(c), c.out), [d]),
                                   "action has per-step shape (21,)"),
    "folders-not-numbered-in-order": (lambda c: (["demos", "inspect", str(d := _renumbered(c.demos()))], [d]),
                                      "not numbered 0..1"),
    "checkpoint-not-a-dict-eval": (lambda c: (_eval(d := _edited_checkpoints(c, lambda state: [1, 2])), [d]),
                                   "not a dexcraft checkpoint (a list"),
    "checkpoint-without-meta-train-resume": (lambda c: (_train(c.base["demos"], (d := _edited_checkpoints(
        c, lambda state: {k: v for k, v in state.items() if k != "meta"})) / "low"), [d]), "'meta' missing"),
    "checkpoint-meta-not-an-object-eval": (lambda c: (_eval(d := _edited_checkpoints(
        c, lambda state: {**state, "meta": "[]"})), [d]), "run metadata is not a JSON object"),
    "checkpoint-nan-weights-train-resume": (lambda c: (_train(c.base["demos"], (d := _edited_checkpoints(
        c, _nan_weights)) / "low"), [d]), "hold NaN or inf"),
    "goal-noise-inf": (lambda c: (_train(c.base["demos"], c.out, "--goal-noise", "inf"), []),
                       "--goal-noise: must be a number >= 0"),
    "negative-videos": (lambda c: (_eval(c.base["run"], "--videos", "-1"), []), "--videos: must be an integer >= 0"),
    # --- rows that already passed against 598d575
    "unknown-task": (lambda c: (["expert", "--task", "teapot"], []), "unknown task 'teapot'"),
    "unknown-task-collect": (lambda c: (["demos", "collect", "--task", "teapot", "--num", "1", "--out", str(c.out)],
                                        []), "unknown task 'teapot'"),
    "unknown-subcommand": (lambda c: (["nonsense"], []), "invalid choice: 'nonsense'"),
    "unknown-demos-subcommand": (lambda c: (["demos", "nonsense"], []), "invalid choice: 'nonsense'"),
    "unknown-pretrain-subcommand": (lambda c: (["pretrain-data", "nonsense"], []), "invalid choice: 'nonsense'"),
    "zero-episodes": (lambda c: (["expert", "--task", TASK, "--episodes", "0"], []), "must be a positive integer"),
    "zero-num-collect": (lambda c: (["demos", "collect", "--task", TASK, "--num", "0", "--out", str(c.out)], []),
                         "must be a positive integer"),
    "negative-num-collect": (lambda c: (["demos", "collect", "--task", TASK, "--num", "-3", "--out", str(c.out)],
                                        []), "must be a positive integer"),
    "zero-steps-train": (lambda c: (["train", "low", "--task", TASK, "--demos", str(c.base["demos"]), "--out",
                                     str(c.out), "--steps", "0"], []), "must be a positive integer"),
    "zero-workers-eval": (lambda c: (_eval(c.base["run"], "--workers", "0"), []), "must be a positive integer"),
    "zero-num-pretrain": (lambda c: (["pretrain-data", "generate", "--source", "synth", "--num", "0", "--out",
                                      str(c.out)], []), "must be a positive integer"),
    "seed-not-an-integer-expert": (lambda c: (["expert", "--task", TASK, "--seed", "x"], []), "argument --seed"),
    "seed-not-an-integer-collect": (lambda c: (["demos", "collect", "--task", TASK, "--num", "1", "--out",
                                                str(c.out), "--seed", "1.5"], []), "argument --seed"),
    "seed-not-an-integer-eval": (lambda c: (_eval(c.base["run"], "--seed", "ten"), []), "argument --seed"),
    "missing-folder-inspect": (lambda c: (["demos", "inspect", str(c.tmp / "nowhere")], []),
                               "no such dataset folder"),
    "missing-folder-train": (lambda c: (_train(c.tmp / "nowhere", c.out), []), "no such dataset folder"),
    "missing-folder-augment": (lambda c: (_augment(c.tmp / "nowhere", c.out), []), "no such dataset folder"),
    "missing-folder-reobserve": (lambda c: (_reobserve(c.tmp / "nowhere", c.out), []), "no such dataset folder"),
    "missing-folder-relabel": (lambda c: (["demos", "relabel", str(c.tmp / "nowhere")], []),
                               "no such dataset folder"),
    "missing-folder-eval": (lambda c: (_eval(c.tmp / "nowhere"), []), "no trained"),
    "missing-folder-pretrain-stats": (lambda c: (["pretrain-data", "stats", str(c.tmp / "nowhere")], []),
                                      "no such dataset folder"),
    "truncated-memmap-train": (lambda c: (_train(d := _with_truncated_memmap(c), c.out), [d]),
                               "truncated or corrupt trajectory (qpos.memmap)"),
    "truncated-memmap-inspect": (lambda c: (["demos", "inspect", str(d := _with_truncated_memmap(c))], [d]),
                                 "truncated or corrupt trajectory"),
    "truncated-memmap-relabel": (lambda c: (["demos", "relabel", str(d := _with_truncated_memmap(c)), "--rule",
                                             "closest-approach"], [d]), "truncated or corrupt trajectory"),
    "truncated-memmap-augment": (lambda c: (_augment(d := _with_truncated_memmap(c), c.out), [d]),
                                 "truncated or corrupt trajectory"),
    "corrupt-meta-json": (lambda c: (["demos", "inspect", str(d := _write_meta_text(c.demos(), "{"))], [d]),
                          "unreadable metadata"),
    "binary-meta-json": (lambda c: (_train(d := _write_meta_text(c.demos(), b"\xff\xfe\x00"), c.out), [d]),
                         "unreadable metadata"),
    "missing-meta-json": (lambda c: (_reobserve(d := _no_meta(c.demos()), c.out), [d]), "no meta.json"),
    "wrong-task-demos-train": (lambda c: (["train", "low", "--task", "pen", "--demos", str(c.base["demos"]),
                                           "--out", str(c.out)], []), "holds 'pliers' demos, not 'pen'"),
    "wrong-task-demos-augment": (lambda c: (_augment(c.base["demos"], c.out, task="pen"), []),
                                 "holds 'pliers' demos, not 'pen'"),
    "run-without-checkpoints-eval": (lambda c: (_eval(d := _mkdir(c.tmp / "run")), [d]), "no trained"),
    "run-without-checkpoints-eval-subgoals": (lambda c: (["eval-subgoals", "--run", str(d := _mkdir(c.tmp / "run")),
                                                          "--task", TASK, "--demos", str(c.base["demos"])], [d]),
                                              "no trained high level"),
    "truncated-checkpoint-eval": (lambda c: (_eval(d := _bad_checkpoints(c, "truncated")), [d]),
                                  "not a readable checkpoint"),
    "truncated-checkpoint-train-resume": (lambda c: (_train(c.base["demos"], (d := _bad_checkpoints(
        c, "truncated")) / "low"), [d]), "not a readable checkpoint"),
    "code-running-pickle-eval": (lambda c: (_eval(d := _bad_checkpoints(c, "pickle")), [d, c.tmp / "pwned"]),
                                 "not a readable checkpoint (UnpicklingError)"),
    "code-running-pickle-train-resume": (lambda c: (_train(c.base["demos"], (d := _bad_checkpoints(
        c, "pickle")) / "low"), [d, c.tmp / "pwned"]), "not a readable checkpoint (UnpicklingError)"),
}


def _without_traj_info_of(root: Path) -> Path:
    (root / "traj_000001" / "traj_info.json").unlink()
    return root


def _without_pretrain_traj_info(root: Path) -> Path:
    (root / "shard_00000" / "traj_000000" / "traj_info.json").unlink()
    return root


def _traj_info_text(root: Path, text: str) -> Path:
    (root / "traj_000001" / "traj_info.json").write_text(text)
    return root


def _renumbered(root: Path) -> Path:
    (root / "traj_000001").rename(root / "traj_000007")
    return root


def _no_meta(root: Path) -> Path:
    (root / "meta.json").unlink()
    return root


def _mkdir(path: Path) -> Path:
    path.mkdir()
    return path


def _pretrain_meta(root: Path, text: str) -> Path:
    (root / "pretrain.json").write_text(text)
    return root


def _pretrain_fields(root: Path, **fields: Any) -> Path:
    meta = json.loads((root / "pretrain.json").read_text())
    meta.update(fields)
    (root / "pretrain.json").write_text(json.dumps(meta))
    return root


def _error_line(err: str) -> str:
    # Split on newlines only: a progress bar redraws itself with carriage returns on one line.
    lines = [line for line in err.split("\n") if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("dexcraft: error:"), err
    return lines[0]


@pytest.mark.parametrize("name", list(ROWS))
def test_bad_input_is_one_line_exit_2_and_no_output(name, base, request, tmp_path, capsys):
    build, expected = ROWS[name]
    case = Case(base, lambda: request.getfixturevalue("g2d"), tmp_path)
    argv, watched = build(case)
    watched = [case.out, *watched]
    before = [_snapshot(path) for path in watched]
    capsys.readouterr()
    status = main(argv)
    err = capsys.readouterr().err
    assert status == 2, err
    line = _error_line(err)
    assert expected in line, line
    for path, snapshot in zip(watched, before, strict=True):
        assert _snapshot(path) == snapshot, f"{path} changed"


# ------------------------------------------------------------------------------- the rows outside the table

def test_an_error_under_a_progress_bar_starts_its_own_line(monkeypatch, capsys):
    from tqdm import tqdm

    from learning.cli import sim

    def command(args: Any) -> int:
        bar = tqdm(total=4, desc="working")
        bar.update(1)
        raise DexcraftError("the input went bad half-way")

    monkeypatch.setattr(sim, "cmd_tasks", command)
    assert main(["tasks"]) == 2
    lines = capsys.readouterr().err.split("\n")
    errors = [line for line in lines if "dexcraft: error:" in line]
    assert errors == ["dexcraft: error: the input went bad half-way"], lines


def test_stats_says_it_counted_around_a_corrupt_attempts_line(g2d, tmp_path, capsys):
    root = Path(shutil.copytree(g2d, tmp_path / "g2d"))
    with (root / "attempts.jsonl").open("a") as handle:
        handle.write('{"accepted": tr\n[1, 2]\n')
    assert main(["pretrain-data", "stats", str(root), "--no-figures", "--json"]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert summary["num_attempts"] == 1 and summary["skipped_lines"] == {"attempts.jsonl": 2}
    warnings = [line for line in captured.err.splitlines() if line.strip()]
    assert len(warnings) == 1 and warnings[0].startswith("dexcraft: warning:") and " 2 unreadable" in warnings[0]


def test_clean_stats_have_no_skipped_lines(g2d, capsys):
    assert main(["pretrain-data", "stats", str(g2d), "--no-figures", "--json"]) == 0
    captured = capsys.readouterr()
    assert "skipped_lines" not in json.loads(captured.out.strip().splitlines()[-1]) and not captured.err.strip()


@pytest.mark.parametrize("action", [np.zeros(22, dtype=np.complex128) + 1e-3j, np.full(22, np.nan),
                                    np.full(22, -np.inf), np.zeros(21), np.zeros((2, 22)), ["a"] * 22,
                                    [[0.0], [0.0, 1.0]]],
                         ids=["complex", "nan", "inf", "short", "batched", "strings", "ragged"])
def test_env_step_refuses_a_bad_action_with_one_clear_error(action):
    from dexcraft_pb.registration import make

    with make(TASK, obs_mode="state") as env:
        env.reset(seed=0)
        with pytest.raises(ActionError, match="action"):
            env.step(action)


def test_the_demo_writer_refuses_complex_actions():
    from dexcraft_pb.demos.dataset import Trajectory

    obs = {"qpos": np.zeros(22, dtype=np.float32)}
    info = {"grasp": False, "align": False, "trigger": False, "success": False, "stage": 0,
            "joint_position": 0.0}
    with pytest.raises(ActionError, match="real numbers"):
        Trajectory(seed=0).add(obs, np.zeros(22) + 1j, info, np.zeros(7), np.zeros(7))


def test_normalizer_refuses_nan_with_a_dexcraft_error():
    from learning.data.normalizer import MinMaxNormalizer

    data = torch.zeros(5, 3)
    data[2, 1] = float("nan")
    with pytest.raises(DexcraftError, match=r"features \[1\]"):
        MinMaxNormalizer(3).fit(data)


# --------------------------------------------------------------------------------------- real subprocesses

def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "learning.cli.main", *args]


def test_tasks_prints_nothing_on_stderr():
    proc = subprocess.run(_cli("tasks"), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and len(proc.stdout.splitlines()) == 6
    assert proc.stderr == ""  # PyBullet's "pybullet build time: ..." banner included


def test_an_error_is_the_only_stderr_line_of_a_real_process(tmp_path):
    proc = subprocess.run(_cli("demos", "inspect", str(_write_meta_text(_mkdir(tmp_path / "d"), "null"))),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("dexcraft: error:"), proc.stderr


def _children(pid: int) -> list[int]:
    """The live worker processes (multiprocessing spawn children) whose parent is ``pid``."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except (FileNotFoundError, ProcessLookupError):
            continue
        if int(fields[1]) == pid and fields[0] not in "ZX" and b"spawn_main" in cmdline:
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state not in "ZX"


def _cpu_s(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except FileNotFoundError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_generation_workers_end_when_the_parent_is_killed(tmp_path):
    from tests.pretrain.test_trajectories import write_scripted_dexonomy

    write_scripted_dexonomy(tmp_path / "dexonomy", 8, seed=0)
    parent = subprocess.Popen(_cli("pretrain-data", "generate", "--source", "dexonomy", str(tmp_path / "dexonomy"),
                                   "--num", "20", "--workers", "2", "--out", str(tmp_path / "out"), "--json"),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and parent.poll() is None:
            workers = _children(parent.pid)
            if len(workers) == 2 and all(_cpu_s(p) > 1.0 for p in workers):  # both loading or at work
                break
            time.sleep(0.1)
        assert parent.poll() is None and len(workers) == 2, "the workers never got busy"
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 3
        while any(_alive(p) for p in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(_alive(p) for p in workers), "workers outlived their killed parent"
    finally:
        for pid in [parent.pid, *workers]:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        parent.wait()
