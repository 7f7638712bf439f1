"""Simulation plumbing: one PyBullet client per env, poses, URDF writing.

Importing this package imports PyBullet once with file descriptor 2 pointed at /dev/null, because PyBullet's C
module prints its build time on stderr when it loads ("pybullet build time: ..."), and a ``dexcraft`` command's
stderr is for its one error line. ``dexcraft_pb`` imports this package first, so every later ``import pybullet``
finds the module loaded and prints nothing.
"""

from __future__ import annotations

import importlib
import os
import sys


def _import_pybullet_quietly() -> None:
    if "pybullet" in sys.modules:
        return
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to protect
        importlib.import_module("pybullet")
        return
    sys.stderr.flush()
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        importlib.import_module("pybullet")
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


_import_pybullet_quietly()
