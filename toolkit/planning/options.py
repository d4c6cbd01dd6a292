"""The tuning knobs of :func:`~toolkit.planning.plan_residue`, in one frozen, validated object.

As the reconstruction's and the executor's options: the fields are checked when the object is
made (a wrong type is a ``TypeError``, a value out of range a ``ValueError``, each naming the
field), and ``plan_residue``'s keywords of the same names override the fields of the
``options`` it is given, so an error names the keyword either way.

Examples
--------
>>> PlannerOptions(max_plans=2).max_plans
2
>>> PlannerOptions(tool_area=12.0).planning_tool.radius_mm.__round__(3)
1.954
>>> PlannerOptions(patterns=["spiral"])
Traceback (most recent call last):
...
ValueError: patterns must be drawn from ('small_area', 'zigzag', 'contour_parallel', 'mixed'), got 'spiral'
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .._validate import as_finite_float, as_int, as_positive_float, options_with, set_checked
from ..tool import Tool, as_tool
from .targets import check_stepover

__all__ = ["PATTERNS", "PlannerOptions", "TimeModel"]

PATTERNS = ("small_area", "zigzag", "contour_parallel", "mixed")


@dataclass(frozen=True)
class TimeModel:
    """Execution-time estimate of a plan [s].

    ``est_time_s = approach_s + length_mm / speed_mm_s + n_via * via_dwell_s
    + n_retractions * retraction_s + n_spots * spot_dwell_s``

    The thesis keeps ablation slow on purpose (thorough suction, small contact forces, time for
    the surgeon to halt, section 6.2.3), stops at every via-point for vision feedback, and
    reports 136 s for a contour-parallel plan on the Ø6.35 mm dot (Table 6.1). With these
    defaults that plan (51 via-points, 15 mm) comes out at about 170 s: the same order, a
    little slower because our interpolation puts a via-point at least every millimetre.
    """

    speed_mm_s: float = 0.25  # tool-down speed
    via_dwell_s: float = 2.0  # settle and correct at each via-point
    retraction_s: float = 6.0  # lift, move to the next segment, descend
    spot_dwell_s: float = 3.0  # suction at a spot (a one-point segment)
    approach_s: float = 10.0  # reach the first via-point and leave after the last

    def estimate(self, length_mm: float, n_via: int, n_retractions: int, n_spots: int) -> float:
        return (self.approach_s + length_mm / self.speed_mm_s + n_via * self.via_dwell_s
                + n_retractions * self.retraction_s + n_spots * self.spot_dwell_s)


@dataclass(frozen=True)
class PlannerOptions:
    """How :func:`~toolkit.planning.plan_residue` plans (thesis sections 3.2.1-3.2.6).

    Attributes
    ----------
    tool : Tool or None
        The ablation tool (:class:`toolkit.tool.Tool`; None: the default, ``A_t`` = 7.07 mm^2,
        the Ø3 mm disc). Its radius is the thesis' d_offset; the plans carry it (``Plan.tool``).
    tool_area : float or None
        The thesis' minimum treatment area A_t [mm^2], instead of the tool's own: the radius is
        sqrt(A_t / pi) (:meth:`Tool.with_options`).
    zone_margin_mm : float or None
        Via-points keep the tool radius plus this from every zone: room for the robot's
        following error under vision feedback (0.17 mm RMS, 0.4 mm at worst on the bench).
        None: the tool's (``Tool.zone_margin_mm``, 0.5 mm); given, the plans' tool has it.
    max_plans : int
        At most this many plans (the thesis delivers up to 3).
    smoothing_mm : float
        Radius of the morphological closing that smooths the outline without eroding it.
    min_circularity : float
        f_circmin of the mixed pattern, in (0, 1].
    stepover : float or None
        Distance between passes [mm], at most twice the tool radius; None: the tool radius
        (the thesis' d_offset).
    patterns : tuple of str or None
        Patterns to consider, from :data:`PATTERNS`; None: by area, small-area when A <= A_t,
        otherwise zigzag, contour-parallel and mixed.
    search_radius_mm : float
        Reverse projection averages the surface points within this radius (0.5 mm).
    max_spacing_mm : float
        Via-points are at most this far apart on the surface (1 mm).
    time_model : TimeModel
    healthy_weight_s_per_mm2 : float or None
        How the plans are ranked (:func:`~toolkit.planning.rank_plans`). None: healthy tissue
        first, time as the tie-break. A number: by ``est_time_s + weight * over_cover_mm2``, the
        cost of each mm^2 of healthy tissue swept in seconds of execution.
    ordered : bool or None
        True: the contour points trace the outline in the order given (a valid polygon is used
        as that polygon, however uneven its vertex spacing). False: an unordered cloud, closed
        with the guarantee of :func:`~toolkit.planning.outline.read_outline`. None: decided by
        :func:`~toolkit.planning.outline.is_ordered_contour`.
    margin_mm : float
        The patterns cover the smoothed outline grown by this much: room for the following
        error at the residue's edge, where a tip a few tenths of a millimetre off leaves a sliver
        of tumor (0: the outline itself). The choice of pattern goes by the area before it.
        Within two tool radii and the zone margin of a forbidden zone the outline is not grown.
    """

    tool: Tool | None = None
    tool_area: float | None = None
    zone_margin_mm: float | None = None
    max_plans: int = 3
    smoothing_mm: float = 0.5
    min_circularity: float = 0.8
    stepover: float | None = None
    patterns: tuple | None = None
    search_radius_mm: float = 0.5
    max_spacing_mm: float = 1.0
    time_model: TimeModel = field(default_factory=TimeModel)
    healthy_weight_s_per_mm2: float | None = None
    ordered: bool | None = None
    margin_mm: float = 0.0

    def __post_init__(self):
        tool = self.planning_tool  # checks tool, tool_area and zone_margin_mm
        set_checked(self, "max_plans", as_int(self.max_plans, "max_plans", min=1))
        for name in ("smoothing_mm", "margin_mm"):
            value = as_finite_float(getattr(self, name), name)
            if value < 0:
                raise ValueError(f"{name} must be >= 0, got {value}")
            set_checked(self, name, value)
        fmin = as_finite_float(self.min_circularity, "min_circularity")
        if not 0 < fmin <= 1:
            raise ValueError(f"min_circularity must be in (0, 1], got {fmin}")
        set_checked(self, "min_circularity", fmin)
        check_stepover(self.stepover, tool.radius_mm)
        if self.patterns is not None:
            if isinstance(self.patterns, str):
                raise TypeError(f"patterns must be a sequence of pattern names, got str {self.patterns!r}")
            chosen = tuple(self.patterns)
            for p in chosen:
                if p not in PATTERNS:
                    raise ValueError(f"patterns must be drawn from {PATTERNS}, got {p!r}")
            set_checked(self, "patterns", chosen)
        set_checked(self, "search_radius_mm", as_positive_float(self.search_radius_mm, "search_radius_mm"))
        set_checked(self, "max_spacing_mm", as_positive_float(self.max_spacing_mm, "max_spacing_mm"))
        if self.time_model is None:
            set_checked(self, "time_model", TimeModel())
        elif not isinstance(self.time_model, TimeModel):
            raise TypeError(f"time_model must be a TimeModel, got {type(self.time_model).__name__}")
        if self.healthy_weight_s_per_mm2 is not None:
            set_checked(self, "healthy_weight_s_per_mm2",
                 as_finite_float(self.healthy_weight_s_per_mm2, "healthy_weight_s_per_mm2"))
        if self.ordered is not None:
            if not isinstance(self.ordered, (bool, np.bool_)):
                raise TypeError(f"ordered must be True, False or None, got {type(self.ordered).__name__}")
            set_checked(self, "ordered", bool(self.ordered))

    @cached_property
    def planning_tool(self) -> Tool:
        """The tool the plans are made for: ``tool`` with ``tool_area`` and ``zone_margin_mm``."""
        return as_tool(self.tool).with_options(tool_area=self.tool_area, zone_margin_mm=self.zone_margin_mm)

    @property
    def stepover_mm(self) -> float:
        """The distance between passes [mm]: ``stepover``, or the planning tool's radius."""
        return check_stepover(self.stepover, self.planning_tool.radius_mm)

    @classmethod
    def of(cls, options=None, **overrides) -> "PlannerOptions":
        """``options`` (default the defaults) with ``overrides`` of its fields; an unknown
        keyword is a ``TypeError`` that names it and the fields there are."""
        return options_with(cls, options, overrides, "plan_residue")
