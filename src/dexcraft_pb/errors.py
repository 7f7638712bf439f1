"""Errors that mean "bad input": the command line prints their message on one line and exits with status 2."""

from __future__ import annotations


class DexcraftError(Exception):
    """Base of every user-facing error (bad file, bad flag, unknown name, bad shape)."""


class ActionError(DexcraftError, ValueError):
    """An action of the wrong shape, or with NaN/inf entries."""


class UnknownNameError(DexcraftError, KeyError):
    """An unknown task, robot, config or similar name; the message lists the known ones."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""
