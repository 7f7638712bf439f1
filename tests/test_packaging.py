"""A built wheel carries the robot URDFs, so `pip install .`, tox and wheels work without a source checkout."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _setuptools_builds_wheels() -> bool:
    try:
        import setuptools
    except ImportError:
        return False
    return tuple(int(p) for p in setuptools.__version__.split(".")[:2]) >= (70, 1)


def test_a_wheel_ships_the_urdfs_and_runs_without_the_checkout(tmp_path):
    source = tmp_path / "source"
    source.mkdir()
    for name in ("setup.py", "setup.cfg", "pyproject.toml", "MANIFEST.in", "README.md"):
        shutil.copy2(ROOT / name, source / name)
    for folder in ("src", "urdf"):
        shutil.copytree(ROOT / folder, source / folder, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    wheels = tmp_path / "wheels"
    # setuptools 70.1 and later build wheels by themselves: then the installed one serves (fast, offline);
    # an older one (a fresh venv's bundled copy) builds in pip's isolated environment instead
    offline = ["--no-build-isolation"] if _setuptools_builds_wheels() else []
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "-q", "-w", str(wheels),
                    *offline], check=True, capture_output=True, timeout=600)
    (wheel,) = wheels.glob("dexcraft_pb-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for urdf in (ROOT / "urdf").glob("*.urdf"):
        assert f"dexcraft_pb/_urdf/{urdf.name}" in names
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--target", str(site), str(wheel), "-q"],
                   check=True, capture_output=True, timeout=600)
    env = dict(os.environ, PYTHONPATH=str(site), RL_WARNINGS="0")

    def dexcraft(*args: str) -> dict:
        proc = subprocess.run([sys.executable, "-m", "learning.cli.main", *args], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
        return json.loads(proc.stdout.strip().splitlines()[-1])

    info = dexcraft("robots", "info", "--json")
    assert info  # the robots load from the packaged URDFs
    probe = subprocess.run([sys.executable, "-c", "import dexcraft_pb; print(dexcraft_pb.urdf_dir())"], cwd=tmp_path,
                           env=env, capture_output=True, text=True, check=True)
    assert Path(probe.stdout.strip()) == site / "dexcraft_pb" / "_urdf"
    assert dexcraft("expert", "--task", "pen", "--episodes", "1", "--json")["episodes"] == 1
