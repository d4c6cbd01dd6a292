"""Figures and tables of ablation plans (thesis Fig. 3.4 and section 3.2.6)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import shapely
from matplotlib.patches import Circle, PathPatch
from matplotlib.path import Path as MplPath
from shapely.geometry import LineString, Point, Polygon

__all__ = ["plot_segments", "plot_plan", "plot_plans", "plan_table"]

PATTERN_TITLES = {"small_area": "small area", "zigzag": "zigzag", "contour_parallel": "contour-parallel",
                  "mixed": "mixed"}


def _patch(geom, **kw):
    """A matplotlib patch of a shapely (Multi)Polygon, holes included."""
    verts, codes = [], []
    for poly in getattr(geom, "geoms", [geom]):
        if poly.is_empty or poly.geom_type != "Polygon":
            continue
        for ring in [poly.exterior, *poly.interiors]:
            xy = np.asarray(ring.coords)
            verts.append(xy)
            codes.append([MplPath.MOVETO] + [MplPath.LINETO] * (len(xy) - 2) + [MplPath.CLOSEPOLY])
    if not verts:
        return None
    return PathPatch(MplPath(np.vstack(verts), np.concatenate(codes)), **kw)


def plot_segments(segments, outline, tool_radius, *, ax=None, discs=True, title=None):
    """Tool-down segments over an outline on the guidance plane, with the swept treatment discs.

    Green: the residue. Blue: the area the tool's disc sweeps. Red: what it misses.
    Dashed grey: moves with the tool retracted between segments.
    """
    if ax is None:
        _, ax = plt.subplots()
    target = Polygon(outline)
    if not target.is_valid:
        target = shapely.make_valid(target)
    ax.add_patch(_patch(target, facecolor="#3ccc55", edgecolor="k", lw=0.8, alpha=0.7))
    swept = shapely.union_all([Point(s[0]).buffer(tool_radius) if len(s) == 1 else LineString(s).buffer(tool_radius)
                               for s in segments])
    if discs:
        patch = _patch(swept, facecolor="#3a7bd5", alpha=0.18, edgecolor="#3a7bd5", lw=0.5)
        if patch is not None:
            ax.add_patch(patch)
    missed = target.difference(swept)
    if missed.area > 1e-6:
        ax.add_patch(_patch(missed, facecolor="red", alpha=0.9, edgecolor="none"))
    for i, seg in enumerate(segments):
        if len(seg) == 1:
            ax.add_patch(Circle(seg[0], 0.12, color="#1a237e"))
        else:
            ax.plot(seg[:, 0], seg[:, 1], color="#1a237e", lw=1.0)
        if i + 1 < len(segments):
            nxt = segments[i + 1][0]
            ax.plot([seg[-1, 0], nxt[0]], [seg[-1, 1], nxt[1]], color="0.5", lw=0.8, ls="--")
    cov = swept.intersection(target).area / target.area
    over = swept.difference(target).area
    head = f"{title}\n" if title else ""
    ax.set_title(f"{head}coverage {cov:.1%}, healthy swept {over:.1f} mm², {len(segments) - 1} retractions",
                 fontsize=9)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("u [mm]")
    ax.set_ylabel("v [mm]")
    return ax


def plot_plan(plan, *, ax=None, discs=True):
    """One :class:`~toolkit.planning.Plan` on its guidance plane."""
    m = plan.metrics
    title = (f"{PATTERN_TITLES.get(plan.pattern, plan.pattern)}: {m.n_via} via-points, "
             f"{m.length_mm:.1f} mm, ~{m.est_time_s:.0f} s")
    return plot_segments(plan.segments_2d, plan.outline, plan.tool_radius, ax=ax, discs=discs, title=title)


def plot_plans(plans, *, axes=None, discs=True):
    """Plans side by side, as thesis Fig. 3.4."""
    if axes is None:
        fig, axes = plt.subplots(1, len(plans), figsize=(4.6 * len(plans), 4.6), layout="constrained", squeeze=False)
        axes = axes[0]
    for ax, plan in zip(axes, plans):
        plot_plan(plan, ax=ax, discs=discs)
    return axes


def plan_table(plans, *, residue_id=None) -> pd.DataFrame:
    """The metrics the surgeon sees (section 3.2.6), one row per plan, best first.

    ``coverage`` is the share of the input residue covered on the surface, in 3D;
    ``plane_coverage`` the thesis' figure on the guidance plane; ``left_by_zones_mm2`` the tumor
    that forbidden zones leave untreated.
    """
    rows = []
    for rank, plan in enumerate(plans, start=1):
        m = plan.metrics
        row = {"rank": rank, "pattern": plan.pattern, "via_points": m.n_via, "retractions": m.n_retractions,
               "length_mm": m.length_mm, "est_time_s": m.est_time_s, "coverage": m.coverage,
               "plane_coverage": m.plane_coverage, "healthy_swept_mm2": m.over_cover_mm2,
               "left_by_zones_mm2": m.forbidden_untreated_mm2}
        if residue_id is not None:
            row = {"residue": residue_id, **row}
        rows.append(row)
    return pd.DataFrame(rows)
