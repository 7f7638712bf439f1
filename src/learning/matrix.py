"""The experiment matrix of tox.ini run outside tox: cells in dependency order, locally or as Ray tasks.

tox.ini stays the one definition of the matrix: :func:`read_cells` asks tox itself (``tox config -m LABEL -k
commands depends set_env``) for each env's commands (substituted, one per line), its ``depends`` and its
environment. A cell starts once the cells it depends on (among those selected) have succeeded; a cell whose
dependency failed is skipped. Commands run with tox's working directory, the folder of tox.ini.

On Ray nothing is assumed shared: a cell's task gets a tar of the folders its commands name that exist (under
the tox.ini folder) through the object store, runs in a temporary folder, and returns a tar of the files it
wrote, which the driver writes into its own folders before the cells depending on it start.
"""

from __future__ import annotations

import fnmatch
import io
import os
import re
import shlex
import subprocess
import sys
import tarfile
import tempfile
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dexcraft_pb.errors import DexcraftError
from dexcraft_pb.io import LOCK_NAME

TOX_OWN = ("TOX_", "VIRTUAL_ENV", "PIP_")  # variables tox sets for its own virtualenvs, not the matrix's
FAILED, SKIPPED = "failed", "skipped"


@dataclass(frozen=True)
class Cell:
    """One tox env: its commands (argument lists), the envs it waits for and its ``set_env``."""

    name: str
    commands: tuple[tuple[str, ...], ...]
    depends: tuple[str, ...] = ()
    env: dict[str, str] = field(default_factory=dict)


def read_cells(tox_ini: str | os.PathLike[str], label: str, patterns: Sequence[str] = ()) -> list[Cell]:
    """The envs of ``label`` in tox.ini (those matching one of the glob ``patterns``, if any), in tox's order."""
    done = _tox(tox_ini, "config", "-m", label, "-k", "commands", "depends", "set_env")
    cells = parse_config(done)
    if patterns:
        cells = [c for c in cells if any(fnmatch.fnmatchcase(c.name, p) for p in patterns)]
    if not cells:
        which = f" matching {', '.join(patterns)}" if patterns else ""
        raise DexcraftError(f"{tox_ini}: no env labelled {label}{which}")
    return cells


def _tox(tox_ini: str | os.PathLike[str], *args: str) -> str:
    if not Path(tox_ini).is_file():
        raise DexcraftError(f"{tox_ini}: no such file (the matrix is read from tox.ini; see --tox-ini)")
    clean = {k: v for k, v in os.environ.items() if not k.startswith("TOX")}
    try:
        done = subprocess.run([sys.executable, "-m", "tox", "-c", str(tox_ini), *args], capture_output=True,
                              text=True, env=clean, timeout=300)
    except subprocess.TimeoutExpired:
        raise DexcraftError(f"tox config of {tox_ini} did not answer in 300 s") from None
    if done.returncode != 0:
        reason = (done.stderr.strip() or done.stdout.strip() or "no output").splitlines()[-1]
        if "No module named tox" in reason:
            reason = "tox is not installed here (pip install -e .[dev])"
        raise DexcraftError(f"tox cannot read {tox_ini}: {reason}")
    return done.stdout


def parse_config(text: str) -> list[Cell]:
    """Cells from ``tox config`` output: ``[testenv:NAME]`` sections of ``key = value`` with indented lines."""
    sections: dict[str, dict[str, list[str]]] = {}
    current: dict[str, list[str]] = {}
    key = ""
    for line in text.splitlines():
        if match := re.fullmatch(r"\[testenv:(.+)\]", line):
            current = sections.setdefault(match[1], {})
        elif match := re.fullmatch(r"(\w+) =\s?(.*)", line):
            key = match[1]
            current[key] = [match[2]] if match[2].strip() else []
        elif line.startswith("  ") and key:
            current[key].append(line.strip())
    cells = []
    for name, keys in sections.items():
        if name.startswith("."):  # .pkg: tox's packaging env
            continue
        depends = tuple(d for line in keys.get("depends", []) for d in re.split(r"[\s,]+", line) if d)
        env = dict(line.split("=", 1) for line in keys.get("set_env", []) if "=" in line)
        cells.append(Cell(name, tuple(tuple(shlex.split(c)) for c in keys.get("commands", [])), depends,
                          {k: v for k, v in env.items() if not k.startswith(TOX_OWN)}))
    return cells


def order(cells: Sequence[Cell]) -> list[Cell]:
    """``cells`` with every cell after the selected cells it depends on (tox's order otherwise kept)."""
    names = {c.name for c in cells}
    placed: list[Cell] = []
    done: set[str] = set()
    left = list(cells)
    while left:
        ready = [c for c in left if all(d in done for d in c.depends if d in names)]
        if not ready:
            raise DexcraftError(f"the depends of {', '.join(c.name for c in left)} form a cycle")
        placed.extend(ready)
        done.update(c.name for c in ready)
        left = [c for c in left if c.name not in done]
    return placed


def plan_lines(cells: Sequence[Cell]) -> list[str]:
    """The plan, one line per cell in order: ``N. NAME  <- DEPENDS`` (a dependency not selected is marked)."""
    names = {c.name for c in cells}
    lines = []
    for i, cell in enumerate(order(cells), 1):
        deps = [d if d in names else f"{d} (not selected: assumed done)" for d in cell.depends]
        lines.append(f"{i}. {cell.name}" + (f"  <- {', '.join(deps)}" if deps else "") +
                     f"  ({len(cell.commands)} commands)")
    return lines


def argv_of(command: Sequence[str]) -> list[str]:
    """A matrix command as run here: ``dexcraft`` is this interpreter's CLI (no entry point needed)."""
    if command and command[0] == "dexcraft":
        return [sys.executable, "-m", "learning.cli.main", *command[1:]]
    return list(command)


def run_commands(cell: Cell, cwd: str | os.PathLike[str]) -> int:
    """The cell's commands in ``cwd`` with its environment; the exit status of the first that fails, else 0."""
    env = {**os.environ, **cell.env}
    for command in cell.commands:
        try:
            code = subprocess.run(argv_of(command), cwd=cwd, env=env).returncode
        except OSError as err:
            print(f"matrix: {cell.name}: cannot run {command[0]}: {err}", file=sys.stderr, flush=True)
            return 127
        if code != 0:
            print(f"matrix: {cell.name}: exit {code} from: {shlex.join(command)}", file=sys.stderr, flush=True)
            return code
    return 0


def schedule(cells: Sequence[Cell], start: Callable[[Cell], None], wait: Callable[[], tuple[str, int]],
             progress: bool = False) -> dict[str, Any]:
    """Start each cell once its selected dependencies succeeded (``start``), collect ends (``wait``: name, exit
    status); returns name -> 0, ``("failed", status)`` or ``("skipped", dependency)`` in plan order."""
    planned = order(cells)
    names = {c.name for c in planned}
    status: dict[str, Any] = {}
    waiting, running = list(planned), 0
    bar = _bar(len(planned)) if progress else None
    try:
        while waiting or running:
            for cell in list(waiting):
                deps = [d for d in cell.depends if d in names]
                blocked = next((d for d in deps if d in status and status[d] != 0), None)
                if blocked is not None:
                    status[cell.name] = (SKIPPED, blocked)
                    waiting.remove(cell)
                elif all(status.get(d) == 0 for d in deps):
                    start(cell)
                    waiting.remove(cell)
                    running += 1
            if not running:
                continue  # only skips were left
            name, code = wait()
            running -= 1
            status[name] = 0 if code == 0 else (FAILED, code)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(last=name)
    finally:
        if bar is not None:
            bar.close()
    return {c.name: status[c.name] for c in planned}


def _bar(total: int) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc="matrix", unit="cell")


def run_local(cells: Sequence[Cell], cwd: str | os.PathLike[str], progress: bool = False) -> dict[str, Any]:
    """The cells one at a time in dependency order, in ``cwd`` (tox's working directory)."""
    started: list[Cell] = []

    def wait() -> tuple[str, int]:
        cell = started.pop(0)
        return cell.name, run_commands(cell, cwd)

    return schedule(cells, started.append, wait, progress)


def run_ray(cells: Sequence[Cell], cwd: str | os.PathLike[str], address: str, progress: bool = False,
            cpus: float = 1) -> dict[str, Any]:
    """The cells as Ray tasks (``cpus`` each), each started once its dependencies' files are back in ``cwd``."""
    from dexcraft_pb.cluster import ray_module

    ray = ray_module(address)
    base = Path(cwd).resolve()
    remote = ray.remote(num_cpus=cpus)(_cell_task)
    running: dict[Any, str] = {}

    def start(cell: Cell) -> None:
        shipped = relocated(cell, base)
        running[remote.remote(shipped, ray.put(pack_inputs(shipped, base)))] = cell.name

    def wait() -> tuple[str, int]:
        (ready,), _ = ray.wait(list(running), num_returns=1)
        name = running.pop(ready)
        try:
            code, written = ray.get(ready)
        except ray.exceptions.RayError as err:
            print(f"matrix: {name}: the Ray task failed: {str(err).splitlines()[0]}", file=sys.stderr, flush=True)
            return name, 1
        write_files(written, base)
        return name, code

    try:
        return schedule(cells, start, wait, progress)
    finally:
        for ref in running:
            ray.cancel(ref)  # a KeyboardInterrupt in the task, which stops its command too


def relocated(cell: Cell, base: Path) -> Cell:
    """The cell with every absolute path under ``base`` made relative to it (the task runs in its own folder)."""

    def local(value: str) -> str:
        path = Path(value)
        return str(path.relative_to(base)) if path.is_absolute() and path.is_relative_to(base) else value

    return Cell(cell.name, tuple(tuple(map(local, c)) for c in cell.commands), cell.depends,
                {k: local(v) for k, v in cell.env.items()})


def input_paths(cell: Cell, base: Path) -> list[str]:
    """The existing files and folders under ``base`` the (relocated) cell's commands name, outermost only."""
    named = {arg for command in cell.commands for arg in command if "/" in arg and not Path(arg).is_absolute()}
    found = sorted({p for p in named if (base / p).exists() and (base / p).resolve().is_relative_to(base)})
    return [p for p in found if not any(Path(p).is_relative_to(q) and p != q for q in found)]


def pack_inputs(cell: Cell, base: Path) -> bytes:
    """A tar of the cell's :func:`input_paths` (relative to ``base``), lock files left out."""
    return _tar(base, input_paths(cell, base), recursive=True)


def _tar(root: Path, names: Iterable[str], recursive: bool) -> bytes:
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w") as tar:
        for name in names:
            tar.add(root / name, arcname=name, recursive=recursive,
                    filter=lambda m: None if Path(m.name).name == LOCK_NAME else m)
    return buffer.getvalue()


def _cell_task(cell: Cell, inputs: bytes) -> tuple[int, bytes]:
    """A cell on a Ray worker: inputs unpacked in a temporary folder, the files it wrote or changed sent back."""
    from learning.eval.ray_eval import unpack

    with tempfile.TemporaryDirectory(prefix="dexcraft_cell_") as tmp:
        root = Path(tmp)
        unpack(inputs, root)
        before = _snapshot(root)
        code = run_commands(cell, root)
        after = _snapshot(root)
        changed = sorted(p for p, stamp in after.items() if p not in before or before[p] != stamp)
        return code, _tar(root, changed, recursive=False)


def _snapshot(root: Path) -> dict[str, tuple[int, int] | None]:
    """Relative path -> (size, mtime) of every file, None for a folder (so new empty folders come back too)."""
    stamps: dict[str, tuple[int, int] | None] = {}
    for path in root.rglob("*"):
        if path.name == LOCK_NAME or path.is_symlink():
            continue
        rel = str(path.relative_to(root))
        stamps[rel] = None if path.is_dir() else (path.stat().st_size, path.stat().st_mtime_ns)
    return stamps


def write_files(data: bytes, base: Path) -> None:
    """A task's tar of written files into ``base``: each file through a temporary file and a rename."""
    from learning.eval.ray_eval import write_bytes

    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        for member in tar.getmembers():
            target = (base / member.name).resolve()
            if not target.is_relative_to(base) or not (member.isfile() or member.isdir()):
                raise DexcraftError(f"a matrix task sent back {member.name!r}, outside {base} or not a file")
            if member.isdir():
                target.mkdir(parents=True, exist_ok=True)
                continue
            extracted = tar.extractfile(member)
            assert extracted is not None
            write_bytes(target, extracted.read())
            os.chmod(target, member.mode & 0o777)
