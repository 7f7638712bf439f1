"""Argument types of ``dexcraft``: each turns one flag's text into a value, or a one-line reason it cannot.

argparse reports an ``ArgumentTypeError`` as ``argument --flag: <reason>``; any other exception would name the
function instead (``invalid _positive value``), so every parse failure here is an ``ArgumentTypeError``.
"""

from __future__ import annotations

import argparse
import math

from dexcraft_pb.registration import TASK_NAMES  # imports no simulator

# Seeds feed numpy's legacy global generator (``np.random.seed``), which takes 32-bit seeds only.
MAX_SEED = 2**32 - 1


def _integer(value: str, what: str) -> int:
    try:
        return int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {value!r}") from None


def _number(value: str, what: str) -> float:
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {value!r}") from None
    if not math.isfinite(number):
        raise argparse.ArgumentTypeError(f"must be {what}, got {value!r}")
    return number


def task_name(value: str) -> str:
    """One of ``TASK_NAMES``."""
    if value not in TASK_NAMES:
        raise argparse.ArgumentTypeError(f"unknown task {value!r}; tasks: {', '.join(TASK_NAMES)}")
    return value


def positive(value: str) -> int:
    """An integer >= 1 (counts: episodes, steps, workers, batch sizes)."""
    number = _integer(value, "a positive integer")
    if number < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return number


def count(value: str) -> int:
    """An integer >= 0 (how many GIFs)."""
    number = _integer(value, "an integer >= 0")
    if number < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {value}")
    return number


def seed(value: str) -> int:
    """An integer from 0 to ``MAX_SEED``."""
    what = f"an integer from 0 to {MAX_SEED}"
    number = _integer(value, what)
    if not 0 <= number <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be {what}, got {value}")
    return number


def non_negative(value: str) -> float:
    """A finite number >= 0 (noise scales)."""
    number = _number(value, "a number >= 0")
    if number < 0:
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {value}")
    return number


def scene_points(value: str) -> int:
    """0 (the whole cloud) to ``N_POINTS``."""
    from dexcraft_pb.keys import N_POINTS

    what = f"0 (the whole cloud) to {N_POINTS}"
    number = _integer(value, what)
    if not 0 <= number <= N_POINTS:
        raise argparse.ArgumentTypeError(f"must be {what}, got {value}")
    return number


def share(value: str) -> float:
    """A number from 0 to 1."""
    number = _number(value, "a number from 0 to 1")
    if not 0 <= number <= 1:
        raise argparse.ArgumentTypeError(f"must be a number from 0 to 1, got {value}")
    return number
