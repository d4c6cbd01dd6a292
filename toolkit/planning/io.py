"""Plans on disk: JSON that :func:`load_plans` reads back into the same :class:`Plan` objects.

One file holds the plans of several residues, ``{residue id: [Plan, ...]}`` (ranked), with
every field: the pattern, the tool-down segments on the surface and on the guidance plane,
the metrics, the plane, the outline, the tool (its radius, zone margin and spot tolerance; a file
from before the tool had a home gives its radius alone), the zones and the via-points' clearance. Floats are written in full (JSON's
shortest round-trip repr), so a loaded plan equals the saved one exactly.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..geometry import Plane
from .plan import Plan, PlanMetrics
from ..tool import Tool
from ..zones import ForbiddenZone

__all__ = ["save_plans", "load_plans", "plan_to_dict", "plan_from_dict"]

FORMAT = "toolkit.plans/1"


def _arr(a):
    return None if a is None else np.asarray(a, float).tolist()


def plan_to_dict(plan: Plan) -> dict:
    """A JSON-ready dict of ``plan``."""
    if not isinstance(plan, Plan):
        raise TypeError(f"plan must be a Plan, got {type(plan).__name__}")
    plane = None if plan.plane is None else {k: _arr(getattr(plan.plane, k)) for k in ("origin", "normal", "u", "v")}
    return {"pattern": plan.pattern, "segments": [_arr(s) for s in plan.segments],
            "segments_2d": [_arr(s) for s in plan.segments_2d], "metrics": asdict(plan.metrics), "plane": plane,
            "outline": _arr(plan.outline), "tool_radius": float(plan.tool_radius), "tool": asdict(plan.tool),
            "forbidden_zones": [z.to_dict() for z in plan.forbidden_zones],
            "clearance_mm": [_arr(c) for c in plan.clearance_mm]}


def plan_from_dict(data: dict) -> Plan:
    """The :class:`Plan` that :func:`plan_to_dict` wrote."""
    try:
        plane = data["plane"]
        plane = None if plane is None else Plane(*(np.asarray(plane[k], float) for k in ("origin", "normal", "u", "v")))
        return Plan(data["pattern"], [np.asarray(s, float).reshape(-1, 3) for s in data["segments"]],
                    PlanMetrics(**data["metrics"]), [np.asarray(s, float).reshape(-1, 2) for s in data["segments_2d"]],
                    plane, None if data["outline"] is None else np.asarray(data["outline"], float),
                    Tool(**data["tool"]) if "tool" in data else Tool(radius_mm=float(data["tool_radius"])),
                    tuple(ForbiddenZone.from_dict(z) for z in data.get("forbidden_zones", ())),
                    [np.asarray(c, float).reshape(-1) for c in data.get("clearance_mm", ())])
    except (KeyError, TypeError) as exc:
        raise ValueError(f"not a plan written by plan_to_dict: {exc}") from None


def save_plans(plans, path) -> Path:
    """Write ``{residue id: [Plan, ...]}`` (or a list of plans, as residue 0) to ``path`` as JSON."""
    if not isinstance(plans, dict):
        plans = {0: list(plans)}
    body = {"format": FORMAT, "residues": {str(int(rid)): [plan_to_dict(p) for p in ps] for rid, ps in plans.items()}}
    path = Path(path)
    path.write_text(json.dumps(body))
    return path


def load_plans(path) -> dict:
    """``{residue id: [Plan, ...]}`` from a file :func:`save_plans` wrote."""
    body = json.loads(Path(path).read_text())
    if not isinstance(body, dict) or body.get("format") != FORMAT:
        raise ValueError(f"{path} is not a plans file (format {FORMAT!r}); got format "
                         f"{body.get('format') if isinstance(body, dict) else type(body).__name__!r}")
    return {int(rid): [plan_from_dict(d) for d in ps] for rid, ps in body["residues"].items()}
