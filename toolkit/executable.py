"""What an executor reads of a plan: the :class:`ExecutablePlan` protocol, and its one adapter.

:func:`toolkit.control.execute_plan`, :func:`toolkit.control.execute_open_loop`, the hardware
cell (:func:`toolkit.cell.send_plan`) and the approval's digest (:mod:`toolkit.robot.approval`)
read the same few attributes of a plan. A :class:`toolkit.planning.Plan` has them all. A
plan-like object of a test or a fuzzer may give fewer: :func:`executable` fills in what it lacks,
here and nowhere else, so that the executors read attributes and never guess a default.

Examples
--------
>>> from types import SimpleNamespace
>>> p = executable(SimpleNamespace(segments=[[[0.0, 0.0, -6.0], [1.0, 0.0, -6.0]]]))
>>> p.pattern, p.plane, p.outline, p.forbidden_zones, p.clearance_mm, round(p.tool.radius_mm, 2)
('', None, None, (), [], 1.5)
>>> isinstance(p, ExecutablePlan)
True
>>> executable(SimpleNamespace(segments=[]))
Traceback (most recent call last):
...
ValueError: plan must have at least one tool-down segment (plan.segments)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from .tool import Tool, tool_of
from .zones import as_zones

__all__ = ["ExecutablePlan", "executable"]


@runtime_checkable
class ExecutablePlan(Protocol):
    """What the executors, the cell and an approval read of a plan.

    Attributes
    ----------
    pattern : str
        The plan's pattern ("zigzag", ...), shown and covered by the approval.
    segments : sequence of (K, 3) array_like
        Tool-down segments on the wall [mm], in execution order; the tool retracts between them.
    plane : Plane or None
        The guidance plane: the tool is lifted and retracted along its normal, and the SFE
        correction and following the tissue work on it. None: along world z, no correction
        inside an outline.
    outline : (N, 2) array_like or None
        The residue's outline on the guidance plane: how far each via-point lies inside it, and
        what following the tissue registers the tumor's edge against.
    tool : Tool
        The tool the plan was made for (:class:`toolkit.tool.Tool`).
    forbidden_zones : tuple of ForbiddenZone
        The zones the plan keeps out of.
    clearance_mm : list of (K,) array_like
        Per segment, the extra height of each via-point where the wall model is uncertain
        (empty: none).
    """

    pattern: str
    segments: list
    plane: object
    outline: object
    tool: Tool
    forbidden_zones: tuple
    clearance_mm: list


@dataclass(frozen=True, eq=False)
class _PlanView:
    """A plan-like object with the attributes it lacked filled in (see :func:`executable`)."""

    pattern: str
    segments: list
    plane: object = None
    outline: object = None
    tool: Tool = field(default_factory=Tool)
    forbidden_zones: tuple = ()
    clearance_mm: list = field(default_factory=list)

    @property
    def tool_radius(self) -> float:
        return self.tool.radius_mm


def executable(plan, tool=None) -> ExecutablePlan:
    """``plan`` as the executors read it: itself when it has every attribute of
    :class:`ExecutablePlan`, else a view of it with what it lacks filled in: no pattern, plane,
    outline or zones, no clearance, and the tool from ``tool``, its ``tool_radius`` or the
    default tool (:func:`toolkit.tool.tool_of`, which also refuses a ``tool`` that is not the
    plan's own).

    Raises
    ------
    ValueError
        For a plan without a tool-down segment.
    """
    segments = getattr(plan, "segments", None)
    if segments is None or not len(segments):
        raise ValueError("plan must have at least one tool-down segment (plan.segments)")
    resolved = tool_of(plan, tool)
    if isinstance(plan, ExecutablePlan) and plan.tool is resolved:
        return plan
    return _PlanView(str(getattr(plan, "pattern", "") or ""), list(segments), getattr(plan, "plane", None),
                     getattr(plan, "outline", None), resolved, as_zones(getattr(plan, "forbidden_zones", ()) or ()),
                     list(getattr(plan, "clearance_mm", None) or ()))
