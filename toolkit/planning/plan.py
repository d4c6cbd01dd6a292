"""``plan_residue``: ablation plans for one residue, with metrics, ranked for the surgeon.

The flow of thesis Fig. 3.2: project the contour onto the guidance plane, smooth it, plan the
2D coverage patterns, project the via-points back onto the 3D surface and interpolate them
(at most 1 mm apart), then deliver up to ``max_plans`` plans with their metrics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from scipy.spatial import cKDTree
from shapely.geometry import LineString, Point
from shapely.ops import nearest_points, unary_union

from .._validate import as_finite_float, as_points
from ..geometry import Plane, split_edges
from .coverage import CoverageContext, greedy_discs, plane_figures
from .options import PATTERNS, PlannerOptions, TimeModel
from .targets import as_target, parts
from .contour_parallel import contour_parallel
from .mixed import mixed
from .outline import is_ordered_contour, read_outline, smooth_outline
from .projection import DepthMap, guidance_plane, interpolate_segments_on_surface
from .surface_coverage import SurfaceSamples, planning_radius
from .small_area import small_area
from .zigzag import zigzag
from ..tool import DEFAULT_TOOL, Tool
from ..zones import as_zones, keep_out_on_plane

__all__ = ["Plan", "PlanMetrics", "PlannerOptions", "TimeModel", "clearance_mm", "plan_residue", "plan_score",
           "rank_plans", "PATTERNS"]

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
    forbidden_untreated_mm2 : float
        Tumor left untreated because of forbidden zones [mm^2]: the input residue's area, on
        the guidance plane, within two tool radii and the margin of a zone, that the disc does
        not sweep (0 without zones).
    """

    n_via: int
    n_retractions: int
    length_mm: float
    est_time_s: float
    coverage: float
    over_cover_mm2: float
    plane_coverage: float = float("nan")
    forbidden_untreated_mm2: float = 0.0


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
    tool : Tool
        The tool the plan was made for (:class:`toolkit.tool.Tool`): the executor, the check
        and the cell's gate use its disc and tolerances. ``tool_radius`` is its radius [mm].
    forbidden_zones : tuple of ForbiddenZone
        The zones the plan was made to keep out of; :func:`toolkit.control.execute_plan`
        refuses it if a via-point is within ``tool_radius`` of one.
    clearance_mm : list of (K,) ndarray
        Per segment, how much higher than the executor's working height each via-point is to be
        held [mm], where the wall model there is uncertain (:func:`clearance_mm`). Empty: none.
    """

    pattern: str
    segments: list
    metrics: PlanMetrics
    segments_2d: list = field(repr=False, default_factory=list)
    plane: Plane | None = field(repr=False, default=None)
    outline: np.ndarray | None = field(repr=False, default=None)
    tool: Tool = DEFAULT_TOOL
    forbidden_zones: tuple = ()
    clearance_mm: list = field(repr=False, default_factory=list)

    @property
    def tool_radius(self) -> float:
        """The radius of the plan's tool disc [mm]."""
        return self.tool.radius_mm


# the clearance a via-point gets above the working height, by the wall model's support there
# (Surface.support_mm: the distance within which ten of its points lie; in holes of the cloud
# about the distance to the nearest one): none within 1 mm, 0.15 mm per mm beyond,
# 0.3 mm at most. From the error of the model against the truth on the stored trials' clouds:
# the 99th percentile of how far below the wall it is grows from 0.16 mm on the points to 0.5,
# 0.8 and 1.0 mm at 1.25, 2.5 and 3.5 mm away; the tool touches the wall 0.7 mm below its
# working height (0.5 mm lift, 0.2 mm contact tolerance), and ablates up to 1 mm above it, so
# the clearance may not exceed what keeps a correct model's wall within reach.
_CLEARANCE_FROM_MM = 1.0
_CLEARANCE_PER_MM = 0.15
_CLEARANCE_MAX_MM = 0.3


def clearance_mm(support_mm) -> np.ndarray:
    """The extra clearance [mm] of a via-point where the wall model's support
    (:meth:`~toolkit.reconstruction.Surface.support_mm`) is ``support_mm`` (NaN: unknown, no
    clearance).

    >>> clearance_mm([0.5, 1.0, 2.0, 3.0, 9.0]).round(3).tolist()
    [0.0, 0.0, 0.15, 0.3, 0.3]
    """
    d = np.nan_to_num(np.asarray(support_mm, float), nan=0.0)
    return np.clip(_CLEARANCE_PER_MM * (d - _CLEARANCE_FROM_MM), 0.0, _CLEARANCE_MAX_MM)


def plan_residue(contour, surface, *, options: PlannerOptions | None = None, forbidden_zones=(), wall=None,
                 **overrides) -> list[Plan]:
    """Plan the ablation of one residue: 1 to ``max_plans`` plans, best first.

    The stages of thesis Fig. 3.2: the target (the residue on its guidance plane, smoothed,
    grown by the margin and clipped by the zones), the 2D patterns, each lifted onto the
    surface and completed with rest spots, and each measured; then ranked.

    Parameters
    ----------
    contour : (N, 3) array_like
        Contour points P_c [mm], ordered or not, possibly noisy.
    surface : (M, 3) array_like
        Surface points P_s [mm] of the residue and around it, possibly noisy.
    options : PlannerOptions, optional
        How to plan (:class:`~toolkit.planning.PlannerOptions`: the tool, ``tool_area``,
        ``max_plans``, ``smoothing_mm``, ``min_circularity``, ``stepover``, ``patterns``,
        ``search_radius_mm``, ``max_spacing_mm``, ``time_model``, ``healthy_weight_s_per_mm2``,
        ``ordered``, ``zone_margin_mm``, ``margin_mm``); default the defaults.
    forbidden_zones : sequence of ForbiddenZone
        Where no plan may go (:mod:`toolkit.zones`): the residue is clipped by them, every
        via-point stays at least the tool radius and the zone margin from them, and each plan
        reports the tumor left untreated because of them (``metrics.forbidden_untreated_mm2``).
    wall : Surface, optional
        The wall model (:func:`toolkit.reconstruction.fit_surface`). Its support (the distance
        to the nearest point it was fitted to) gives each via-point its clearance
        (``Plan.clearance_mm``, :func:`clearance_mm`): where the model only guesses the wall, the
        tool is held higher. None: no clearance.
    **overrides
        Fields of ``options`` by name (``plan_residue(c, s, max_plans=2)``).

    Returns
    -------
    list of Plan
        Ranked by :func:`rank_plans` (healthy tissue first); identical plans are merged.
        Without forbidden zones each plan covers at least 99.5 % of the input residue on the
        surface (``metrics.coverage``); with them, what the zones allow. Empty when the zones
        leave nothing of the residue to treat.

    Raises
    ------
    ValueError
        For a contour that does not enclose an area, and for bad parameters (named).
    TypeError
        For an unknown keyword, or a parameter of the wrong type (named).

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
    opts = PlannerOptions.of(options, **overrides)
    c3, s3 = _checked_points(contour, surface)
    zones = as_zones(forbidden_zones)
    if wall is not None and not callable(getattr(wall, "support_mm", None)):
        raise TypeError(f"wall must be a Surface (fit_surface) or None, got {type(wall).__name__}")
    site = _target(c3, s3, opts, zones)
    if site is None:
        return []
    lifted = _on_surface(site, s3, opts, zones)
    plans, seen = [], []
    for name in _chosen_patterns(opts, site.area):
        segs2d = _pattern(name, site.target, lifted.r_plan, lifted.stepover, opts.min_circularity, lifted.context)
        key = [np.round(g, 9).tobytes() for g in segs2d]
        if key in seen:
            continue
        seen.append(key)
        done = _lift_and_complete(segs2d, site, lifted, opts, zones)
        if done is not None:
            plans.append(_measured(name, *done, site, lifted, opts, zones, wall))
    return rank_plans(plans, healthy_weight_s_per_mm2=opts.healthy_weight_s_per_mm2)[:opts.max_plans]


@dataclass(frozen=True)
class _Target:
    """What the patterns cover, on the guidance plane (the first stage of :func:`plan_residue`)."""

    plane: Plane
    region: object  # the residue as given: what coverage is judged on
    target: object  # the smoothed outline, grown by the margin, less the zones
    smoothed: object  # the residue's outline that the plan reports (Plan.outline), less the zones
    area: float  # the smoothed outline's area, by which the patterns are chosen
    keep_out: object  # the zones on the plane (None without zones)


@dataclass(frozen=True)
class _Lifted:
    """How the plane maps onto the surface near the residue, and the radius planned with."""

    project: DepthMap
    samples: SurfaceSamples
    r_plan: float  # the planar radius whose disc stays within the tool radius on the tilted wall
    stepover: float
    context: CoverageContext
    outline: np.ndarray
    tilt_margin: float  # how far a zone's prism shifts off the plane over the residue's depth


def _checked_points(contour, surface):
    """The contour (at least three distinct points, not on one line) and the surface points."""
    c3 = as_points(contour, "contour", dim=3, min_points=3)
    other = np.flatnonzero(np.any(c3 != c3[0], axis=1))  # three distinct points, without sorting them
    if len(other) == 0 or not np.any(np.any(c3[other] != c3[other[0]], axis=1)):
        raise ValueError("contour must have at least 3 distinct points")
    spread = np.linalg.svd(c3 - c3.mean(axis=0), compute_uv=False)
    if spread[1] <= 1e-9 * max(1.0, spread[0]):
        raise ValueError("contour must enclose an area: its points lie on one line")
    return c3, as_points(surface, "surface", dim=3, min_points=1)


def _target(c3, s3, opts: PlannerOptions, zones) -> _Target | None:
    """Stage 1: the residue on its guidance plane, smoothed, grown by the margin, less the zones
    (None when the zones leave nothing of it)."""
    tool = opts.planning_tool
    r, zone_margin, margin = tool.radius_mm, tool.zone_margin_mm, opts.margin_mm
    plane = guidance_plane(c3, s3)
    ordered = opts.ordered
    if ordered is None:
        ordered = is_ordered_contour(plane.plane_from_world(c3))
    if ordered:
        c3 = _pl_densify_contour(c3, s3, _CONTOUR_STEP_MM)
    region = read_outline(plane.plane_from_world(c3), ordered=bool(ordered))
    target = as_target(smooth_outline(region, opts.smoothing_mm), "contour")
    area = target.area
    smoothed = target
    keep_out = keep_out_on_plane(zones, plane)
    if margin > 0:
        grown = target.buffer(margin, quad_segs=16)
        if keep_out is not None:  # near a zone its own margin rules: the outline is not grown there
            grown = grown.difference(keep_out.buffer(2 * r + zone_margin + margin)).union(target)
        target = as_target(grown, "contour")
    if keep_out is not None:
        target = target.difference(keep_out)  # the tumor the zones leave to treat
        target = unary_union([g for g in parts(target) if g.area > 1e-3]) if not target.is_empty else target
        if target.is_empty:
            return None
        target = as_target(target, "contour")
        smoothed = smoothed.difference(keep_out)
    return _Target(plane, region, target, smoothed, area, keep_out)


def _chosen_patterns(opts: PlannerOptions, area: float) -> list[str]:
    if opts.patterns is not None:
        return list(opts.patterns)
    return ["small_area"] if area <= opts.planning_tool.area_mm2 else ["zigzag", "contour_parallel", "mixed"]


def _on_surface(site: _Target, s3, opts: PlannerOptions, zones) -> _Lifted:
    """Stage 2's ground: the depth map of the surface near the residue, its coverage samples, and
    the radius the patterns are planned with."""
    r = opts.planning_tool.radius_mm
    plane, target = site.plane, site.target
    # only surface points near the residue can matter to its via-points (which stay within two
    # tool radii of the outline); a smaller tree is faster to build and to search
    s2 = plane.plane_from_world(s3)
    xmin, ymin, xmax, ymax = target.bounds
    pad = 2 * r + opts.search_radius_mm + 1.0
    near = (s2[:, 0] > xmin - pad) & (s2[:, 0] < xmax + pad) & (s2[:, 1] > ymin - pad) & (s2[:, 1] < ymax + pad)
    if near.sum() >= 1:
        s2, s3 = s2[near], s3[near]
    reach = 2 * r + 0.5
    project = DepthMap(s2, plane.signed_distance(s3), plane, (xmin - reach, ymin - reach, xmax + reach, ymax + reach),
                       radius=opts.search_radius_mm)
    r_plan, _ = planning_radius(target, r, project.depth_at)
    samples = SurfaceSamples(site.region, project, plane)
    # the plan reports the smoothed outline less the zones (not the margin the patterns cover)
    smoothed = site.smoothed
    outline = np.asarray(parts(smoothed if not smoothed.is_empty else target)[0].exterior.coords)[:-1]
    tilt_margin = 0.0
    if zones:  # a zone is a prism along its own normal: off the plane, by depth d, it shifts d tan(tilt)
        d = float(np.max(np.abs(plane.signed_distance(samples.points)))) if len(samples.points) else 0.0
        cos = min(abs(float(z.plane.normal @ plane.normal)) for z in zones)
        tilt_margin = d * math.sqrt(max(0.0, 1 - cos * cos)) / max(cos, 0.1)
    return _Lifted(project, samples, r_plan, min(opts.stepover_mm, 2 * r_plan), CoverageContext(target, r_plan),
                   outline, tilt_margin)


def _lift_and_complete(segs2d, site: _Target, lifted: _Lifted, opts: PlannerOptions, zones):
    """Stage 3: a pattern's segments clear of the zones, on the surface, completed with rest
    spots: ``(segs2d, segs3d, coverage)``, or None when the zones leave none of it."""
    tool = opts.planning_tool
    r, zone_margin = tool.radius_mm, tool.zone_margin_mm
    # drop vertices within 0.01 mm of the path (Clipper's arcs are flattened to 5 um) so that
    # via-points are where the path bends, then interpolate to max_spacing on the surface
    segs2d = _simplify_all(segs2d, 0.01)
    no_go = None
    if site.keep_out is not None:  # the disc's centre stays a tool radius (and a hair) from every zone
        no_go = site.keep_out.buffer(r * (1 + 1e-3) + zone_margin + 0.02 + lifted.tilt_margin, quad_segs=32)
        segs2d = _clip_segments(segs2d, no_go) + _around(no_go, site.target.buffer(0.999 * r))
        if not segs2d:
            return None
    segs2d, segs3d, coverage = _pl_cover_surface(segs2d, lifted.samples, lifted.project, opts.max_spacing_mm, r,
                                                 lifted.r_plan, no_go)
    if zones:  # the rule the executor enforces, on the via-points themselves (off the plane, on the wall)
        kept = _keep_clear(segs3d, zones, r * (1 + 1e-3) + zone_margin)
        if kept is not segs3d:
            segs3d = kept
            segs2d = [site.plane.plane_from_world(g) for g in segs3d]
            coverage, _ = lifted.samples.coverage(segs3d, r)
        if not segs3d:
            return None
    return segs2d, segs3d, coverage


def _measured(name, segs2d, segs3d, coverage, site: _Target, lifted: _Lifted, opts: PlannerOptions, zones,
              wall) -> Plan:
    """Stage 4: the plan with its metrics (thesis section 3.2.6) and its clearances."""
    tool = opts.planning_tool
    r = tool.radius_mm
    plane_cov, over = plane_figures(segs2d, site.region, r)
    untreated = 0.0
    if site.keep_out is not None:
        swept = unary_union([LineString(g).buffer(r, quad_segs=16) if len(g) > 1 else Point(g[0]).buffer(r, quad_segs=16)
                             for g in segs2d])
        untreated = float(site.region.intersection(site.keep_out.buffer(2 * r + tool.zone_margin_mm)).difference(swept).area)
    length = float(sum(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) for p in segs3d))
    n_via = int(sum(len(p) for p in segs3d))
    n_ret = max(0, len(segs3d) - 1)
    n_spots = sum(1 for p in segs3d if len(p) == 1)
    metrics = PlanMetrics(n_via, n_ret, length, opts.time_model.estimate(length, n_via, n_ret, n_spots), coverage,
                          over, plane_cov, untreated)
    clear = [clearance_mm(wall.support_mm(g[:, 0], g[:, 1])) for g in segs3d] if wall is not None else []
    return Plan(name, segs3d, metrics, segs2d, site.plane, lifted.outline, tool, zones, clear)


def plan_score(plan: Plan, *, healthy_weight_s_per_mm2: float = 2.0) -> float:
    """A trade-off cost of a plan (lower is better): the estimated time [s] plus
    ``healthy_weight_s_per_mm2`` times the healthy area the plan sweeps [mm^2].

    :func:`rank_plans` ranks by it when given a weight; by default it ranks healthy tissue
    first, which no finite weight guarantees."""
    return float(plan.metrics.est_time_s + healthy_weight_s_per_mm2 * plan.metrics.over_cover_mm2)


def rank_plans(plans, *, healthy_weight_s_per_mm2=None, healthy_tolerance=0.10, coverage_tolerance=0.005) -> list:
    """The plans of one residue, best first, by what the surgeon values.

    Complete plans come first: those whose coverage of the input residue is within
    ``coverage_tolerance`` of the best plan's (with forbidden zones, what the zones allow).
    Among them the least healthy tissue swept (``metrics.over_cover_mm2``) wins, and plans
    within ``healthy_tolerance`` (relative) of the least are ranked by estimated time; the
    others follow by healthy tissue, then time. Incomplete plans come last, by coverage.

    Why healthy tissue first: the thesis prefers slow ablation, and a surgeon gives up tens of
    seconds of robot time far more readily than mm^2 of cortex. A weighted sum of time and
    area (the former ranking, 1 mm^2 at 2 s) put a zigzag sweeping 23 mm^2 of healthy tissue in
    178 s ahead of a mixed plan sweeping 11 mm^2 in 219 s. Ranked this way, the first plan
    sweeps at most ``1 + healthy_tolerance`` times the least healthy tissue of the complete plans.

    Parameters
    ----------
    plans : sequence of Plan
    healthy_weight_s_per_mm2 : float, optional
        Rank instead by :func:`plan_score` with this weight (complete plans still first).
    healthy_tolerance : float
        Plans within this fraction of the least healthy tissue count as equal, and the faster wins.
    coverage_tolerance : float
        Plans within this much coverage (a fraction) of the best are complete.
    """
    tol = as_finite_float(healthy_tolerance, "healthy_tolerance")
    if tol < 0:
        raise ValueError(f"healthy_tolerance must be >= 0, got {tol}")
    ctol = as_finite_float(coverage_tolerance, "coverage_tolerance")
    if not 0 <= ctol < 1:
        raise ValueError(f"coverage_tolerance must be in [0, 1), got {ctol}")
    plans = list(plans)
    if not plans:
        return []
    best = max(float(p.metrics.coverage) for p in plans)
    complete = [p for p in plans if float(p.metrics.coverage) >= best - ctol]
    rest = sorted((p for p in plans if float(p.metrics.coverage) < best - ctol),
                  key=lambda p: (-float(p.metrics.coverage), float(p.metrics.over_cover_mm2), float(p.metrics.est_time_s)))
    if healthy_weight_s_per_mm2 is not None:
        w = as_finite_float(healthy_weight_s_per_mm2, "healthy_weight_s_per_mm2")
        return sorted(complete, key=lambda p: plan_score(p, healthy_weight_s_per_mm2=w)) + rest
    least = min(float(p.metrics.over_cover_mm2) for p in complete)
    limit = least * (1 + tol)
    band = sorted((p for p in complete if float(p.metrics.over_cover_mm2) <= limit),
                  key=lambda p: (float(p.metrics.est_time_s), float(p.metrics.over_cover_mm2)))
    others = sorted((p for p in complete if float(p.metrics.over_cover_mm2) > limit),
                    key=lambda p: (float(p.metrics.over_cover_mm2), float(p.metrics.est_time_s)))
    return band + others + rest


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


def _keep_clear(segs3d, zones, clearance: float):
    """The via-points at least ``clearance`` from every zone, segments split where some are not
    (``segs3d`` itself when all are)."""
    from ..zones import too_close

    ok = [~bad for bad in too_close(segs3d, zones, clearance)]
    if all(m.all() for m in ok):
        return segs3d
    out = []
    for g, m in zip(segs3d, ok):
        breaks = np.flatnonzero(np.diff(np.r_[0, m.astype(int), 0]))
        for a, b in zip(breaks[::2], breaks[1::2]):
            out.append(g[a:b])
    return out


def _out_of(no_go, spot: np.ndarray, reach: float):
    """``spot`` (1, 2), or the nearest point just outside ``no_go`` when it is inside (None if
    that is further than ``reach``: it would no longer cover what it was placed for)."""
    p = Point(spot[0])
    if not no_go.contains(p):
        return spot
    q = np.asarray(nearest_points(no_go.boundary, p)[0].coords[0])
    d = q - spot[0]
    n = float(np.linalg.norm(d))
    if n > reach or n < 1e-12:
        return None
    q = q + 1e-3 * d / n
    return q.reshape(1, 2)


def _around(no_go, target) -> list[np.ndarray]:
    """Passes just outside ``no_go``'s edge, where it crosses the tumor: their disc sweeps the band
    between a zone and the clipped pattern, which nothing else can reach."""
    ring = no_go.buffer(2e-3, quad_segs=32).boundary.intersection(target)
    out = []
    for piece in getattr(ring, "geoms", [ring]):
        if isinstance(piece, LineString) and not piece.is_empty:
            c = np.asarray(piece.coords)
            out.append(_simplify(c, 0.01) if piece.length > 0.05 else c[:1])
    return out


def _clip_segments(segs2d, no_go) -> list[np.ndarray]:
    """The parts of each segment outside ``no_go``, in order (a cut segment becomes several)."""
    out = []
    for g in segs2d:
        g = np.asarray(g, float)
        if len(g) == 1:
            if not no_go.contains(Point(g[0])):
                out.append(g)
            continue
        rest = LineString(g).difference(no_go)
        pieces = [rest] if isinstance(rest, LineString) else list(getattr(rest, "geoms", []))
        for piece in pieces:
            if isinstance(piece, LineString) and not piece.is_empty:
                out.append(np.asarray(piece.coords))
    return out


def _lift(segs2d, project, spacing) -> list[np.ndarray]:
    """Each segment on the surface, interpolated to ``spacing`` (all in one batch)."""
    return [pts for _, pts in interpolate_segments_on_surface(segs2d, project, spacing)]


def _pl_cover_surface(segs2d, samples, project, spacing, r, r_plan, no_go=None):
    """Interpolate the segments on the surface; add rest spots where surface points are still missed
    (never inside ``no_go``, where the disc may not go)."""
    segs2d = list(segs2d)
    segs3d = _lift(segs2d, project, spacing)
    coverage, missed = samples.coverage(segs3d, r)
    for _ in range(3):
        if coverage >= _TARGET_COVERAGE or not missed.any():
            break
        uv = samples.uv[missed]
        reach = 0.9 * r_plan
        if no_go is not None:  # only what a disc outside no_go can reach
            outside = ~shapely.contains_xy(no_go, uv[:, 0], uv[:, 1])
            uv = uv[outside | (shapely.distance(no_go.boundary, shapely.points(uv)) <= reach)]
            if not len(uv):
                break
        centres = greedy_discs(uv, reach, lambda q: np.zeros(len(q)), samples.spacing)
        spots = [np.asarray(c, float).reshape(1, 2) for c in centres]
        if no_go is not None:
            spots = [c for c in (_out_of(no_go, c, reach) for c in spots) if c is not None]
            if not spots:
                break
        segs2d.extend(spots)
        segs3d.extend(_lift(spots, project, spacing))
        coverage, missed = samples.coverage(segs3d, r)
    return segs2d, segs3d, coverage


def _simplify(seg: np.ndarray, tolerance: float) -> np.ndarray:
    return _simplify_all([seg], tolerance)[0]


def _simplify_all(segs, tolerance: float) -> list[np.ndarray]:
    """Douglas-Peucker on each segment (one vectorised call); a closed segment stays closed."""
    out = list(segs)
    long = [i for i, g in enumerate(segs) if len(g) >= 3]
    if not long:
        return out
    n = np.array([len(segs[i]) for i in long])
    lines = shapely.linestrings(np.vstack([segs[i] for i in long]), indices=np.repeat(np.arange(len(long)), n))
    pts, which = shapely.get_coordinates(shapely.simplify(lines, tolerance, preserve_topology=False), return_index=True)
    for i, simple in zip(long, np.split(pts, np.flatnonzero(np.diff(which)) + 1)):
        g = segs[i]
        if np.allclose(g[0], g[-1]) and not np.allclose(simple[0], simple[-1]):
            simple = np.vstack([simple, simple[:1]])
        out[i] = simple
    return out


# every pattern by name, with what plan_residue tunes (the rest at the public defaults)
_PATTERN_FUNCTIONS = {
    "small_area": (small_area, lambda s, fmin: {}),
    "zigzag": (zigzag, lambda s, fmin: {"stepover": s}),
    "contour_parallel": (contour_parallel, lambda s, fmin: {"stepover": s}),
    "mixed": (mixed, lambda s, fmin: {"stepover": s, "min_circularity": fmin}),
}


def _pattern(name, target, r, s, fmin, ctx):
    function, options = _PATTERN_FUNCTIONS[name]
    return function(target, r, complete=True, context=ctx, **options(s, fmin))
