"""A seeded golden run of the whole pipeline: a change that alters datasets, losses or evaluation shows here.

``scripts/fingerprint.py`` collects 2 expert demos of pliers, augments them to 2 with MimicGen, trains each level
30 steps and evaluates 3 short episodes; ``data/fingerprint_pliers.json`` holds what that gave when recorded
(the same on the code of this round's refactor and on the code before it). A change that is meant to alter
results records a new file with the script and says why in its commit.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_pipeline_gives_the_recorded_fingerprint(tmp_path):
    recorded = ROOT / "tests" / "data" / "fingerprint_pliers.json"
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "fingerprint.py"), "--out", str(tmp_path / "fp"),
                           "--compare", str(recorded)], capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1])["task"] == "pliers"
