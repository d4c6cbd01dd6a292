"""Judging results against the ground truth, independently of the code that produced them.

Nothing here is used by the algorithms it judges: the planner never calls it, so a planner that
loses tumor from its own outline cannot hide it from these measures.
"""

from __future__ import annotations

import numpy as np
import shapely
from scipy.spatial import cKDTree
from shapely.geometry import Polygon

from dataclasses import dataclass

from ._validate import as_int, as_points, as_positive_float, as_probability
from .geometry import split_edges

__all__ = ["PlannerCase", "ProcedureOutcome", "align_to_surface", "judged_procedure", "planner_case",
           "procedure_outcome", "residue_surface_points", "surface_coverage"]


def align_to_surface(points, phantom, *, iterations: int = 15, trim: float = 0.98):
    """The best rigid motion of ``points`` onto the phantom's wall (point-to-plane ICP, trimmed).

    Returns ``(R, t, distances)``: rotation, translation [mm], and the signed distances of the
    moved points to the wall (:meth:`~toolkit.phantom.Phantom.surface_distance`). What is left
    is the cloud's *shape* error, free of where it sits: a reconstruction from the robot's
    believed poses is offset by the robot's error, and this separates the two. Each iteration
    keeps the ``trim`` share of points nearest the wall.
    """
    from scipy.spatial.transform import Rotation

    p = as_points(points, "points", dim=3, min_points=6)
    iterations = as_int(iterations, "iterations", min=1)
    trim = as_probability(trim, "trim")
    R, t = np.eye(3), np.zeros(3)
    for _ in range(iterations):
        q = p @ R.T + t
        n = phantom.normal(q[:, 0], q[:, 1])
        d = (q[:, 2] - phantom.height(q[:, 0], q[:, 1])) * n[:, 2]
        keep = np.abs(d) <= np.quantile(np.abs(d), trim)
        x, *_ = np.linalg.lstsq(np.hstack([np.cross(q[keep], n[keep]), n[keep]]), -d[keep], rcond=None)
        dR = Rotation.from_rotvec(x[:3]).as_matrix()
        R, t = dR @ R, dR @ t + x[3:]
    return R, t, phantom.surface_distance(p @ R.T + t)


def residue_surface_points(region_xy, height, *, grid_mm: float = 0.05) -> np.ndarray:
    """The residue's own surface points: a ``grid_mm`` grid inside its world-XY outline, lifted onto the wall.

    Parameters
    ----------
    region_xy : (N, 2) array_like or shapely Polygon
        The residue's outline on the world XY plane [mm] (the phantom's truth).
    height : callable
        ``height(x, y) -> z`` of the wall [mm], vectorised (``Phantom.height``).
    grid_mm : float
        Grid step on the XY plane [mm].

    Returns
    -------
    (M, 3) ndarray
        Points on the wall [mm]. A residue smaller than one cell still gets its centroid.

    Examples
    --------
    >>> pts = residue_surface_points([[0, 0], [1, 0], [1, 1], [0, 1]], lambda x, y: 0 * x, grid_mm=0.25)
    >>> len(pts)
    16
    """
    poly = region_xy if isinstance(region_xy, Polygon) else Polygon(as_points(region_xy, "region_xy", dim=2,
                                                                              min_points=3))
    g = as_positive_float(grid_mm, "grid_mm")
    if not callable(height):
        raise TypeError(f"height must be callable height(x, y), got {type(height).__name__}")
    x0, y0, x1, y1 = poly.bounds
    gx, gy = np.meshgrid(np.arange(x0 + g / 2, x1, g), np.arange(y0 + g / 2, y1, g))
    gx, gy = gx.ravel(), gy.ravel()
    inside = shapely.contains_xy(poly, gx, gy)
    x, y = gx[inside], gy[inside]
    if len(x) == 0:
        cx, cy = poly.representative_point().coords[0]
        x, y = np.array([cx]), np.array([cy])
    return np.column_stack([x, y, np.asarray(height(x, y), float)])


def _resample_path(segments, step: float) -> np.ndarray:
    pts = []
    for seg in segments:
        seg = np.asarray(seg, float).reshape(-1, 3)
        if len(seg) > 1:
            seg = split_edges(seg, np.maximum(1, np.ceil(np.linalg.norm(np.diff(seg, axis=0), axis=1) / step).astype(int)))
        pts.append(seg)
    return np.vstack(pts) if pts else np.zeros((0, 3))


def surface_coverage(segments, points, tool_radius: float, *, step_mm: float = 0.01) -> float:
    """Share of ``points`` within ``tool_radius`` (in 3D) of the tool-down path: how the tool meets tissue.

    The path is resampled every ``step_mm`` and each point's distance to the nearest sample is
    compared with the radius. The nearest sample is never closer than the path itself, so the
    figure never exceeds the exact one (it errs low, by points within ``step_mm**2 / (8 r)``
    of the disc's edge).

    Parameters
    ----------
    segments : list of (K, 3) array_like
        Tool-down segments [mm] (``Plan.segments``).
    points : (M, 3) array_like
        The residue's surface points [mm] (:func:`residue_surface_points`).
    tool_radius : float
        Radius of the treatment disc [mm].
    step_mm : float
        Resampling step of the path [mm].

    Returns
    -------
    float
        Covered share of the points, in [0, 1].

    Examples
    --------
    >>> pts = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 1.4]])
    >>> surface_coverage([np.array([[0.0, 0.0, 0.0]])], pts, 1.5)  # 2 of 3 within 1.5 mm
    0.6666666666666666
    """
    pts = as_points(points, "points", dim=3, min_points=1)
    r = as_positive_float(tool_radius, "tool_radius")
    step = as_positive_float(step_mm, "step_mm")
    path = _resample_path(list(segments), step)
    if len(path) == 0:
        return 0.0
    d, _ = cKDTree(path).query(pts, k=1, distance_upper_bound=r * (1 + 1e-12))
    return float(np.mean(d <= r))


@dataclass(frozen=True, eq=False)
class PlannerCase:
    """A residue drawn on the phantom's wall, as the planner gets it, with the truth to judge by.

    Attributes
    ----------
    kind : str
        The :data:`~toolkit.shapes.RANDOM_KINDS` kind of outline.
    outline_xy : (N, 2) ndarray
        The residue's outline on the world XY plane [mm], vertices as drawn (uneven spacing).
    contour : (N, 3) ndarray
        The outline's vertices lifted onto the wall: the planner's ``contour``.
    surface : (M, 3) ndarray
        Wall points on a 0.2 mm XY grid over the residue and 4 mm around it: the planner's ``surface``.
    truth : (K, 3) ndarray
        The residue's own surface points on a 0.05 mm grid: what coverage is judged on.
    """

    kind: str
    outline_xy: np.ndarray
    contour: np.ndarray
    surface: np.ndarray
    truth: np.ndarray

    def coverage(self, plan) -> float:
        """Share of :attr:`truth` within the plan's tool radius of its tool-down path, in 3D."""
        return surface_coverage(plan.segments, self.truth, plan.tool_radius)


def planner_case(kind: str, seed=None, phantom=None, *, max_size_mm: float = 20.0, rim_margin_mm: float = 0.5,
                 truth_grid_mm: float = 0.05) -> PlannerCase:
    """A random residue outline placed anywhere on the wall, up to ``rim_margin_mm`` from the rim.

    Residues too large for the cavity are scaled to fit. The placement is uniform over the
    radii that keep the residue inside the rim, so residues near the rim are as common as
    residues at the bottom.

    Examples
    --------
    >>> case = planner_case("spot", 1)
    >>> case.contour.shape[1], case.truth.shape[1], bool(np.all(case.truth[:, 2] < 0))
    (3, 3, True)
    """
    from .phantom import load_phantom
    from .shapes import random_outline

    ph = load_phantom() if phantom is None else phantom
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    poly = random_outline(kind, rng, max_size_mm=max_size_mm)
    ext = float(np.max(np.linalg.norm(poly, axis=1)))
    room = ph.rim_radius_mm - rim_margin_mm
    if ext > room:
        poly = poly * (room / ext)
        ext = room
    ang, rad = rng.uniform(0, 2 * np.pi), rng.uniform(0, room - ext)
    xy = poly + rad * np.array([np.cos(ang), np.sin(ang)])
    contour = np.column_stack([xy, ph.height(xy[:, 0], xy[:, 1])])
    lo, hi = xy.min(axis=0) - 4.0, xy.max(axis=0) + 4.0
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], 0.2), np.arange(lo[1], hi[1], 0.2))
    surface = np.column_stack([gx.ravel(), gy.ravel(), ph.height(gx, gy).ravel()])
    truth = residue_surface_points(xy, ph.height, grid_mm=truth_grid_mm)
    return PlannerCase(kind, xy, contour, surface, truth)


# --------------------------------------------------------------------------- the procedure


@dataclass(frozen=True)
class ProcedureOutcome:
    """The simulator's tissue after a procedure, judged per true residue (thesis §6.2.4).

    Attributes
    ----------
    residues : list of dict
        Per true residue: ``id``, ``label``, ``area_mm2``, ``left_mm2``, ``left_pct``,
        ``cleared`` (at most ``cleared_pct`` left), ``detected`` (a localized residue in some
        round lies within ``match_mm`` of it); when the surgeon marked forbidden zones, also
        ``left_in_zones_mm2`` (tumor left out of reach of them, by choice) and
        ``cleared_where_allowed`` (cleared but for that).
    healthy_removed_mm2 : float
    collisions : int
    checks : list of dict
        Per check of a residue: ``round``, ``residue_id``, ``true_id``, ``check_clean`` (what
        the procedure believed), ``truth_clean`` (the tissue at that time, less what forbidden
        zones put out of reach, which the check does not count either), ``agree``.
    success : bool
        Every residue detected and cleared, the last check clean, and no collision (tumor left
        in forbidden zones counts as left: the surgeon chose to leave it).
    via_below_wall_mm : float
        How far the deepest via-point of the approved plans, as planned on the wall model, lies
        below the true wall where the tissue was when the executor reached it [mm] (negative: all
        lie above it; NaN: no plan executed). The executor holds the tool its working height
        (0.5 mm) above a via-point, and the tissue counts a tip 0.2 mm into the wall as a
        collision, so past 0.7 mm the plan itself collides. A drifting tissue is judged in its own
        frame at each via-point's time (``procedure_outcome(tissue_offset=...)``): on the rim's
        slope a wall that moved 2 mm sideways is a millimetre higher or lower under a fixed point.
    """

    residues: list
    healthy_removed_mm2: float
    collisions: int
    checks: list
    success: bool
    via_below_wall_mm: float = float("nan")

    @property
    def check_agreement(self) -> float:
        """Share of checks that agreed with the ground truth (NaN without checks)."""
        return float(np.mean([c["agree"] for c in self.checks])) if self.checks else float("nan")


def procedure_outcome(phantom, tissue_outcome, history, round_outcomes=(), *, cleared_pct: float = 0.5,
                      match_mm: float = 2.0, tissue_offset=None) -> ProcedureOutcome:
    """Judge a procedure against the phantom's truth, after the run.

    Parameters
    ----------
    phantom : Phantom
    tissue_outcome : toolkit.sim.Outcome
        The tissue at the end (``world.tissue.outcome()``).
    history : list of dict
        The procedure's rounds (``ProcedureResult.rounds``): their residues and checks; an aborted
        round (``aborted``) counts for what it detected and treated, and the last round must be a
        checked one for success.
    round_outcomes : sequence of Outcome
        The tissue right after each round's check, to judge the checks by (optional).
    tissue_offset : callable, optional
        ``tissue_offset(t) -> (3,)``: how far the tissue had drifted at robot time ``t`` [mm]
        (``World.tissue_offset_at``). The via-points are judged against the wall where it was
        when each was executed (the time in the execution's log). Default: no drift.
    """
    truth = list(phantom.residues)

    def nearest(res):
        d = [np.linalg.norm(t.centroid[:2] - res.centroid[:2]) for t in truth]
        k = int(np.argmin(d))
        return truth[k].id if d[k] <= match_mm + t_radius(truth[k]) else None

    def t_radius(t):
        return float(np.sqrt(t.area_mm2 / np.pi))

    detected = {nearest(r) for rnd in history for r in rnd.get("residues", [])} - {None}
    zoned = bool(getattr(tissue_outcome, "residual_in_zones_mm2", None))
    rows = []
    for t in truth:
        area = tissue_outcome.initial_tumor_mm2[t.id]
        left = tissue_outcome.residual_tumor_mm2[t.id]
        pct = 100.0 * left / area if area else 0.0
        row = {"id": t.id, "label": t.label, "area_mm2": area, "left_mm2": left, "left_pct": pct,
               "cleared": pct <= cleared_pct, "detected": t.id in detected}
        if zoned:
            in_zones = tissue_outcome.residual_in_zones_mm2.get(t.id, 0.0)
            row["left_in_zones_mm2"] = in_zones
            row["cleared_where_allowed"] = 100.0 * (left - in_zones) / area <= cleared_pct if area else True
        rows.append(row)
    checks = []
    for k, rnd in enumerate(history):
        state = round_outcomes[k] if k < len(round_outcomes) else tissue_outcome
        for rid, c in rnd.get("check", {}).items():
            res = next((r for r in rnd.get("residues", []) if r.id == rid), None)
            tid = nearest(res) if res is not None else None
            if tid is None:
                truth_clean = True  # nothing there to clean
            else:
                area = state.initial_tumor_mm2[tid]
                left = state.residual_tumor_mm2[tid] - state.residual_in_zones_mm2.get(tid, 0.0)  # the check's task
                truth_clean = 100.0 * left / area <= cleared_pct if area else True
            checks.append({"round": rnd.get("round", k + 1), "residue_id": rid, "true_id": tid,
                           "check_clean": bool(c.clean), "truth_clean": bool(truth_clean),
                           "agree": bool(c.clean) == bool(truth_clean)})
    checked = [rnd for rnd in history if not rnd.get("aborted")]  # an aborted round has no check to trust
    last_clean = bool(checked) and history[-1] is checked[-1] and all(c.clean for c in checked[-1]["check"].values())
    success = (all(r["cleared"] and r["detected"] for r in rows) and last_clean and not tissue_outcome.collisions)
    v = _executed_vias(history, tissue_offset)
    below = float(np.max(phantom.height(v[:, 0], v[:, 1]) - v[:, 2])) if len(v) else float("nan")
    return ProcedureOutcome(rows, float(tissue_outcome.healthy_removed_mm2), len(tissue_outcome.collisions), checks,
                            bool(success), below)


def judged_procedure(world, **options):
    """Run the procedure on the simulated ``world`` (:func:`toolkit.procedure.run_procedure`,
    with ``options``) and judge it against the world's ground truth after the run.

    Returns the :class:`toolkit.procedure.ProcedureResult` with the judge's fields filled:
    ``outcome`` (:func:`procedure_outcome`), ``tissue`` (the simulator's tissue at the end) and
    ``round_tissue`` (the tissue right after each round's check, to judge the checks by). The
    procedure itself is never given the truth: the tissue is read from beside it, after each
    tick, and the outcome only once the run has ended.
    """
    from .procedure import run_procedure

    tissue = getattr(world, "tissue", None)
    if tissue is None or getattr(world, "phantom", None) is None:
        raise TypeError(f"world must be a simulated World (with its tissue and phantom), got {type(world).__name__}")
    round_tissue = []
    on_tick = options.pop("on_tick", None)

    def watch(tree):
        bb = tree.blackboard
        if len(bb.get("history", [])) > len(round_tissue):  # a round's check just ended: the truth then
            round_tissue.append(tissue.outcome(bb.get("forbidden_zones", ())))
        if on_tick is not None:
            on_tick(tree)

    result = run_procedure(world, on_tick=watch, **options)
    bb = result.tree.blackboard
    result.round_tissue = round_tissue
    result.tissue = tissue.outcome(bb.get("forbidden_zones", ()))
    result.outcome = procedure_outcome(world.phantom, result.tissue, result.rounds, round_tissue,
                                       tissue_offset=getattr(world, "tissue_offset_at", None))
    return result


def _executed_vias(history, tissue_offset=None) -> np.ndarray:
    """The approved plans' via-points (N, 3) that the executor reached, each in the tissue's own
    frame at the time it was reached (its world position less ``tissue_offset(time)``)."""
    out = []
    for rnd in history:
        executions = rnd.get("execution", {})
        for rid, d in rnd.get("choice", {}).items():
            if getattr(d, "action", None) != "approve" or getattr(d, "plan", None) is None:
                continue
            times = {(vp.segment, vp.index): vp.time for vp in getattr(executions.get(rid), "via_points", ())}
            for s, seg in enumerate(d.plan.segments):
                for i, p in enumerate(np.asarray(seg, float).reshape(-1, 3)):
                    if (s, i) in times:
                        out.append(p if tissue_offset is None else p - np.asarray(tissue_offset(times[s, i]), float))
    return np.array(out, float).reshape(-1, 3)
