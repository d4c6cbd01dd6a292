"""Coverage path planning for tumor residues (thesis chapter 3).

Four 2D patterns on the guidance plane (``small_area``, ``zigzag``, ``contour_parallel``,
``mixed``), each returning tool-down segments in execution order and each sweeping the whole
residue (rest passes fill what the pattern's discs miss); the outline reader
(``read_outline``, ``smooth_outline``: the input is never lost); and ``plan_residue``, which
takes a residue's 3D contour and surface points through the guidance plane, the outline,
planning, reverse projection and interpolation to ranked ``Plan`` objects with their metrics,
coverage judged on the input residue on the surface.
"""

from .contour_parallel import contour_parallel
from .mixed import mixed
from .outline import is_ordered_contour, outline_region, read_outline, smooth_outline
from .io import load_plans, save_plans
from .plan import PATTERNS, Plan, PlanMetrics, PlannerOptions, TimeModel, clearance_mm, plan_residue, plan_score, rank_plans
from .small_area import centroid_coverage, small_area
from .zigzag import zigzag
from ..zones import ForbiddenZone, zone_clearance

__all__ = [
    "PATTERNS",
    "ForbiddenZone",
    "Plan",
    "PlanMetrics",
    "PlannerOptions",
    "TimeModel",
    "centroid_coverage",
    "contour_parallel",
    "is_ordered_contour",
    "mixed",
    "outline_region",
    "load_plans",
    "clearance_mm",
    "plan_residue",
    "save_plans",
    "plan_score",
    "rank_plans",
    "read_outline",
    "small_area",
    "smooth_outline",
    "zigzag",
    "zone_clearance",
]
