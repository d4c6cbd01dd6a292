"""Polygons: area (Green's theorem, thesis eq. 3.3 and appendix A), perimeter, circularity
(eq. 3.2), centroid, orientation, and edges split into equal parts.

Polygons are counter-clockwise ``(N, 2)`` arrays without a repeated last vertex; the functions
accept either orientation and a repeated closing vertex, and normalise.
"""

from __future__ import annotations

import numpy as np

from .._validate import as_points

__all__ = ["circularity", "is_ccw", "orient_ccw", "polygon_area", "polygon_centroid", "polygon_perimeter",
           "signed_area", "split_edges"]


def _as_polygon(points, name: str = "points") -> np.ndarray:
    """Validated ``(N, 2)`` polygon with the repeated closing vertex (if any) dropped."""
    poly = as_points(points, name, dim=2, min_points=3)
    if poly.shape[0] > 3 and np.array_equal(poly[0], poly[-1]):
        poly = poly[:-1]
    return poly


def _green_area(poly: np.ndarray) -> float:
    """Signed area by Green's theorem, thesis eq. 3.3 / A.6: sum (x_k+1 + x_k)(y_k+1 - y_k) / 2."""
    x, y = poly[:, 0], poly[:, 1]
    # Subtracting the first vertex keeps the sum exact for polygons far from the origin.
    x = x - x[0]
    y = y - y[0]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    return float(np.sum((xn + x) * (yn - y)) / 2.0)


def signed_area(points) -> float:
    """Signed area of a polygon [mm^2]: positive when counter-clockwise.

    Parameters
    ----------
    points : (N, 2) array_like
        Polygon vertices [mm], N >= 3, without or with a repeated closing vertex.

    Returns
    -------
    float
        Area by Green's theorem (thesis eq. 3.3), positive for counter-clockwise order.

    Examples
    --------
    >>> signed_area([[0, 0], [1, 0], [1, 1], [0, 1]])
    1.0
    >>> signed_area([[0, 0], [0, 1], [1, 1], [1, 0]])
    -1.0
    """
    return _green_area(_as_polygon(points))


def polygon_area(points) -> float:
    """Area of a polygon [mm^2] by Green's theorem, positive for either orientation.

    Parameters
    ----------
    points : (N, 2) array_like
        Polygon vertices [mm], N >= 3, in either orientation.

    Returns
    -------
    float
        ``abs`` of the signed area of thesis eq. 3.3.

    Notes
    -----
    Green's theorem with L = 0, M = x turns the area integral into the line integral
    ``A = \\oint x dy``; on a straight edge from vertex k to k+1 that integral is
    ``(x_{k+1} + x_k)(y_{k+1} - y_k) / 2`` (thesis appendix A, eqs. A.1-A.6).

    References
    ----------
    Thesis section 3.2.2, eq. 3.3; appendix A.

    Examples
    --------
    >>> polygon_area([[0, 0], [0, 1], [1, 1], [1, 0]])
    1.0
    """
    return abs(signed_area(points))


def polygon_perimeter(points) -> float:
    """Perimeter of a closed polygon [mm], closing edge included.

    Examples
    --------
    >>> polygon_perimeter([[0, 0], [1, 0], [1, 1], [0, 1]])
    4.0
    """
    poly = _as_polygon(points)
    return float(np.sum(np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1)))


def circularity(points) -> float:
    """Circularity ``4 pi A / P^2`` of a polygon (thesis eq. 3.2): 1 for a circle, less otherwise.

    Parameters
    ----------
    points : (N, 2) array_like
        Polygon vertices [mm], N >= 3.

    Returns
    -------
    float
        In [0, 1] for a simple polygon.

    Notes
    -----
    Pixel noise inflates the perimeter, so compute circularity on a smoothed outline.

    Examples
    --------
    >>> round(circularity([[0, 0], [1, 0], [1, 1], [0, 1]]), 6)  # pi / 4
    0.785398
    """
    poly = _as_polygon(points)
    perimeter = float(np.sum(np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1)))
    if perimeter == 0.0:
        raise ValueError("points must span a polygon of non-zero perimeter, got coincident points")
    return 4.0 * np.pi * abs(_green_area(poly)) / perimeter**2


def polygon_centroid(points) -> np.ndarray:
    """Area centroid ``(x, y)`` of a polygon [mm].

    Raises ``ValueError`` for a polygon of zero area.

    Examples
    --------
    >>> polygon_centroid([[0, 0], [2, 0], [2, 2], [0, 2]]).tolist()
    [1.0, 1.0]
    """
    poly = _as_polygon(points)
    origin = poly[0]
    p = poly - origin
    x, y = p[:, 0], p[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    if abs(area) <= 1e-15 * max(1.0, float(np.abs(p).max()) ** 2):
        raise ValueError("points must enclose a non-zero area to have a centroid")
    cx = np.sum((x + xn) * cross) / (6.0 * area)
    cy = np.sum((y + yn) * cross) / (6.0 * area)
    return np.array([cx, cy]) + origin


def split_edges(points, pieces, *, closed: bool = False) -> np.ndarray:
    """Split edge i of a polyline into ``pieces[i]`` equal parts (vectorised).

    Parameters
    ----------
    points : (N, D) ndarray
        Vertices, in order.
    pieces : (N - 1,) or, closed, (N,) int array_like
        Parts per edge, each >= 1; edge i runs from vertex i to vertex i + 1 (closed: the last
        edge back to vertex 0).
    closed : bool
        A closed ring: the result does not repeat vertex 0 at the end.

    Returns
    -------
    (M, D) ndarray
        The original vertices with the new points between them, in order; an open polyline
        keeps its last vertex. Vertex i lands at index ``sum(pieces[:i])``.

    Examples
    --------
    >>> split_edges(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]]), [2, 1]).tolist()
    [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0]]
    """
    pts = np.asarray(points, float)
    n = np.asarray(pieces, int)
    nxt = np.roll(pts, -1, axis=0) if closed else pts[1:]
    start = pts if closed else pts[:-1]
    idx = np.repeat(np.arange(len(n)), n)
    t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    out = start[idx] + t[:, None] * (nxt[idx] - start[idx])
    return out if closed else np.vstack([out, pts[-1:]])


def is_ccw(points) -> bool:
    """True when the polygon is counter-clockwise (positive signed area)."""
    return signed_area(points) > 0


def orient_ccw(points) -> np.ndarray:
    """Return the polygon counter-clockwise, as a new float array without a closing vertex.

    Examples
    --------
    >>> orient_ccw([[0, 0], [0, 1], [1, 1], [1, 0], [0, 0]]).tolist()
    [[1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]]
    """
    poly = _as_polygon(points).copy()
    return poly[::-1].copy() if _green_area(poly) < 0 else poly
