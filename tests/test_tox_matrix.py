"""The experiment matrix in tox.ini covers every task and budget, and its commands name real CLI options."""

from __future__ import annotations

import configparser
import re
import shlex
from pathlib import Path

import pytest

from dexcraft_pb.tasks import TASK_NAMES
from learning.cli.main import build_parser

TOX_INI = Path(__file__).resolve().parents[1] / "tox.ini"


def _sections() -> dict[str, configparser.SectionProxy]:
    parser = configparser.ConfigParser(interpolation=None)
    parser.read(TOX_INI)
    return {name: parser[name] for name in parser.sections()}


@pytest.mark.parametrize("method", ["expert", "demos", "hpscratch"])
def test_every_task_is_in_the_matrix(method: str):
    names = [n for n in _sections() if n.startswith(f"testenv:{method}-")]
    assert len(names) == 1, names
    factors = re.findall(r"\{([^}]*)\}", names[0])
    assert set(factors[0].split(",")) == set(TASK_NAMES)
    if method != "expert":
        assert factors[1].split(",") == ["d20", "d50", "d100"]


def test_matrix_commands_parse():
    """Each dexcraft command line of the matrix is accepted by the CLI parser (placeholders filled in)."""
    parser = build_parser()
    lines = [line.strip() for section in _sections().values()
             for line in section.get("commands", "").replace("\\\n", " ").splitlines()]
    # a factor-conditional line ("spray_bottle: dexcraft ...", "!spray_bottle: ...") runs only in matching envs
    commands = [re.sub(r"^!?[\w,]+:\s*", "", line) for line in lines]
    commands = [line for line in commands if line.startswith("dexcraft")]
    assert len(commands) >= 9
    spray_low = [line for line in lines if line.startswith("spray_bottle: dexcraft train low")]
    assert len(spray_low) == 1 and "--goal-noise 0.03" in spray_low[0]
    for line in commands:
        argv = shlex.split(re.sub(r"\{env:(\w+)\}", lambda m: {"TASK": "pen", "DEMOS": "20"}.get(m[1], "x"), line))
        parser.parse_args(argv[1:])  # exits 2 on an unknown option
