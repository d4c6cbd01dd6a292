"""What a surgeon's approval is: the SHA-256 digest of the plan as it will be executed, who
approved it, and when. The hardware cell executes a plan only with a matching approval, so a
plan changed after approval (one via-point moved by a micron) is refused.

The digest covers what the executor uses: the pattern, every tool-down via-point on the
surface, the guidance plane's normal (the tool is lifted and retracted along it), the tool
(its radius, zone margin and spot tolerance: :class:`toolkit.tool.Tool`) and the forbidden
zones. It is taken over canonical JSON (sorted keys, no spaces,
floats in full), so it is the same on any machine.

Examples
--------
>>> class P:  # any object with a plan's attributes
...     pattern, segments, tool_radius, forbidden_zones, plane = "zigzag", [[[0.0, 0.0, -6.0]]], 1.5, (), None
>>> a = Approval.of(P(), "Dr. Hu", at="2026-12-16T12:00:00+00:00")
>>> a.matches(P()), len(a.digest)
(True, 64)
>>> moved = P(); moved.segments = [[[0.0, 0.0, -5.999]]]
>>> a.matches(moved)
False
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..executable import executable

__all__ = ["Approval", "plan_digest"]


def _canonical(plan) -> dict:
    try:
        segments = [np.asarray(g, float).reshape(-1, 3).tolist() for g in plan.segments]
    except (AttributeError, TypeError, ValueError):
        raise TypeError(f"plan must have segments of (K, 3) via-points, got {type(plan).__name__}") from None
    plan = executable(plan)  # what the executor reads of it
    normal = None if plan.plane is None else np.asarray(plan.plane.normal, float).tolist()
    zones = [z.to_dict() for z in plan.forbidden_zones]
    tool = plan.tool  # the executor takes its disc and tolerances from the plan's tool
    return {"pattern": str(plan.pattern), "segments": segments, "normal": normal,
            "tool_radius": tool.radius_mm, "tool": asdict(tool), "forbidden_zones": zones}


def plan_digest(plan) -> str:
    """SHA-256 (hex) of the plan's canonical JSON (see the module notes for what it covers)."""
    text = json.dumps(_canonical(plan), sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class Approval:
    """A surgeon's approval of one plan.

    Attributes
    ----------
    digest : str
        :func:`plan_digest` of the approved plan.
    approved_by : str
        Who approved it.
    approved_at : str
        When, ISO 8601 with its time zone.
    pattern : str
        The plan's pattern, for people reading the file.
    """

    digest: str
    approved_by: str
    approved_at: str
    pattern: str = ""

    def __post_init__(self):
        if not (isinstance(self.digest, str) and len(self.digest) == 64
                and all(c in "0123456789abcdef" for c in self.digest)):
            raise ValueError(f"digest must be 64 lowercase hex digits (SHA-256), got {self.digest!r}")
        if not isinstance(self.approved_by, str) or not self.approved_by.strip():
            raise ValueError(f"approved_by must name who approved the plan, got {self.approved_by!r}")
        try:
            at = _dt.datetime.fromisoformat(self.approved_at)
        except (TypeError, ValueError):
            raise ValueError(f"approved_at must be an ISO 8601 time, got {self.approved_at!r}") from None
        if at.tzinfo is None:
            raise ValueError(f"approved_at must carry its time zone, got {self.approved_at!r}")

    @classmethod
    def of(cls, plan, approved_by: str, *, at: str | None = None) -> "Approval":
        """The approval of ``plan`` by ``approved_by``, now (UTC) unless ``at`` is given."""
        when = at if at is not None else _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        return cls(plan_digest(plan), approved_by, when, str(getattr(plan, "pattern", "")))

    def matches(self, plan) -> bool:
        """The plan is, to the last bit, the one approved."""
        return plan_digest(plan) == self.digest

    def save(self, path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(asdict(self), indent=1))
        return path

    @classmethod
    def load(cls, path) -> "Approval":
        try:
            data = json.loads(Path(path).read_text())
            return cls(**data)
        except (TypeError, KeyError, json.JSONDecodeError) as exc:
            raise ValueError(f"{path} is not an approval file: {exc}") from None
