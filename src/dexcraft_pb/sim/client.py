"""One PyBullet client per environment, configured with the project's measured physics settings.

No module-level PyBullet state is used anywhere in the project: every function takes the client it acts on.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import pybullet
from pybullet_utils.bullet_client import BulletClient


@dataclass(frozen=True)
class PhysicsConfig:
    """Engine settings (reference/pybullet_grasping.md: the set under which friction grasps hold).

    Attributes:
        time_step: physics step in seconds (1/240).
        solver_iterations: constraint-solver iterations per step.
        control_hz: control rate; ``substeps = round(1 / (time_step * control_hz))``.
        gravity: world gravity along z, m/s^2.
        cone_friction: the friction cone (1) rather than the pyramid approximation (0).
    """

    time_step: float = 1.0 / 240.0
    solver_iterations: int = 50
    control_hz: float = 20.0
    gravity: float = -9.81
    cone_friction: bool = True

    @property
    def substeps(self) -> int:
        return round(1.0 / (self.time_step * self.control_hz))


def make_client(gui: bool = False, config: PhysicsConfig | None = None) -> BulletClient:
    """A new DIRECT (or GUI) client with ``config`` applied and deterministic pair ordering."""
    config = config or PhysicsConfig()
    with _quiet_c_stdout():
        client = BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)
    configure(client, config)
    return client


def configure(client: BulletClient, config: PhysicsConfig) -> None:
    client.setPhysicsEngineParameter(
        fixedTimeStep=config.time_step,
        numSolverIterations=config.solver_iterations,
        numSubSteps=0,
        enableConeFriction=int(config.cone_friction),
        deterministicOverlappingPairs=1,
    )
    client.setGravity(0.0, 0.0, config.gravity)


@contextlib.contextmanager
def _quiet_c_stdout() -> Iterator[None]:
    """Drop what PyBullet's C code prints on connect ("argv[0]=" ...), so JSON output stays the last line.

    The C library buffers stdout when it is a pipe and would flush it at exit, after our own output; so the
    buffer is flushed into /dev/null before the real stdout is put back.
    """
    sys.stdout.flush()
    libc = ctypes.CDLL(None)
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        libc.fflush(None)
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)
