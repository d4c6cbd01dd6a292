"""Residue outlines: the shapes of tumor residues, as counter-clockwise ``(N, 2)`` polygons in mm.

The phantom paints these on the cavity wall; the planner's tests and benchmarks use them as
inputs. Every generator returns a simple, counter-clockwise polygon centred near the origin,
without a repeated last vertex, with no edge longer than ``max_edge_mm`` (sharp corners kept).

Shapes (thesis sections 3.2.5 and 6.1.1): the round dot of the bench (Ø6.35 mm), ellipses,
serrated blobs, stars, blobs with tendrils narrower than the 3 mm tool, small spots below the
tool's treatment area, and U shapes whose centroid lies outside the shape.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import Polygon

from ._validate import as_finite_float, as_positive_float, as_points
from .geometry import orient_ccw

__all__ = [
    "SHAPES",
    "dot",
    "ellipse",
    "star",
    "serrated_blob",
    "blob",
    "tendril_blob",
    "u_shape",
    "spot",
    "densify",
    "make_shape",
]

DEFAULT_MAX_EDGE_MM = 0.1


def densify(polygon, max_edge_mm: float = DEFAULT_MAX_EDGE_MM) -> np.ndarray:
    """Insert vertices so no edge is longer than ``max_edge_mm``; original vertices are kept.

    Examples
    --------
    >>> densify([[0, 0], [1, 0], [1, 1], [0, 1]], 0.5).shape
    (8, 2)
    """
    poly = as_points(polygon, "polygon", dim=2, min_points=3)
    step = as_positive_float(max_edge_mm, "max_edge_mm")
    ring = shapely.segmentize(shapely.LinearRing(poly), step)
    return orient_ccw(np.asarray(ring.coords)[:-1])


def _finish(xy: np.ndarray, max_edge_mm: float) -> np.ndarray:
    """Orient, validate as simple, and densify a generated outline."""
    poly = Polygon(xy)
    if not poly.is_valid:
        poly = shapely.make_valid(poly)
        if poly.geom_type != "Polygon":
            poly = max(getattr(poly, "geoms", [poly]), key=lambda g: g.area)
    return densify(np.asarray(poly.exterior.coords)[:-1], max_edge_mm)


def _polar(radius: np.ndarray, theta: np.ndarray) -> np.ndarray:
    return np.column_stack([radius * np.cos(theta), radius * np.sin(theta)])


def _rotate(xy: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return xy @ np.array([[c, s], [-s, c]])


def dot(diameter_mm: float = 6.35, *, n: int = 256, max_edge_mm: float = DEFAULT_MAX_EDGE_MM) -> np.ndarray:
    """A round dot, as on the thesis bench (Ø6.35 mm), as a regular ``n``-gon.

    Examples
    --------
    >>> from toolkit.geometry import polygon_area
    >>> round(polygon_area(dot(2.0, n=2000)), 4)  # pi
    3.1416
    """
    d = as_positive_float(diameter_mm, "diameter_mm")
    theta = np.linspace(0.0, 2 * np.pi, int(n), endpoint=False)
    return _finish(_polar(np.full_like(theta, d / 2), theta), max_edge_mm)


def spot(diameter_mm: float = 2.0, **kwargs) -> np.ndarray:
    """A small round spot, below the tool's treatment area (Ø3 mm, 7.07 mm^2) by default."""
    return dot(diameter_mm, **kwargs)


def ellipse(a_mm: float = 4.0, b_mm: float = 2.0, *, angle: float = 0.0, n: int = 256,
            max_edge_mm: float = DEFAULT_MAX_EDGE_MM) -> np.ndarray:
    """An ellipse with semi-axes ``a_mm`` (along x before rotation) and ``b_mm``, rotated by ``angle`` [rad]."""
    a = as_positive_float(a_mm, "a_mm")
    b = as_positive_float(b_mm, "b_mm")
    theta = np.linspace(0.0, 2 * np.pi, int(n), endpoint=False)
    xy = np.column_stack([a * np.cos(theta), b * np.sin(theta)])
    return _finish(_rotate(xy, as_finite_float(angle, "angle")), max_edge_mm)


def star(n_points: int = 5, r_outer_mm: float = 4.0, r_inner_mm: float = 2.0, *, angle: float = 0.0,
         max_edge_mm: float = DEFAULT_MAX_EDGE_MM) -> np.ndarray:
    """A star with ``n_points`` sharp tips (convex corners sharper than 60 degrees for thin stars)."""
    if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)) or n_points < 3:
        raise ValueError(f"n_points must be an int >= 3, got {n_points!r}")
    ro = as_positive_float(r_outer_mm, "r_outer_mm")
    ri = as_positive_float(r_inner_mm, "r_inner_mm")
    if ri >= ro:
        raise ValueError(f"r_inner_mm must be < r_outer_mm, got {ri} >= {ro}")
    theta = np.arange(2 * n_points) * np.pi / n_points + as_finite_float(angle, "angle")
    radius = np.where(np.arange(2 * n_points) % 2 == 0, ro, ri)
    return _finish(_polar(radius, theta), max_edge_mm)


def blob(radius_mm: float = 3.0, *, irregularity: float = 0.25, seed: int = 0, n: int = 256,
         max_edge_mm: float = DEFAULT_MAX_EDGE_MM) -> np.ndarray:
    """A smooth irregular blob: radius modulated by random low harmonics (k = 2..5)."""
    r0 = as_positive_float(radius_mm, "radius_mm")
    irr = as_finite_float(irregularity, "irregularity")
    if not 0 <= irr < 0.6:
        raise ValueError(f"irregularity must be in [0, 0.6), got {irr}")
    rng = np.random.default_rng(seed)
    theta = np.linspace(0.0, 2 * np.pi, int(n), endpoint=False)
    radius = np.ones_like(theta)
    for k in range(2, 6):
        radius += irr / k * rng.uniform(0.5, 1.0) * np.cos(k * theta + rng.uniform(0, 2 * np.pi))
    return _finish(_polar(r0 * radius, theta), max_edge_mm)


def serrated_blob(radius_mm: float = 3.0, *, teeth: int = 14, depth: float = 0.2, irregularity: float = 0.15,
                  seed: int = 0, max_edge_mm: float = DEFAULT_MAX_EDGE_MM) -> np.ndarray:
    """A blob with a serrated (saw-tooth) edge, as most residues have (thesis section 3.2.2)."""
    r0 = as_positive_float(radius_mm, "radius_mm")
    d = as_finite_float(depth, "depth")
    if not 0 < d < 0.6:
        raise ValueError(f"depth must be in (0, 0.6), got {d}")
    if isinstance(teeth, bool) or not isinstance(teeth, (int, np.integer)) or teeth < 3:
        raise ValueError(f"teeth must be an int >= 3, got {teeth!r}")
    rng = np.random.default_rng(seed)
    base = blob(1.0, irregularity=irregularity, seed=int(rng.integers(2**31)), n=teeth * 16, max_edge_mm=10.0)
    theta = np.arctan2(base[:, 1], base[:, 0])
    order = np.argsort(theta)
    theta, rad = theta[order], np.linalg.norm(base[order], axis=1)
    jitter = rng.uniform(0.6, 1.0, size=teeth)
    phase = (theta + np.pi) / (2 * np.pi) * teeth
    tooth = np.floor(phase).astype(int) % teeth
    saw = 1.0 - np.abs(2.0 * (phase % 1.0) - 1.0)  # triangle wave 0..1..0 per tooth
    radius = r0 * rad * (1.0 - d + d * saw * jitter[tooth])
    return _finish(_polar(radius, theta), max_edge_mm)


def tendril_blob(radius_mm: float = 2.5, *, n_tendrils: int = 3, tendril_length_mm: float = 3.5,
                 tendril_width_mm: float = 1.2, irregularity: float = 0.2, seed: int = 0,
                 max_edge_mm: float = DEFAULT_MAX_EDGE_MM) -> np.ndarray:
    """A blob with curved, tapering tendrils narrower than the tool.

    Each tendril leaves the core along a random direction, bends smoothly, and tapers from
    ``tendril_width_mm`` at the core to half of it at its rounded tip.
    """
    r0 = as_positive_float(radius_mm, "radius_mm")
    length = as_positive_float(tendril_length_mm, "tendril_length_mm")
    width = as_positive_float(tendril_width_mm, "tendril_width_mm")
    if isinstance(n_tendrils, bool) or not isinstance(n_tendrils, (int, np.integer)) or n_tendrils < 1:
        raise ValueError(f"n_tendrils must be an int >= 1, got {n_tendrils!r}")
    rng = np.random.default_rng(seed)
    core = Polygon(blob(r0, irregularity=irregularity, seed=int(rng.integers(2**31)), max_edge_mm=0.2))
    parts = [core]
    base_angles = rng.uniform(0, 2 * np.pi) + np.arange(n_tendrils) * 2 * np.pi / n_tendrils
    for angle in base_angles + rng.uniform(-0.4, 0.4, size=n_tendrils):
        s = np.linspace(0.0, 1.0, 40)
        bend = rng.uniform(-0.8, 0.8)
        heading = angle + bend * s**1.5
        step = (0.6 * r0 + length) / (len(s) - 1)
        centre = np.cumsum(np.column_stack([np.cos(heading), np.sin(heading)]) * step, axis=0)
        centre -= centre[0]
        centre += 0.2 * r0 * np.array([np.cos(angle), np.sin(angle)])
        widths = width * (1.0 - 0.5 * s)
        # union of discs along the centre line: an exact tapering swept shape with a round tip
        discs = [shapely.Point(p).buffer(w / 2, quad_segs=12) for p, w in zip(centre, widths)]
        hull_pieces = [shapely.union(a, b).convex_hull for a, b in zip(discs[:-1], discs[1:])]
        parts.append(shapely.union_all(hull_pieces))
    shape = shapely.union_all(parts)
    if shape.geom_type != "Polygon":
        shape = max(shape.geoms, key=lambda g: g.area)
    shape = shape.simplify(0.01)
    return _finish(np.asarray(shape.exterior.coords)[:-1], max_edge_mm)


def u_shape(width_mm: float = 8.0, height_mm: float = 7.0, thickness_mm: float = 2.0, *,
            max_edge_mm: float = DEFAULT_MAX_EDGE_MM) -> np.ndarray:
    """A U shape whose centroid lies outside the shape (a hard case for centroid spots).

    Examples
    --------
    >>> from toolkit.geometry import polygon_area
    >>> polygon_area(u_shape(6, 5, 2))  # 6*5 - 2*3
    24.0
    """
    w = as_positive_float(width_mm, "width_mm")
    h = as_positive_float(height_mm, "height_mm")
    t = as_positive_float(thickness_mm, "thickness_mm")
    if 2 * t >= w or t >= h:
        raise ValueError(f"thickness_mm must be < width_mm / 2 and < height_mm, got {t}")
    x0, y0 = -w / 2, -h / 2
    xy = np.array([
        [x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0 + w - t, y0 + h],
        [x0 + w - t, y0 + t], [x0 + t, y0 + t], [x0 + t, y0 + h], [x0, y0 + h],
    ])
    return _finish(xy, max_edge_mm)


SHAPES = {
    "dot": dot,
    "spot": spot,
    "ellipse": ellipse,
    "star": star,
    "blob": blob,
    "serrated_blob": serrated_blob,
    "tendril_blob": tendril_blob,
    "u_shape": u_shape,
}


def make_shape(shape: str, **params) -> np.ndarray:
    """Build a shape by name from :data:`SHAPES` with its keyword parameters.

    Examples
    --------
    >>> make_shape("dot", diameter_mm=2.0).shape[1]
    2
    """
    if not isinstance(shape, str):
        raise TypeError(f"shape must be a str, got {type(shape).__name__}")
    if shape not in SHAPES:
        raise ValueError(f"shape must be one of {sorted(SHAPES)}, got {shape!r}")
    try:
        return SHAPES[shape](**params)
    except TypeError as exc:
        raise TypeError(f"bad parameters for shape {shape!r}: {exc}") from None
