"""``plan_residue``: ablation plans for one residue, with metrics, ranked for the surgeon.

The flow of thesis Fig. 3.2: project the contour onto the guidance plane, smooth it, plan the
2D coverage patterns, project the via-points back onto the 3D surface and interpolate them
(at most 1 mm apart), then deliver up to ``max_plans`` plans with their metrics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree
from shapely.geometry import LineString

from .._validate import as_finite_float, as_points, as_positive_float
from ..geometry import Plane
from ._common import CoverageContext, as_target, check_stepover, coverage_of, parts
from .contour_parallel import _contour_parallel_target
from .mixed import _mixed_target
from .projection import guidance_plane, interpolate_on_surface, outline_region, reproject
from .small_area import _small_area_target
from .zigzag import _zigzag_target

__all__ = ["Plan", "PlanMetrics", "TimeModel", "plan_residue", "PATTERNS"]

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
class PlanMetrics:
    """What the surgeon sees of a plan (thesis section 3.2.6), plus its coverage.

    Attributes
    ----------
    n_via : int
        Via-points over all tool-down segments.
    n_retractions : int
        Tool retractions between segments (segments - 1).
    length_mm : float
        Tool-down path length on the surface.
    est_time_s : float
        Estimated execution time (:class:`TimeModel`).
    coverage : float
        Share of the residue's area swept by the treatment disc (on the guidance plane).
    over_cover_mm2 : float
        Healthy area swept outside the residue [mm^2].
    """

    n_via: int
    n_retractions: int
    length_mm: float
    est_time_s: float
    coverage: float
    over_cover_mm2: float


@dataclass(frozen=True, eq=False)
class Plan:
    """One ablation plan for a residue.

    Attributes
    ----------
    pattern : str
        "small_area", "zigzag", "contour_parallel" or "mixed".
    segments : list of (K, 3) ndarray
        Tool-down segments on the surface [mm], in execution order; the tool retracts between them.
    metrics : PlanMetrics
    segments_2d : list of (K, 2) ndarray
        The same segments on the guidance plane, before interpolation.
    plane : Plane
        The guidance plane.
    outline : (N, 2) ndarray
        The smoothed residue outline on the guidance plane (the largest part).
    tool_radius : float
        Radius of the treatment disc [mm].
    """

    pattern: str
    segments: list
    metrics: PlanMetrics
    segments_2d: list = field(repr=False, default_factory=list)
    plane: Plane | None = field(repr=False, default=None)
    outline: np.ndarray | None = field(repr=False, default=None)
    tool_radius: float = float("nan")


def _check_int(value, name, lo):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name} must be an int >= {lo}, got {value!r}")
    return int(value)


def plan_residue(contour, surface, *, tool_area=7.07, max_plans=3, smoothing_mm=0.5, min_circularity=0.8,
                 stepover=None, patterns=None, search_radius_mm=0.5, max_spacing_mm=1.0, time_model=None,
                 healthy_weight_s_per_mm2=2.0) -> list[Plan]:
    """Plan the ablation of one residue: 1 to ``max_plans`` plans, best first.

    Parameters
    ----------
    contour : (N, 3) array_like
        Contour points P_c [mm], ordered or not, possibly noisy.
    surface : (M, 3) array_like
        Surface points P_s [mm] of the residue and around it, possibly noisy.
    tool_area : float
        Minimum treatment area A_t of the tool [mm^2]; the tool radius is sqrt(A_t / pi)
        (7.07 mm^2: the Ø3 mm suction disc).
    max_plans : int
        At most this many plans (the thesis delivers up to 3).
    smoothing_mm : float
        Radius of the morphological closing that smooths the outline without eroding it.
    min_circularity : float
        f_circmin of the mixed pattern.
    stepover : float, optional
        Distance between passes [mm]; default the tool radius (the thesis' d_offset).
    patterns : sequence of str, optional
        Patterns to consider; default by area: small-area when A <= A_t, otherwise zigzag,
        contour-parallel and mixed.
    search_radius_mm : float
        Reverse projection averages the surface points within this radius (0.5 mm).
    max_spacing_mm : float
        Via-points are at most this far apart on the surface (1 mm).
    time_model : TimeModel, optional
    healthy_weight_s_per_mm2 : float
        Ranking cost of each mm^2 of healthy tissue swept, in seconds of execution time.

    Returns
    -------
    list of Plan
        Ranked by ``est_time_s + healthy_weight * over_cover_mm2``; identical plans are merged.

    References
    ----------
    Thesis sections 3.2.1-3.2.6 (eq. 3.1, Fig. 3.2, Algorithms 2-5).
    """
    c3 = as_points(contour, "contour", dim=3, min_points=3)
    if len(np.unique(c3, axis=0)) < 3:
        raise ValueError("contour must have at least 3 distinct points")
    spread = np.linalg.svd(c3 - c3.mean(axis=0), compute_uv=False)
    if spread[1] <= 1e-9 * max(1.0, spread[0]):
        raise ValueError("contour must enclose an area: its points lie on one line")
    s3 = as_points(surface, "surface", dim=3, min_points=1)
    At = as_positive_float(tool_area, "tool_area")
    n_max = _check_int(max_plans, "max_plans", 1)
    rho = as_finite_float(smoothing_mm, "smoothing_mm")
    if rho < 0:
        raise ValueError(f"smoothing_mm must be >= 0, got {rho}")
    fmin = as_finite_float(min_circularity, "min_circularity")
    if not 0 < fmin <= 1:
        raise ValueError(f"min_circularity must be in (0, 1], got {fmin}")
    radius = as_positive_float(search_radius_mm, "search_radius_mm")
    spacing = as_positive_float(max_spacing_mm, "max_spacing_mm")
    weight = as_finite_float(healthy_weight_s_per_mm2, "healthy_weight_s_per_mm2")
    model = TimeModel() if time_model is None else time_model
    if not isinstance(model, TimeModel):
        raise TypeError(f"time_model must be a TimeModel, got {type(model).__name__}")
    r = math.sqrt(At / math.pi)
    s = check_stepover(stepover, r)

    plane = guidance_plane(c3, s3)
    c2 = plane.plane_from_world(c3)
    target = as_target(outline_region(c2, rho), "contour")
    area = target.area
    if patterns is None:
        chosen = ["small_area"] if area <= At else ["zigzag", "contour_parallel", "mixed"]
    else:
        chosen = list(patterns)
        for p in chosen:
            if p not in PATTERNS:
                raise ValueError(f"patterns must be drawn from {PATTERNS}, got {p!r}")

    # only surface points near the residue can matter to its via-points (which stay within two
    # tool radii of the outline); a smaller tree is faster to build and to search
    s2 = plane.plane_from_world(s3)
    xmin, ymin, xmax, ymax = target.bounds
    pad = 2 * r + radius + 1.0
    near = (s2[:, 0] > xmin - pad) & (s2[:, 0] < xmax + pad) & (s2[:, 1] > ymin - pad) & (s2[:, 1] < ymax + pad)
    if near.sum() >= 1:
        s2, s3 = s2[near], s3[near]
    tree = cKDTree(s2)
    depth = plane.signed_distance(s3)
    ctx = CoverageContext(target, r)

    def project(uv):
        return reproject(uv, tree, depth, plane, radius=radius)

    outline = np.asarray(parts(target)[0].exterior.coords)[:-1]
    plans, seen = [], []
    for name in chosen:
        segs2d = _pattern(name, target, r, s, fmin, ctx)
        key = [np.round(g, 9).tobytes() for g in segs2d]
        if key in seen:
            continue
        seen.append(key)
        # drop vertices within 0.01 mm of the path (Clipper's arcs are flattened to 5 um) so that
        # via-points are where the path bends, then interpolate to max_spacing on the surface
        segs2d = [_simplify(g, 0.01) for g in segs2d]
        segs3d = []
        for g in segs2d:
            _, pts = interpolate_on_surface(g, project, spacing)
            segs3d.append(pts)
        coverage, over = coverage_of(segs2d, target, r)
        length = float(sum(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) for p in segs3d))
        n_via = int(sum(len(p) for p in segs3d))
        n_ret = max(0, len(segs3d) - 1)
        n_spots = sum(1 for p in segs3d if len(p) == 1)
        metrics = PlanMetrics(n_via, n_ret, length, model.estimate(length, n_via, n_ret, n_spots), coverage, over)
        plans.append(Plan(name, segs3d, metrics, segs2d, plane, outline, r))
    plans.sort(key=lambda p: p.metrics.est_time_s + weight * p.metrics.over_cover_mm2)
    return plans[:n_max]


def _simplify(seg: np.ndarray, tolerance: float) -> np.ndarray:
    if len(seg) < 3:
        return seg
    closed = np.allclose(seg[0], seg[-1])
    line = LineString(seg).simplify(tolerance, preserve_topology=False)
    out = np.asarray(line.coords)
    if closed and not np.allclose(out[0], out[-1]):
        out = np.vstack([out, out[:1]])
    return out


def _pattern(name, target, r, s, fmin, ctx):
    if name == "small_area":
        return _small_area_target(target, r, 0.95, True, ctx)
    if name == "zigzag":
        return _zigzag_target(target, r, s, 0.5 * r, None, True, ctx)
    if name == "contour_parallel":
        return _contour_parallel_target(target, r, s, True, ctx)
    return _mixed_target(target, r, s, fmin, True, ctx)
