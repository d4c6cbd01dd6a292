"""The tick log: every node's net status change in each tick, saved and loaded as JSON lines."""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

from .status import Status

__all__ = ["LogEntry", "TickLog"]


class LogEntry(NamedTuple):
    """One net status change: over ``tick``, node ``uid`` (named ``node``) went ``old`` -> ``new``.

    ``time`` is the wall time of the tick, in seconds since the tree was built; ``message``
    holds the error of a node that failed by an exception.
    """

    tick: int
    uid: int | None
    node: str
    old: Status
    new: Status
    time: float
    message: str | None = None

    def to_dict(self) -> dict:
        return {"tick": self.tick, "uid": self.uid, "node": self.node, "old": self.old.value, "new": self.new.value,
                "time": self.time, "message": self.message}

    @classmethod
    def from_dict(cls, d: dict) -> "LogEntry":
        return cls(int(d["tick"]), d.get("uid"), d["node"], Status(d["old"]), Status(d["new"]), float(d["time"]),
                   d.get("message"))


class TickLog(list):
    """The tree's status changes, in order; saves and loads as JSON lines."""

    def save(self, path) -> Path:
        """Write one JSON object per line."""
        p = Path(path)
        with p.open("w") as f:
            for entry in self:
                f.write(json.dumps(entry.to_dict()) + "\n")
        return p

    @classmethod
    def load(cls, path) -> "TickLog":
        """Read a log written by :meth:`save`."""
        out = cls()
        for i, line in enumerate(Path(path).read_text().splitlines(), start=1):
            if line.strip():
                try:
                    out.append(LogEntry.from_dict(json.loads(line)))
                except (KeyError, ValueError, TypeError) as exc:
                    raise ValueError(f"{path}: line {i} is not a tick-log entry: {exc!r}") from None
        return out

    @property
    def last_tick(self) -> int:
        return max((e.tick for e in self), default=0)

    def statuses_at(self, tick: int) -> dict[int, Status]:
        """Every logged node's status (by uid) at the end of ``tick``: the replay."""
        out: dict[int, Status] = {}
        for e in self:
            if e.tick > tick:
                break
            out[e.uid] = e.new
        return out
