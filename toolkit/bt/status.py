"""Node status (thesis section 2.3.1)."""

from __future__ import annotations

import enum

__all__ = ["Status", "as_status"]


class Status(enum.Enum):
    """What a node reports after a tick: SUCCESS, FAILURE, RUNNING, or INVALID (not ticked yet, or reset)."""

    SUCCESS = "SUCCESS"
    FAILURE = "FAILURE"
    RUNNING = "RUNNING"
    INVALID = "INVALID"

    def __str__(self) -> str:
        return self.value


_FROM_BOOL = {True: Status.SUCCESS, False: Status.FAILURE}


def as_status(value, where: str) -> Status:
    """A Status from a Status or a bool; anything else is an error naming ``where``."""
    if value.__class__ is Status:
        return value
    if value is True or value is False:
        return _FROM_BOOL[value]
    raise TypeError(f"{where} must return a Status or a bool, got {type(value).__name__}: {value!r}")
