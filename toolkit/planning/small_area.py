"""Small-area residues, thesis Algorithm 2: a centroid spot, or spots along the outline.

For a residue no larger than the tool's treatment area A_t, the *coverage rate* decides: when a
treatment disc at the centroid covers at least 95 % of the residue, one spot there; otherwise
spots along the outline. Either way rest passes then make the spots cover the whole residue.
Here the coverage rate is measured as a share of the residue's *area* inside the disc, which is
what the thesis' share of surface points inside the disc estimates.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import Point

from .._validate import as_finite_float
from .coverage import complete_coverage
from .segments import as_segment
from .targets import as_target, check_tool_radius, parts

__all__ = ["small_area", "centroid_coverage"]


def centroid_coverage(polygon, tool_radius) -> float:
    """Share of the polygon's area inside a treatment disc at its centroid (Algorithm 2's coverage rate).

    Examples
    --------
    >>> from toolkit.shapes import dot
    >>> round(centroid_coverage(dot(2.0), 1.5), 3)
    1.0
    """
    r = check_tool_radius(tool_radius)
    target = as_target(polygon)
    return target.intersection(Point(target.centroid.coords[0]).buffer(r, quad_segs=32)).area / target.area


def small_area(polygon, tool_radius, *, min_coverage_rate=0.95, complete=True, context=None):
    """Spot ablation of a small residue (area <= tool area).

    Parameters
    ----------
    polygon : (N, 2) array_like or shapely (Multi)Polygon
        Outline [mm] in either orientation.
    tool_radius : float
        Radius of the treatment disc [mm].
    min_coverage_rate : float
        A centroid spot is used when its disc covers at least this share of the area (0.95).
    complete : bool
        Add spots until the whole polygon is swept (default).

    context : CoverageContext, optional
        The rest passes' raster and depth map for this target, shared by the patterns of one
        residue (``plan_residue`` passes one); built here when not given.

    Returns
    -------
    list of (K, 2) ndarray
        Spots (K = 1) or short tool-down segments, in execution order.

    References
    ----------
    Thesis section 3.2.3, Algorithm 2.

    Examples
    --------
    >>> from toolkit.shapes import dot
    >>> [(s.round(6) + 0.0).tolist() for s in small_area(dot(2.5), 1.5)]
    [[[0.0, 0.0]]]
    """
    r = check_tool_radius(tool_radius)
    rate = as_finite_float(min_coverage_rate, "min_coverage_rate")
    if not 0 < rate <= 1:
        raise ValueError(f"min_coverage_rate must be in (0, 1], got {rate}")
    target = as_target(polygon)
    return _small_area_target(target, r, rate, complete, context)


def _sa_outline_spots(part, r) -> list[np.ndarray]:
    """Algorithm 2, step 4: spots along the outline, a tool radius apart, pulled inside by half a radius."""
    inner = part.buffer(-0.5 * r)
    ring = (inner if not inner.is_empty and inner.geom_type == "Polygon" else part).exterior
    n = max(1, int(np.ceil(ring.length / r)))
    pts = shapely.line_interpolate_point(ring, np.linspace(0, ring.length, n, endpoint=False))
    return [as_segment(shapely.get_coordinates(p)) for p in pts]


def _small_area_target(target, r, rate, complete, context=None):
    segments = []
    for part in parts(target):
        centre = np.asarray(part.centroid.coords[0])
        covered = part.intersection(Point(centre).buffer(r, quad_segs=32)).area / part.area
        if covered >= rate:
            segments.append(as_segment(centre))  # Algorithm 2, step 2: the centroid
        else:
            segments.extend(_sa_outline_spots(part, r))
    if complete:
        segments = complete_coverage(segments, target, r, context=context)
    return segments
