"""The ablation tool: one definition that the planner, the executor, the check and the hardware
cell's gate all read.

The thesis parametrises its planner by the tool's minimum treatment area ``A_t``, a disc of
radius ``d_offset = sqrt(A_t / pi)`` (Algorithms 2-4). The default tool is the disc of
``A_t = 7.07`` mm² (radius 1.50 mm) that every figure of this toolkit was made with.

Configure a tool once and hand it on: ``ProcedureOptions(tool=...)`` gives it to every step of
the procedure, and a plan carries the tool it was made for (``Plan.tool``), so the executor and
the cell use the plan's tool, not a default of their own.

Examples
--------
>>> tool = Tool()
>>> round(tool.radius_mm, 4), round(tool.area_mm2, 2)
(1.5002, 7.07)
>>> Tool(radius_mm=2.0).area_mm2 > tool.area_mm2
True
>>> Tool.from_area(7.07) == tool
True
>>> Tool(radius_mm=0.0)
Traceback (most recent call last):
...
ValueError: radius_mm must be > 0, got 0.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from ._validate import as_finite_float, as_positive_float

__all__ = ["Tool", "DEFAULT_TOOL", "as_tool", "tool_of"]

#: The thesis' minimum treatment area A_t of the default tool [mm²].
THESIS_AREA_MM2 = 7.07


@dataclass(frozen=True)
class Tool:
    """The ablation tool's treatment disc and the tolerances that go with it.

    Attributes
    ----------
    radius_mm : float
        Radius of the disc the tool ablates around its tip [mm]. The planner's offset between
        passes and around the outline (the thesis' ``d_offset``), the disc the executor, the
        check and the gate keep out of forbidden zones.
    zone_margin_mm : float
        Room kept between the disc and a forbidden zone, beyond the radius [mm]: the planner
        keeps every via-point ``radius_mm + zone_margin_mm`` from a zone, and the executor
        never lets an SFE correction bring the disc nearer than that.
    spot_tol_mm : float
        The move-check-correct threshold at a spot, a one-point plan [mm] (when below the
        executor's ``tol_mm``). 0.2 mm: in 100 trials at the thesis' 0.5 mm everywhere, a
        2.8 mm² spot near the rim kept 1 % at its edge, its tip accepted 0.49 mm off.
    """

    radius_mm: float = math.sqrt(THESIS_AREA_MM2 / math.pi)
    zone_margin_mm: float = 0.5
    spot_tol_mm: float = 0.2

    def __post_init__(self):
        object.__setattr__(self, "radius_mm", as_positive_float(self.radius_mm, "radius_mm"))
        margin = as_finite_float(self.zone_margin_mm, "zone_margin_mm")
        if margin < 0:
            raise ValueError(f"zone_margin_mm must be >= 0, got {margin}")
        object.__setattr__(self, "zone_margin_mm", margin)
        object.__setattr__(self, "spot_tol_mm", as_positive_float(self.spot_tol_mm, "spot_tol_mm"))

    @property
    def area_mm2(self) -> float:
        """The treatment disc's area, the thesis' ``A_t`` [mm²]: a residue up to it is small."""
        return math.pi * self.radius_mm ** 2

    @property
    def out_of_reach_mm(self) -> float:
        """How near a forbidden zone tumor is out of the disc's reach by design [mm]: the zone
        margin, and up to a quarter of a millimetre more that a tilted wall takes. The check
        does not count tumor there, and the evaluation reports it apart."""
        return self.zone_margin_mm + 0.25

    @classmethod
    def from_area(cls, area_mm2: float, **kwargs) -> "Tool":
        """The tool whose disc has the area ``area_mm2`` (the thesis' ``A_t``) [mm²]."""
        return cls(**kwargs).with_options(tool_area=area_mm2)

    def with_options(self, *, tool_area=None, zone_margin_mm=None) -> "Tool":
        """This tool with a planner's options in the thesis' notation: the disc of area
        ``tool_area`` (A_t) [mm²] and the zone margin ``zone_margin_mm`` [mm]; None keeps each."""
        tool = self
        if tool_area is not None:
            tool = replace(tool, radius_mm=math.sqrt(as_positive_float(tool_area, "tool_area") / math.pi))
        if zone_margin_mm is not None:
            tool = replace(tool, zone_margin_mm=zone_margin_mm)
        return tool


DEFAULT_TOOL = Tool()


def as_tool(tool, name: str = "tool") -> Tool:
    """``tool`` if it is a :class:`Tool`, the default tool for None; a ``TypeError`` otherwise."""
    if tool is None:
        return DEFAULT_TOOL
    if not isinstance(tool, Tool):
        raise TypeError(f"{name} must be a toolkit.tool.Tool, got {type(tool).__name__}")
    return tool


def tool_of(plan, tool=None) -> Tool:
    """The tool ``plan`` is executed with: the one it was made for (``plan.tool``; a plan-like
    object that gives only ``tool_radius`` has a tool of that radius), else ``tool``, else the
    default tool. A ``tool`` that is not the plan's own is refused: the plan's passes and its
    distance from the zones were made for its own disc."""
    own = getattr(plan, "tool", None)
    radius = getattr(plan, "tool_radius", None)
    if own is None and isinstance(radius, (int, float)) and math.isfinite(radius):
        own = Tool(radius_mm=float(radius))
    if tool is None:
        return DEFAULT_TOOL if own is None else as_tool(own, "plan.tool")
    tool = as_tool(tool)
    if own is not None and own != tool:
        raise ValueError(f"tool must be the plan's own (plan.tool = {own}), got {tool}: plan again with the tool")
    return tool
