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


@pytest.mark.parametrize("method", ["expert", "demos", "hpscratch", "hppretrain"])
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
    assert len(spray_low) == 2 and all("--goal-noise 0.03" in line for line in spray_low)
    # tox applies a factor condition to a line's first physical line only: conditional lines never continue
    assert not [line for section in _sections().values() for line in section.get("commands", "").splitlines()
                if re.match(r"^\s*!?[\w,]+:\s*dexcraft", line) and line.rstrip().endswith("\\")]
    for line in commands:
        argv = shlex.split(re.sub(r"\{env:(\w+)\}", lambda m: {"TASK": "pen", "DEMOS": "20"}.get(m[1], "x"), line))
        parser.parse_args(argv[1:])  # exits 2 on an unknown option


def test_hppretrain_fine_tunes_the_shared_pretraining_run():
    """One `pretrain` env generates and pretrains; every hppretrain env runs it (a no-op once done) and starts
    its low level from that run's folder."""
    sections = _sections()
    pretrain = sections["testenv:pretrain"]["commands"].replace("\\\n", " ")
    out = re.search(r"dexcraft pretrain --data \S+ .*--out (\S+)", pretrain)
    assert out is not None and "pretrain-data generate" in pretrain
    (name,) = [n for n in sections if n.startswith("testenv:hppretrain-")]
    env = sections[name]
    # tox applies a factor condition to a line's first physical line only: conditional lines never continue
    assert not [line for line in env["commands"].splitlines()
                if re.match(r"^\s*!?[\w,]+:\s*dexcraft", line) and line.rstrip().endswith("\\")]
    commands = env["commands"].replace("\\\n", " ")
    assert "{[testenv:pretrain]commands}" in commands and env["depends"].strip() == "pretrain"
    lows = [line for line in commands.splitlines() if "dexcraft train low" in line]
    assert len(lows) == 2 and all(f"--init-from {out[1]}" in line and "--method hp_pretrain" in line for line in lows)
    assert "dexcraft eval --method hp_pretrain" in commands
