"""The planner's inputs: tool radius, stepover and the target region (a valid shapely (Multi)Polygon)."""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon

from .._validate import as_points, as_positive_float

__all__ = ["as_target", "check_stepover", "check_tool_radius", "parts", "polygons"]


def check_tool_radius(tool_radius) -> float:
    return as_positive_float(tool_radius, "tool_radius")


def check_stepover(stepover, tool_radius: float) -> float:
    """Distance between neighbouring passes; the thesis' d_offset = sqrt(A_t / pi) = r by default."""
    if stepover is None:
        return tool_radius
    s = as_positive_float(stepover, "stepover")
    if s > 2 * tool_radius:
        raise ValueError(f"stepover must be <= 2 * tool_radius ({2 * tool_radius:g} mm) to leave no strips, got {s:g}")
    return s


def as_target(polygon, name: str = "polygon"):
    """A valid shapely (Multi)Polygon from an ``(N, 2)`` outline in either orientation.

    Self-intersecting outlines are repaired (``make_valid``); every part of non-zero area is kept,
    since all of it is tumor. Raises ``ValueError`` for fewer than 3 distinct points or zero area.
    """
    if isinstance(polygon, (Polygon, MultiPolygon)):
        geom = polygon
    else:
        pts = as_points(polygon, name, dim=2, min_points=3)
        if len(np.unique(pts, axis=0)) < 3:
            raise ValueError(f"{name} must have at least 3 distinct points, got {len(np.unique(pts, axis=0))}")
        geom = Polygon(pts)
    if not geom.is_valid:
        geom = shapely.make_valid(geom)
    parts = [g for g in polygons(geom) if g.area > 0]
    if not parts:
        raise ValueError(f"{name} must enclose a non-zero area, got a degenerate outline")
    return parts[0] if len(parts) == 1 else MultiPolygon(parts)


def polygons(geom) -> list[Polygon]:
    """The polygons of a (Multi)Polygon or collection, in order (empty for an empty geometry)."""
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    return [g for sub in getattr(geom, "geoms", []) for g in polygons(sub)]


def parts(geom) -> list[Polygon]:
    """The polygons of a (Multi)Polygon or collection, largest first."""
    return sorted(polygons(geom), key=lambda g: -g.area)
