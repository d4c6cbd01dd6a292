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
from ..geometry import Plane, split_edges
from ._common import CoverageContext, as_target, check_stepover, greedy_discs, parts, plane_figures
from .contour_parallel import _contour_parallel_target
from .mixed import _mixed_target
from .outline import is_ordered_contour, read_outline, smooth_outline
from .projection import DepthMap, guidance_plane, interpolate_on_surface
from .surface_coverage import SurfaceSamples, planning_radius
from .small_area import _small_area_target
from .zigzag import _zigzag_target

__all__ = ["Plan", "PlanMetrics", "TimeModel", "plan_residue", "plan_score", "PATTERNS"]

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
        Share of the input residue covered on the surface: its surface points within the tool
        radius of the tool-down path, in 3D, as the tool meets tissue.
    over_cover_mm2 : float
        Healthy area swept outside the input residue, on the guidance plane [mm^2].
    plane_coverage : float
        Share of the input residue's area swept by the disc on the guidance plane (the
        thesis' figure; it can exceed the surface figure on a curved wall).
    """

    n_via: int
    n_retractions: int
    length_mm: float
    est_time_s: float
    coverage: float
    over_cover_mm2: float
    plane_coverage: float = float("nan")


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
                 healthy_weight_s_per_mm2=2.0, ordered=None) -> list[Plan]:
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
    ordered : bool or None
        ``True``: the contour points trace the outline in the order given (a valid polygon is
        used as that polygon, however uneven its vertex spacing). ``False``: an unordered cloud,
        closed with the guarantee of :func:`~toolkit.planning.outline.read_outline`. ``None``
        (default): decided by :func:`~toolkit.planning.outline.is_ordered_contour`.

    Returns
    -------
    list of Plan
        Ranked by ``est_time_s + healthy_weight * over_cover_mm2``; identical plans are merged.
        Each plan covers at least 99.5 % of the input residue on the surface
        (``metrics.coverage``).

    Raises
    ------
    ValueError
        For a contour that does not enclose an area, and for bad parameters (named).

    Notes
    -----
    Coverage is judged on the residue as given, not on the smoothed outline the patterns
    cover: the share of its surface points (a grid on the guidance plane, lifted onto the
    surface) within the tool radius of the tool-down path in 3D. On a tilted wall a planar disc
    reaches less far on the surface, so the patterns are planned with the radius
    ``r / sqrt(1 + slope^2)`` for the steepest slope over the residue, and any surface point
    still missed gets a rest spot.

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

    if ordered is not None and not isinstance(ordered, (bool, np.bool_)):
        raise TypeError(f"ordered must be True, False or None, got {type(ordered).__name__}")

    plane = guidance_plane(c3, s3)
    if ordered is None:
        ordered = is_ordered_contour(plane.plane_from_world(c3))
    if ordered:
        c3 = _pl_densify_contour(c3, s3, _CONTOUR_STEP_MM)
    c2 = plane.plane_from_world(c3)
    region = read_outline(c2, ordered=bool(ordered))  # the residue as given: what coverage is judged on
    target = as_target(smooth_outline(region, rho), "contour")  # what the patterns cover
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
    depth = plane.signed_distance(s3)
    reach = 2 * r + 0.5
    project = DepthMap(s2, depth, plane, (xmin - reach, ymin - reach, xmax + reach, ymax + reach), radius=radius)
    depth_at = project.depth_at

    # plan with the radius whose planar disc stays within the tool radius on the tilted wall
    r_plan, _ = planning_radius(target, r, depth_at)
    s_plan = min(s, 2 * r_plan)
    ctx = CoverageContext(target, r_plan)
    samples = SurfaceSamples(region, project)

    outline = np.asarray(parts(target)[0].exterior.coords)[:-1]
    plans, seen = [], []
    for name in chosen:
        segs2d = _pattern(name, target, r_plan, s_plan, fmin, ctx)
        key = [np.round(g, 9).tobytes() for g in segs2d]
        if key in seen:
            continue
        seen.append(key)
        # drop vertices within 0.01 mm of the path (Clipper's arcs are flattened to 5 um) so that
        # via-points are where the path bends, then interpolate to max_spacing on the surface
        segs2d = [_simplify(g, 0.01) for g in segs2d]
        segs2d, segs3d, coverage = _pl_cover_surface(segs2d, samples, project, spacing, r, r_plan)
        plane_cov, over = plane_figures(segs2d, region, r)
        length = float(sum(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) for p in segs3d))
        n_via = int(sum(len(p) for p in segs3d))
        n_ret = max(0, len(segs3d) - 1)
        n_spots = sum(1 for p in segs3d if len(p) == 1)
        metrics = PlanMetrics(n_via, n_ret, length, model.estimate(length, n_via, n_ret, n_spots), coverage, over,
                              plane_cov)
        plans.append(Plan(name, segs3d, metrics, segs2d, plane, outline, r))
    plans.sort(key=lambda p: plan_score(p, healthy_weight_s_per_mm2=weight))
    return plans[:n_max]


def plan_score(plan: Plan, *, healthy_weight_s_per_mm2: float = 2.0) -> float:
    """The ranking key of :func:`plan_residue` (lower is better): the estimated time [s] plus
    ``healthy_weight_s_per_mm2`` times the healthy area the plan sweeps [mm^2]."""
    return float(plan.metrics.est_time_s + healthy_weight_s_per_mm2 * plan.metrics.over_cover_mm2)


# Long contour edges are split on the wall (straight on the world XY plane, as the grid map of
# thesis Fig. 4.14 draws them), so that the outline on the guidance plane follows the wall.
_CONTOUR_STEP_MM = 0.25
_TARGET_COVERAGE = 0.998


def _pl_densify_contour(c3: np.ndarray, s3: np.ndarray, step: float) -> np.ndarray:
    """Points every ``step`` along the ordered contour's long edges, lifted onto the surface points."""
    gaps = np.linalg.norm((np.roll(c3, -1, axis=0) - c3)[:, :2], axis=1)
    n = np.maximum(1, np.ceil(gaps / step).astype(int))
    if n.max() == 1:
        return c3
    pts = split_edges(c3, n, closed=True)
    new = np.ones(len(pts), bool)
    new[np.cumsum(n) - n] = False  # the original vertices keep their heights
    xy = pts[new, :2]
    tree = cKDTree(s3[:, :2])
    k = int(min(8, len(s3)))
    d, j = tree.query(xy, k=k)
    d, j = d.reshape(len(xy), k), j.reshape(len(xy), k)
    w = 1.0 / np.maximum(d, 1e-6) ** 2
    pts[new, 2] = (w * s3[j, 2]).sum(axis=1) / w.sum(axis=1)
    return pts


def _pl_cover_surface(segs2d, samples, project, spacing, r, r_plan):
    """Interpolate the segments on the surface; add rest spots where surface points are still missed."""
    segs2d = list(segs2d)
    segs3d = [interpolate_on_surface(g, project, spacing)[1] for g in segs2d]
    coverage, missed = samples.coverage(segs3d, r)
    for _ in range(3):
        if coverage >= _TARGET_COVERAGE or not missed.any():
            break
        uv = samples.uv[missed]
        reach = 0.9 * r_plan
        centres = greedy_discs(uv, reach, lambda q: np.zeros(len(q)), samples.spacing)
        spots = [np.asarray(c, float).reshape(1, 2) for c in centres]
        segs2d.extend(spots)
        segs3d.extend(project(c) for c in spots)
        coverage, missed = samples.coverage(segs3d, r)
    return segs2d, segs3d, coverage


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
