"""Coverage path planning for tumor residues (thesis chapter 3).

Four 2D patterns on the guidance plane (``small_area``, ``zigzag``, ``contour_parallel``,
``mixed``), each returning tool-down segments in execution order and each sweeping the whole
residue (rest passes fill what the pattern's discs miss), and ``plan_residue``, which takes a
residue's 3D contour and surface points through the guidance plane, smoothing, planning,
reverse projection and interpolation to ranked ``Plan`` objects with their metrics.
"""

from .contour_parallel import contour_parallel
from .mixed import mixed
from .plan import PATTERNS, Plan, PlanMetrics, TimeModel, plan_residue
from .small_area import centroid_coverage, small_area
from .zigzag import zigzag

__all__ = [
    "PATTERNS",
    "Plan",
    "PlanMetrics",
    "TimeModel",
    "centroid_coverage",
    "contour_parallel",
    "mixed",
    "plan_residue",
    "small_area",
    "zigzag",
]
