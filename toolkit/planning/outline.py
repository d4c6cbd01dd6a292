"""Reading a residue's outline on the guidance plane, and smoothing it (thesis section 3.2.2).

Two promises, both tested:

* **Ordered contours are used as drawn.** A valid simple polygon in the order given is that
  polygon, however unevenly its vertices are spaced (long straight edges next to dense arcs or
  spikes). A contour whose order is only spoiled by noise (a few small self-crossings) is
  repaired, keeping every piece it encloses.
* **Unordered points get a closing with a stated guarantee** (:func:`read_outline`): the region
  contains every point, and it contains the region enclosed by any closed curve through the
  points whose consecutive points are at most ``2 b`` apart, where ``b`` is the longest edge of
  the points' Euclidean minimum spanning tree (the smallest gap that joins them all).

Smoothing (:func:`smooth_outline`) is a morphological closing, united with the region it
smooths: it only ever adds area.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.spatial import Delaunay, QhullError
from shapely.geometry import Polygon

from .._validate import as_points
from .offset import offset
from .targets import parts

__all__ = ["is_ordered_contour", "outline_region", "read_outline", "smooth_outline", "spanning_gap"]

# An ordered contour's closed polyline is a short tour of its points: at most about the length of
# their minimum spanning tree (a curve sample's MST is the curve less one gap), and never more
# than twice it. A shuffled cloud's tour is many times longer.
_ORDERED_TOUR_RATIO = 1.5
_RASTER_MAX_PX = 1600  # the unordered raster's longer side, at most


def _ol_mst_lengths(points: np.ndarray) -> np.ndarray:
    """Edge lengths of the Euclidean minimum spanning tree (on the Delaunay graph, which contains it)."""
    n = len(points)
    if n < 2:
        return np.zeros(0)
    try:
        tri = Delaunay(points)
        s = tri.simplices
        edges = np.vstack([s[:, [0, 1]], s[:, [1, 2]], s[:, [0, 2]]])
    except (QhullError, ValueError):  # collinear or too few points: the chain in sorted order
        order = np.lexsort(points.T[::-1])
        edges = np.column_stack([order[:-1], order[1:]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    w = np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1)
    w = np.maximum(w, 1e-12)  # a zero weight would vanish from the sparse graph
    graph = coo_matrix((w, (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()
    return minimum_spanning_tree(graph).data


def spanning_gap(points) -> float:
    """The longest edge of the points' Euclidean minimum spanning tree [mm] (the bottleneck gap).

    Discs of half this radius around the points form one connected set; no smaller ones do.

    Examples
    --------
    >>> spanning_gap([[0, 0], [1, 0], [3, 0]])
    2.0
    """
    pts = np.unique(np.asarray(points, float), axis=0)
    lengths = _ol_mst_lengths(pts)
    return float(lengths.max()) if len(lengths) else 0.0


def is_ordered_contour(points) -> bool:
    """Whether the points, in the order given, trace the residue's outline.

    True for a valid simple polygon (whatever its vertex spacing), and for a closed polyline
    whose self-crossings are only noise: its length is at most 1.5 times that of the points'
    minimum spanning tree. A shuffled cloud's polyline is many times longer.

    Examples
    --------
    >>> square = [[0, 0], [4, 0], [4, 4], [0, 4]]
    >>> is_ordered_contour(square), is_ordered_contour([[0, 0], [4, 4], [4, 0], [0, 4]])
    (True, False)
    """
    pts = np.asarray(points, float)
    if len(pts) < 3:
        return False
    poly = Polygon(pts)
    if poly.is_valid and poly.area > 0:
        return True
    tour = float(np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1).sum())
    mst = float(_ol_mst_lengths(np.unique(pts, axis=0)).sum())
    return mst > 0 and tour <= _ORDERED_TOUR_RATIO * mst


def _ol_polygon(points: np.ndarray):
    """An ordered contour as a region: the polygon, or every piece a self-crossing ring encloses."""
    poly = Polygon(points)
    if not poly.is_valid:
        poly = shapely.make_valid(poly)
    pieces = [Polygon(p.exterior) for p in parts(poly) if p.area > 0]  # holes are treated as tumor too
    return shapely.union_all(pieces) if pieces else Polygon()


def _ol_disc(radius_px: float) -> np.ndarray:
    k = int(math.ceil(radius_px))
    y, x = np.mgrid[-k:k + 1, -k:k + 1]
    return (x * x + y * y <= radius_px * radius_px).astype(np.uint8)


def _ol_closing_of_points(points: np.ndarray, gap: float):
    """Unordered points: fill(points + B(gap)) - B(gap / 2) on a raster, then polygonised.

    The raster errs outward: the dilation reaches at least ``gap``, the erosion at most
    ``gap / 2``, and the polygon is the union of the kept pixels' squares, each containing its point.
    """
    lo, hi = points.min(axis=0), points.max(axis=0)
    grow = gap
    px = max(gap / 10.0, float(np.max(hi - lo) + 2 * grow) / _RASTER_MAX_PX, 1e-4)
    pad = grow + 3 * px
    origin = lo - pad
    w, h = (np.ceil((hi - lo + 2 * pad) / px).astype(int) + 1).tolist()
    mask = np.zeros((h, w), np.uint8)
    ij = np.floor((points - origin) / px).astype(int)
    mask[ij[:, 1], ij[:, 0]] = 1
    # a location within 2 gap of a point is within 2 gap + px/sqrt(2) of the centre of the point's pixel
    dilated = cv2.dilate(mask, _ol_disc(grow / px + 0.71 + 0.5))
    filled = np.zeros_like(dilated)
    contours, _ = cv2.findContours(dilated, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(filled, contours, -1, 1, thickness=-1)
    erode_px = max(0.0, 0.5 * gap / px - 0.71 - 0.5)
    region = cv2.erode(filled, _ol_disc(erode_px), borderValue=0) if erode_px >= 1 else filled
    region |= mask  # every point's pixel is kept (the closing is extensive; this makes it exact)
    contours, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    pieces = []
    for c in contours:
        c = c[:, 0, :].astype(float)
        centres = origin + (c + 0.5) * px
        if len(centres) >= 3:
            piece = Polygon(centres).buffer(0.5 * px, join_style="mitre")
        else:  # a single pixel or a one-pixel line: its squares
            piece = shapely.union_all([shapely.box(*(q - 0.5 * px), *(q + 0.5 * px)) for q in centres])
        pieces.extend(parts(piece))
    return shapely.union_all([Polygon(p.exterior) for p in pieces])


def read_outline(points, *, ordered=None):
    """The residue's region on the guidance plane, read from its contour points, before smoothing.

    Parameters
    ----------
    points : (N, 2) array_like
        Contour points on the guidance plane [mm].
    ordered : bool or None
        ``True``: the points trace the outline in order (a self-crossing ring is repaired,
        keeping every piece it encloses). ``False``: an unordered cloud (boundary or interior
        samples). ``None`` (default): decided by :func:`is_ordered_contour`.

    Returns
    -------
    shapely Polygon or MultiPolygon

    Raises
    ------
    ValueError
        When the points do not enclose an area.

    Notes
    -----
    Unordered points are closed on a fine raster (pixels of ``b / 10``): dilated by ``b``,
    filled, and eroded by ``b / 2``, with ``b`` the longest edge of their minimum spanning tree
    (:func:`spanning_gap`); ``b`` is also the smallest dilation that joins all points into one
    region. Because the erosion is smaller than the dilation, the result contains every point.
    Every location of a closed curve through the points with consecutive points at most ``b``
    apart lies within ``b / 2`` of a point, so the dilation covers the curve grown by ``b / 2``
    and the fill covers the region the curve encloses grown by ``b / 2``; eroding that by
    ``b / 2`` leaves at least the enclosed region. The price of not knowing the order is an
    outline up to about ``b / 2`` wider.

    Examples
    --------
    >>> square = [[0, 0], [4, 0], [4, 4], [0, 4]]
    >>> read_outline(square).area
    16.0
    """
    pts = as_points(points, "points", dim=2, min_points=3)
    if ordered is None:
        ordered = is_ordered_contour(pts)
    elif not isinstance(ordered, (bool, np.bool_)):
        raise TypeError(f"ordered must be True, False or None, got {type(ordered).__name__}")
    if ordered:
        region = _ol_polygon(pts)
    else:
        region = _ol_closing_of_points(np.unique(pts, axis=0), spanning_gap(pts))
    if region.is_empty or region.area <= 1e-9:
        how = "as an ordered contour" if ordered else "as unordered points"
        raise ValueError(f"contour must enclose a non-zero area on its guidance plane, read {how}; "
                         f"got {len(pts)} points spanning {np.ptp(pts, axis=0).round(4).tolist()} mm")
    return region


def smooth_outline(region, smoothing_mm: float):
    """A morphological closing of the region by ``smoothing_mm`` (Clipper offsets), united with it.

    Dilating, filling what the dilated outline encloses, and eroding never cuts tumor away; the
    union with the input makes that exact despite the offsets' flattened arcs. It removes the
    perimeter inflation of raw pixel outlines, so circularity means something.

    Examples
    --------
    >>> notch = [[0, 0], [4, 0], [4, 4], [2.1, 4], [2.1, 1], [1.9, 1], [1.9, 4], [0, 4]]
    >>> round(read_outline(notch).area, 2), round(smooth_outline(read_outline(notch), 0.5).area, 2)
    (15.4, 16.0)
    """
    if smoothing_mm <= 0:
        return region
    # the dilation may start from an outline simplified by 4 % of the radius: the union with the
    # region below keeps every bit of it, and dense noisy outlines dilate several times faster
    coarse = shapely.simplify(region, 0.04 * smoothing_mm, preserve_topology=False)
    grown = shapely.union_all([Polygon(p.exterior) for p in offset(coarse if not coarse.is_empty else region,
                                                                   smoothing_mm)])
    closed = offset(grown, -smoothing_mm) if not grown.is_empty else []
    out = shapely.union_all([*[p.simplify(0.002) for p in closed], region])
    if out.geom_type != "Polygon":
        # pieces of a repaired ring that only touch the rest at a point (a noise loop the closing's
        # flattened arcs missed by a few um) join it: growing by 1 nm only adds area
        out = shapely.union_all([Polygon(p.exterior) for p in parts(out.buffer(1e-6, quad_segs=2))])
    return out


def outline_region(points, smoothing_mm: float, *, ordered=None):
    """:func:`read_outline` then :func:`smooth_outline`: the smoothed outline the patterns cover.

    Examples
    --------
    >>> outline_region([[0, 0], [4, 0], [4, 4], [0, 4]], 0.5).area
    16.0
    """
    return smooth_outline(read_outline(points, ordered=ordered), smoothing_mm)
