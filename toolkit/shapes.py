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

from ._validate import as_finite_float, as_int, as_points, as_positive_float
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
    "random_outline",
    "RANDOM_KINDS",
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
    n_points = as_int(n_points, "n_points", min=3)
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
    teeth = as_int(teeth, "teeth", min=3)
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
    n_tendrils = as_int(n_tendrils, "n_tendrils", min=1)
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


# ------------------------------------------------------------------ random outlines (fuzzing)

RANDOM_KINDS = ("spiky_star", "necked_blobs", "noisy_walk", "sliver", "spot", "u_shape", "c_shape", "large")


def _rnd_uneven(ring: np.ndarray, rng) -> np.ndarray:
    """Uneven vertex spacing: long straight edges next to dense runs, as real outlines have."""
    closed = shapely.LinearRing(ring)
    length = closed.length
    n_runs = int(rng.integers(1, 5))
    stations = [np.sort(rng.uniform(0, length, int(rng.integers(3, 12))))]
    for _ in range(n_runs):  # dense arcs: many vertices in a short stretch
        a = rng.uniform(0, length)
        stations.append(np.linspace(a, a + rng.uniform(0.05, 0.3) * length, int(rng.integers(20, 200))) % length)
    s = np.unique(np.concatenate(stations))
    return shapely.get_coordinates(shapely.line_interpolate_point(closed, s))


def _rnd_spiky_star(rng, size):
    n = int(rng.integers(6, 40))
    theta = np.sort(rng.uniform(0, 2 * np.pi, n))  # uneven angular spacing
    radius = rng.uniform(0.25, 1.0, n) * size / 2
    spikes = rng.random(n) < 0.3
    radius[spikes] = size / 2 * rng.uniform(0.9, 1.0, spikes.sum())
    radius[~spikes] *= rng.uniform(0.3, 0.7)
    xy = _polar(radius, theta)
    if rng.random() < 0.5:  # dense arcs between some spikes
        xy = _rnd_uneven(xy, rng)
    return xy


def _rnd_necked_blobs(rng, size):
    k = int(rng.integers(2, 4))
    r = size / 2 * rng.uniform(0.2, 0.35, k)
    centres = [np.zeros(2)]
    for i in range(1, k):
        ang = rng.uniform(0, 2 * np.pi)
        centres.append(centres[-1] + (r[i - 1] + r[i] + rng.uniform(0.3, 2.0)) * np.array([np.cos(ang), np.sin(ang)]))
    parts = [Polygon(blob(float(r[i]), irregularity=0.2, seed=int(rng.integers(2**31)), n=64, max_edge_mm=50.0)
                     + centres[i]) for i in range(k)]
    for a, b in zip(centres[:-1], centres[1:]):  # thin necks, from 0.2 mm wide
        parts.append(shapely.LineString([a, b]).buffer(rng.uniform(0.1, 0.6), quad_segs=2))
    shape = shapely.union_all(parts).simplify(rng.uniform(0.005, 0.05))
    if shape.geom_type != "Polygon":
        shape = max(shape.geoms, key=lambda g: g.area)
    xy = np.asarray(shape.exterior.coords)[:-1]
    return _rnd_uneven(xy, rng) if rng.random() < 0.3 else xy


def _rnd_noisy_walk(rng, size):
    n = int(rng.integers(100, 1000))
    theta = np.linspace(0, 2 * np.pi, n, endpoint=False)
    walk = np.cumsum(rng.normal(0, 1, n))
    walk -= np.linspace(0, walk[-1], n)  # close the walk
    radius = size / 2 * (0.75 + 0.2 * (walk - walk.mean()) / max(np.ptp(walk), 1e-9))
    return _polar(radius, theta) + rng.normal(0, 0.1 * np.pi * size / n, (n, 2))


def _rnd_sliver(rng, size):
    a = size / 2
    b = rng.uniform(0.15, 0.8)
    theta = np.sort(rng.uniform(0, 2 * np.pi, int(rng.integers(8, 120))))
    bend = rng.uniform(-0.5, 0.5)
    x, y = a * np.cos(theta), b * np.sin(theta)
    return np.column_stack([x, y + bend * x**2 / max(a, 1e-9)])


def _rnd_spot(rng, size):
    d = rng.uniform(0.4, 3.0)
    return ellipse(d / 2, d / 2 * rng.uniform(0.4, 1.0), angle=rng.uniform(0, np.pi), n=int(rng.integers(5, 60)),
                   max_edge_mm=50.0)


def _rnd_u_shape(rng, size):
    w = size * rng.uniform(0.6, 1.0)
    h = size * rng.uniform(0.5, 1.0)
    t = rng.uniform(0.4, min(w / 2, h) * 0.8)
    return _rotate(u_shape(w, h, t, max_edge_mm=50.0), rng.uniform(0, 2 * np.pi))


def _rnd_c_shape(rng, size):
    r_out = size / 2
    r_in = r_out - rng.uniform(0.5, 0.7 * r_out)
    gap = rng.uniform(0.3, 2.0)
    n = int(rng.integers(8, 120))
    t = np.linspace(gap / 2, 2 * np.pi - gap / 2, n)
    xy = np.vstack([_polar(np.full(n, r_out), t), _polar(np.full(n, r_in), t[::-1])])
    return _rotate(xy, rng.uniform(0, 2 * np.pi))


def _rnd_large(rng, size):
    kind = rng.choice(["spiky_star", "necked_blobs", "noisy_walk", "u_shape", "c_shape"])
    return _RANDOM[str(kind)](rng, max(size, 14.0))


_RANDOM = {
    "spiky_star": _rnd_spiky_star,
    "necked_blobs": _rnd_necked_blobs,
    "noisy_walk": _rnd_noisy_walk,
    "sliver": _rnd_sliver,
    "spot": _rnd_spot,
    "u_shape": _rnd_u_shape,
    "c_shape": _rnd_c_shape,
    "large": _rnd_large,
}


def random_outline(kind: str, seed=None, *, size_mm: float | None = None, max_size_mm: float = 20.0) -> np.ndarray:
    """A random residue outline of one kind, as a valid simple polygon, for fuzzing the planner.

    Unlike the shapes above, the outline is *not* densified: vertex spacing is left as drawn,
    uneven on purpose (long straight edges next to dense arcs and spikes), as outlines from
    segmentation and hand tracing are.

    Parameters
    ----------
    kind : str
        One of :data:`RANDOM_KINDS`: ``"spiky_star"`` (uneven angular spacing), ``"necked_blobs"``
        (blobs joined by thin necks), ``"noisy_walk"`` (smooth noisy closed walks), ``"sliver"``,
        ``"spot"`` (below the tool's area), ``"u_shape"``, ``"c_shape"`` and ``"large"`` (one of
        the others, 14 mm and up).
    seed : int or numpy.random.Generator, optional
    size_mm : float, optional
        Overall size (diameter) [mm]; default drawn from 3 mm to ``max_size_mm``.
    max_size_mm : float
        Largest size drawn [mm] (20).

    Returns
    -------
    (N, 2) ndarray
        Counter-clockwise, simple, centred near the origin, no repeated last vertex.

    Examples
    --------
    >>> poly = random_outline("spiky_star", 3)
    >>> Polygon(poly).is_valid and poly.shape[1] == 2
    True
    """
    if not isinstance(kind, str):
        raise TypeError(f"kind must be a str, got {type(kind).__name__}")
    if kind not in _RANDOM:
        raise ValueError(f"kind must be one of {RANDOM_KINDS}, got {kind!r}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    top = as_positive_float(max_size_mm, "max_size_mm")
    for _ in range(50):
        size = as_positive_float(size_mm, "size_mm") if size_mm is not None else float(rng.uniform(3.0, top))
        xy = np.asarray(_RANDOM[kind](rng, size), float)
        poly = Polygon(xy)
        if len(xy) >= 3 and poly.is_valid and poly.area > 1e-3:
            xy = orient_ccw(xy)
            return xy - np.asarray(poly.centroid.coords[0])
    raise RuntimeError(f"could not draw a valid {kind!r} outline")  # pragma: no cover
