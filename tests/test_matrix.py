"""``dexcraft matrix``: the tox matrix's cells in dependency order, run here or as Ray tasks with the same files."""

from __future__ import annotations

import io
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from dexcraft_pb.errors import DexcraftError
from learning.cli.main import main
from learning.matrix import Cell, _cell_task, order, pack_inputs, read_cells, relocated, run_local

pytest.importorskip("tox")

ROOT = Path(__file__).resolve().parents[1]
TOX_INI = ROOT / "tox.ini"


def _plan(capsys, label: str) -> list[tuple[str, list[str]]]:
    assert main(["matrix", "--label", label, "--dry-run", "--tox-ini", str(TOX_INI)]) == 0
    plan = []
    for line in capsys.readouterr().out.splitlines():
        head = line.split("  (")[0].split(". ", 1)[1]
        name, _, deps = head.partition("  <- ")
        plan.append((name, deps.split(", ") if deps else []))
    return plan


def test_the_smoke_plan_lists_the_smoke_envs_in_dependency_order(capsys):
    plan = _plan(capsys, "smoke")
    listed = subprocess.run([sys.executable, "-m", "tox", "-c", str(TOX_INI), "-l", "-m", "smoke"],
                            capture_output=True, text=True, check=True).stdout.split()
    assert sorted(name for name, _ in plan) == sorted(listed)
    position = {name: i for i, (name, _) in enumerate(plan)}
    assert plan[position["smoke-oracle"]][1] == ["smoke-hpscratch"]
    assert all(position[d] < position[name] for name, deps in plan for d in deps)


def test_the_table1_plan_puts_every_prerequisite_first(capsys):
    plan = _plan(capsys, "table1")
    position = {name: i for i, (name, _) in enumerate(plan)}
    assert len(plan) == len(position) > 70
    for name, deps in plan:
        assert all(position[d] < position[name] for d in deps)
        if name.startswith("hppretrain-"):
            assert position["pretrain"] < position[name] and f"mimicgen-{name.split('-')[1]}" in deps


def test_cells_read_from_tox_carry_commands_and_environment():
    (cell,) = read_cells(TOX_INI, "smoke", ["smoke-dp3"])
    assert cell.commands[0][:3] == ("dexcraft", "demos", "collect") and cell.depends == ()
    assert cell.env["OMP_NUM_THREADS"] == "1" and not any(k.startswith("TOX_") for k in cell.env)
    with pytest.raises(DexcraftError, match=r"no env labelled smoke matching nothing-\*"):
        read_cells(TOX_INI, "smoke", ["nothing-*"])


def test_a_dependency_cycle_is_one_clear_error():
    with pytest.raises(DexcraftError, match="cycle"):
        order([Cell("a", (), ("b",)), Cell("b", (), ("a",))])


def _python(code: str, *args: str) -> tuple[str, ...]:
    return (sys.executable, "-c", code, *args)


WRITE_A = "import pathlib,sys; p=pathlib.Path(sys.argv[1]); p.mkdir(parents=True, exist_ok=True); " \
          "(p/'x.txt').write_text(pathlib.Path(sys.argv[2]).read_text() + ' then A')"
WRITE_B = "import os,pathlib,sys; p=pathlib.Path(sys.argv[2]); p.mkdir(parents=True, exist_ok=True); " \
          "(p/'y.txt').write_text((pathlib.Path(sys.argv[1])/'x.txt').read_text().upper() + os.environ['WORD'])"


def _fake_plan(base: Path) -> list[Cell]:
    """B (listed first) reads A's output; A reads a file already in the folder; B writes an absolute path."""
    (base / "data").mkdir(parents=True)
    (base / "data" / "in.txt").write_text("input")
    return [Cell("b", (_python(WRITE_B, "out/a", str(base / "out" / "b")),), ("a",), {"WORD": " and B"}),
            Cell("a", (_python(WRITE_A, "out/a", "data/in.txt"),))]


def _files(base: Path) -> dict[str, bytes]:
    return {str(p.relative_to(base)): p.read_bytes() for p in sorted(base.rglob("*")) if p.is_file()}


def test_a_cell_task_sends_back_only_what_it_wrote(tmp_path):
    base = tmp_path / "base"
    b, a = _fake_plan(base)
    assert run_local([a], base) == {"a": 0}
    b = Cell("b", (_python(WRITE_B, "out/a", "out/b"),), (), b.env)  # relative, as the Ray path sends it
    code, written = _cell_task(b, pack_inputs(b, base))
    with tarfile.open(fileobj=io.BytesIO(written)) as tar:
        names = sorted(m.name for m in tar.getmembers())
    assert code == 0 and names == ["out/b", "out/b/y.txt"]  # not out/a/x.txt, the input it was given


def test_a_failed_cell_skips_the_cells_that_need_it(tmp_path):
    base = tmp_path / "base"
    b, _ = _fake_plan(base)
    failing = Cell("a", (_python("raise SystemExit(3)"),))
    assert run_local([b, failing], base) == {"a": ("failed", 3), "b": ("skipped", "a")}
    assert not (base / "out").exists()


def test_the_plan_through_ray_writes_the_files_of_the_local_scheduler(tmp_path):
    ray = pytest.importorskip("ray")
    from learning.matrix import run_ray

    local, remote = tmp_path / "local", tmp_path / "remote"
    assert run_local(_fake_plan(local), local) == {"a": 0, "b": 0}
    assert _files(local)["out/b/y.txt"] == b"INPUT THEN A and B"
    plan = _fake_plan(remote)
    # the task runs in a folder of its own: B's absolute output path is made relative to it
    assert relocated(plan[0], remote).commands[0][-1] == "out/b"
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        assert run_ray(plan, remote, "auto") == {"a": 0, "b": 0}
    finally:
        ray.shutdown()
    assert _files(remote) == _files(local)
