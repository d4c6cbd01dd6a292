"""The hardware cell's command log: append-only JSON lines, flushed per record.

Every packet sent (or, in a dry run, encoded), every refusal and clamp, every arm, disarm and
E-stop, and every fault seen is one line: a JSON object with at least ``t`` (the cell's clock,
s) and ``event``. Each line is written and flushed before the cell goes on, so a crash loses
nothing already sent; ``fsync=True`` also survives a power cut, at a cost per record.

Examples
--------
>>> import tempfile, pathlib
>>> path = pathlib.Path(tempfile.mkdtemp()) / "cell.jsonl"
>>> with CommandLog(path) as log:
...     _ = log.write(0.0, "arm", dry_run=False)
...     _ = log.write(0.01, "sent", seq=1, delta_um=[5, 0, 0])
>>> [r["event"] for r in read_log(path)]
['arm', 'sent']
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

__all__ = ["CommandLog", "read_log"]


def _clean(v):
    if isinstance(v, float):
        return round(v, 6) if math.isfinite(v) else repr(v)
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if hasattr(v, "tolist"):
        return _clean(v.tolist())
    if isinstance(v, (str, int, bool)) or v is None:
        return v
    return repr(v)


class CommandLog:
    """Append JSON lines to ``path`` (its folder is created; an existing log is appended to)."""

    def __init__(self, path, *, fsync: bool = False):
        if path is None or not isinstance(path, (str, os.PathLike)):
            raise TypeError(f"log_path must be a file path, got {type(path).__name__}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fsync = bool(fsync)
        self._file = open(self.path, "a", encoding="utf-8")
        self.records = 0

    def write(self, t: float, event: str, **fields) -> dict:
        record = {"t": _clean(float(t)), "event": str(event), **{k: _clean(v) for k, v in fields.items()}}
        self._file.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._file.flush()
        if self.fsync:
            os.fsync(self._file.fileno())
        self.records += 1
        return record

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __enter__(self) -> "CommandLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_log(path) -> list[dict]:
    """The records of a command log (a torn last line, from a crash mid-write, is skipped)."""
    out = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out
