"""Tool-down segments: their array form, a polygon's ring as a closed path, and the test that a
tool-down move stays inside the tumor."""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import LineString, Point

__all__ = ["as_segment", "link_checker", "links_inside", "ring_path"]


def as_segment(points) -> np.ndarray:
    """A tool-down segment as a float (K, 2) array, consecutive duplicates removed."""
    seg = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(seg) > 1:
        keep = np.r_[True, np.any(np.abs(np.diff(seg, axis=0)) > 1e-12, axis=1)]
        seg = seg[keep]
    return seg


_LINK_CACHE: dict = {}


def _grown(region, tolerance: float):
    """``region`` grown by ``tolerance``, prepared; kept for the last few regions asked about
    (the patterns of one residue ask about the same one)."""
    key = (id(region), float(tolerance))
    hit = _LINK_CACHE.get(key)
    if hit is not None and hit[0] is region:
        return hit[1]
    grown = region.buffer(tolerance, quad_segs=4)
    shapely.prepare(grown)
    if len(_LINK_CACHE) >= 16:
        _LINK_CACHE.clear()
    _LINK_CACHE[key] = (region, grown)  # the region is held, so its id is not reused meanwhile
    return grown


def link_checker(region, tolerance: float):
    """A predicate ``inside(a, b)``: does the straight tool-down move a -> b stay inside ``region``?

    ``tolerance`` [mm] forgives moves that graze the boundary (e.g. between two boundary points).
    """
    grown = _grown(region, tolerance)

    def inside(a, b) -> bool:
        if abs(a[0] - b[0]) <= 1e-8 and abs(a[1] - b[1]) <= 1e-8:
            return bool(grown.covers(Point(a)))
        return bool(grown.covers(LineString([a, b])))

    return inside


def links_inside(region, tolerance: float, starts, ends) -> np.ndarray:
    """``link_checker(region, tolerance)`` for many moves at once: (K,) bool for (K, 2) ``starts``
    and ``ends``."""
    a, b = np.asarray(starts, float).reshape(-1, 2), np.asarray(ends, float).reshape(-1, 2)
    if len(a) == 0:
        return np.zeros(0, bool)
    grown = _grown(region, tolerance)
    moves = shapely.linestrings(np.stack([a, b], axis=1))  # a zero-length move is covered iff its point is
    same = np.all(np.abs(a - b) <= 1e-8, axis=1)
    out = np.empty(len(a), bool)
    out[~same] = shapely.covers(grown, moves[~same])
    out[same] = shapely.covers(grown, shapely.points(a[same]))
    return out


def ring_path(polygon, start=None) -> np.ndarray:
    """A polygon's exterior as a closed (K + 1, 2) path from the vertex nearest ``start`` (or its first).

    Examples
    --------
    >>> from shapely.geometry import Polygon
    >>> ring_path(Polygon([[0, 0], [2, 0], [2, 1]]), start=(2.1, 1.2)).tolist()
    [[2.0, 1.0], [0.0, 0.0], [2.0, 0.0], [2.0, 1.0]]
    """
    ring = np.asarray(polygon.exterior.coords)[:-1]
    first = 0 if start is None else int(np.argmin(np.sum((ring - np.asarray(start, float)) ** 2, axis=1)))
    ring = np.roll(ring, -first, axis=0)
    return np.vstack([ring, ring[:1]])
