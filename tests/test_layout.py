"""The package layout rules: which layer may import which, and every module says what it is."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
MODULES = sorted(p for p in SRC.rglob("*.py") if "egg-info" not in str(p))


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _package(path: Path) -> str:
    return ".".join(path.relative_to(SRC).with_suffix("").parts)


@pytest.mark.parametrize(("layer", "forbidden"), [
    ("dexcraft_pb", ("learning",)),  # the simulation knows nothing about learning
    ("learning.eval", ("learning.cli", "learning.train")),
    ("learning.policies", ("learning.cli", "learning.train")),
    ("learning.data", ("learning.cli", "learning.train", "learning.policies")),
    ("learning.modules", ("learning.cli", "learning.train", "learning.policies", "learning.data")),
    ("learning.train", ("learning.cli",)),
])
def test_layers_import_only_downwards(layer, forbidden):
    offenders = [f"{_package(p)} imports {name}" for p in MODULES if _package(p).startswith(layer)
                 for name in _imports(p) if any(name == f or name.startswith(f + ".") for f in forbidden)]
    assert not offenders, offenders


def test_every_module_says_what_it_is():
    missing = [_package(p) for p in MODULES if p.stat().st_size and not ast.get_docstring(ast.parse(p.read_text()))]
    assert not missing, missing
