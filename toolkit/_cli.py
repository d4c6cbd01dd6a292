"""Argument types shared by the command lines: a bad value ends in one line and exit code 2
(argparse's own ``argument --x: ...`` message), never a traceback."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

__all__ = ["nonnegative_int", "writable_dir"]


def nonnegative_int(text: str) -> int:
    """An integer >= 0 (a seed).

    >>> nonnegative_int("7")
    7
    """
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {value}")
    return value


def writable_dir(text: str) -> Path:
    """A folder that exists or can be made, and that takes a file: checked before any work."""
    path = Path(text)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"cannot write to {text!r}: {exc.strerror or exc}") from None
    return path
