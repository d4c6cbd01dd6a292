"""The procedure's report: figures of one run, and one self-contained HTML page with them all.

Used by the main job (``out/report.html``) and by notebook 07. Everything comes from the
:class:`toolkit.procedure.ProcedureResult` (its tree's blackboard holds the last scan and
model, its rounds the plans, executions and checks); the simulator's tissue and the phantom,
when given, add the ground truth, read after the run.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import cv2
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

__all__ = ["check_views", "plot_execution", "plot_plan_grid", "png_bytes", "point_cloud_figure", "write_report"]


def plot_plan_grid(plans_by_residue) -> plt.Figure:
    """One row per residue, its ranked plans side by side on the guidance plane."""
    from .planning import plot_plan

    plans_by_residue = {rid: ps for rid, ps in plans_by_residue.items() if ps}
    n_cols = max([len(p) for p in plans_by_residue.values()] + [1])
    n_rows = max(1, len(plans_by_residue))
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(4.4 * n_cols, 4.4 * n_rows), layout="constrained",
                             squeeze=False)
    for row, (rid, ps) in zip(axes, plans_by_residue.items()):
        for ax, plan in zip(row, ps):
            plot_plan(plan, ax=ax)
            ax.set_title(f"residue {rid}: " + ax.get_title(), fontsize=8)
        for ax in row[len(ps):]:
            ax.axis("off")
    if not plans_by_residue:
        axes[0, 0].set_title("no plans")
        axes[0, 0].axis("off")
    return fig


def plot_execution(phantom, tissue, executions, *, ax=None):
    """The tissue after execution (tumor removed green, left red, healthy removed grey), with the
    planned via-points and the true tip's path of every execution, in the world's x-y."""
    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 6.5), layout="constrained")
    shown = np.zeros(phantom.labels.shape + (3,))
    shown[phantom.labels > 0] = (0.35, 0.9, 0.35)
    shown[tissue.remaining] = (0.9, 0.1, 0.1)
    shown[tissue.removed_healthy] = (0.55, 0.55, 0.55)
    ax.imshow(shown, extent=phantom.texture_extent, origin="upper")
    first = True
    for ex in executions:
        for seg in sorted({v.segment for v in ex.via_points}):  # tool-down segments; the tool retracts between
            vs = [v for v in ex.via_points if v.segment == seg]
            planned = np.array([v.planned for v in vs])
            ax.plot(planned[:, 0], planned[:, 1], ".-", color="tab:blue", lw=0.8, ms=2, label="plan" if first else None)
            if vs[0].true is not None:
                true = np.array([v.true for v in vs])
                ax.plot(true[:, 0], true[:, 1], "-", color="gold", lw=0.8, label="true tip" if first else None)
            first = False
    pts = [np.array([v.planned for v in ex.via_points]) for ex in executions if ex.via_points]
    if pts:
        pts = np.vstack(pts)
        lo, hi = pts[:, :2].min(axis=0) - 3, pts[:, :2].max(axis=0) + 3
        ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]))
    ax.set(xlabel="x [mm]", ylabel="y [mm]",
           title="after execution: tumor removed (green), left (red),\nhealthy tissue removed (grey)")
    if not first:
        ax.legend(loc="upper left", fontsize=8)
    return ax


def check_views(rounds) -> list:
    """``(caption, RGB image)`` per check: the fluorescence frame, where the tumor was looked for
    (yellow) and the tumor seen (magenta)."""
    views = []
    for rnd in rounds:
        for rid, c in rnd.get("check", {}).items():
            view = c.frame.image.copy()
            contours, _ = cv2.findContours(c.region.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            cv2.drawContours(view, contours, -1, (255, 255, 0), 2)
            view[c.mask] = (255, 0, 255)
            said = "clean" if c.clean else f"{c.residual_mm2:.2f} mm² seen"
            if c.excluded_mm2 > 0:
                said += f", {c.excluded_mm2:.2f} mm² left in forbidden zones"
            views.append((f"round {rnd['round']}, residue {rid}: {said}", view))
    return views


def _img(data, alt: str) -> str:
    if isinstance(data, np.ndarray):
        ok, buf = cv2.imencode(".png", cv2.cvtColor(data, cv2.COLOR_RGB2BGR))
        data = buf.tobytes()
    elif isinstance(data, plt.Figure):
        data = png_bytes(data)
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(data).decode()}">'


def point_cloud_figure(result, phantom=None):
    """The run's point cloud with the localized residues (and, with ``phantom``, the true ones)."""
    from .reconstruction import plot_point_cloud

    model = result.tree.blackboard.get("model")
    residues = result.rounds[0]["residues"] if result.rounds else []
    axes = plot_point_cloud(model.points, model.colors, residues=residues,
                            truth=() if phantom is None else phantom.residues,
                            title=f"reconstruction: {len(model.points)} points; localized (yellow)"
                                  + ("" if phantom is None else ", true (cyan)"))
    return axes[0].figure


def png_bytes(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def write_report(result, path, *, phantom=None, tissue=None, files=None, figures=None) -> Path:
    """Write the run's report to ``path`` (one HTML page, every figure embedded).

    Sections: summary, the tree with every node's final status, the time per subtask (Table
    6.1), the scan sheet, the point cloud with the residues, the chosen plans, the executed
    paths, the check images and, with ``phantom`` and ``tissue``, the outcome in ground truth.

    Parameters
    ----------
    result : ProcedureResult
    path : str or Path
    phantom : Phantom, optional
    tissue : toolkit.sim.Tissue, optional
        The simulator's tissue at the end.
    files : dict, optional
        ``{what: file name}`` written beside the report, listed at the end.
    figures : dict, optional
        Figures already drawn, to embed instead of drawing them again: PNG bytes, a matplotlib
        Figure or an RGB array, by section: ``"scan"`` (the contact sheet), ``"point cloud"``
        (:func:`point_cloud_figure`), ``"phantom"``, ``"plans"`` (every round's) and
        ``"executed paths"`` (every execution). The main job passes the figures it saved.
    """
    from .figures import contact_sheet

    bb = result.tree.blackboard
    frames, model = bb.get("frames"), bb.get("model")
    plans = {rid: ps for rnd in result.rounds for rid, ps in rnd["plans"].items()}
    chosen = [(rnd["round"], rid, c) for rnd in result.rounds for rid, c in rnd["choice"].items()]
    executions = [ex for rnd in result.rounds for ex in rnd["execution"].values()]
    o = result.outcome
    summary = (f"procedure {result.status.name} after {len(result.rounds)} round(s)"
               + (f"; halted: {html.escape(result.halted)}" if result.halted else ""))
    if o is not None:
        summary += (f"; in ground truth: success <b>{o.success}</b>, healthy tissue removed "
                    f"{o.healthy_removed_mm2:.2f} mm², {o.collisions} collision(s), checks agreeing with the truth "
                    f"{o.check_agreement:.0%}")
    zones = bb.get("forbidden_zones", ())
    if zones:
        summary += f"; {len(zones)} forbidden zone(s) marked by the surgeon"
    choices = pd.DataFrame([{"round": r, "residue": rid, "decision": c.action,
                             "pattern": getattr(c.plan, "pattern", "-"), "reason": c.reason} for r, rid, c in chosen])
    sections = [
        ("Summary", f"<p>{'' if phantom is None else html.escape(repr(phantom)) + ': '}{summary}.</p>"),
        ("The procedure's tree (Fig. 2.4), final status", result.tree.to_html()),
        ("Time per subtask (Table 6.1)", result.time_table().round(2).to_html()),
    ]
    drawn = dict(figures or {})

    def figure(key, draw):
        return drawn[key] if key in drawn else draw()

    if frames:
        sections.append(("Scan", _img(figure("scan", lambda: contact_sheet(frames)), "scan contact sheet")))
    if model is not None:
        sections.append(("Point cloud and residues (Fig. 6.6)",
                         _img(figure("point cloud", lambda: point_cloud_figure(result, phantom)), "point cloud")))
    if phantom is not None:
        from .figures import phantom_figure

        sections.append(("Residues (the phantom's truth)", _img(figure("phantom", lambda: phantom_figure(phantom)),
                                                               "phantom")))
    sections.append(("Plans", _img(figure("plans", lambda: plot_plan_grid(plans)), "plans")))
    sections.append(("The surgeon's decisions", choices.to_html(index=False) if len(choices) else "<p>none</p>"))
    if tissue is not None and phantom is not None:
        sections.append(("Executed paths", _img(figure("executed paths",
                                                       lambda: plot_execution(phantom, tissue, executions).figure),
                                                "executed paths")))
    checks = "".join(f"<figure>{_img(v, c)}<figcaption>{html.escape(c)} (yellow: where it was looked for; "
                     f"magenta: tumor seen)</figcaption></figure>" for c, v in check_views(result.rounds))
    sections.append(("Check images", checks or "<p>no check</p>"))
    if o is not None:
        sections.append(("Outcome in ground truth", pd.DataFrame(o.residues).round(3).to_html(index=False)))
    if files:
        sections.append(("Files", "<ul>" + "".join(f"<li>{html.escape(k)}: <code>{html.escape(str(v))}</code></li>"
                                                  for k, v in files.items()) + "</ul>"))
    page = ("<!DOCTYPE html><html><head><meta charset='utf-8'><title>Ablation procedure report</title>"
            "<style>body{font-family:sans-serif;max-width:1100px;margin:auto} img{max-width:100%} "
            "figure{display:inline-block;width:48%;margin:0.5%} table{border-collapse:collapse} "
            "td,th{border:1px solid #ccc;padding:2px 6px}</style></head><body><h1>Ablation procedure report</h1>"
            + "".join(f"<h2>{html.escape(t)}</h2>{body}" for t, body in sections) + "</body></html>")
    path = Path(path)
    path.write_text(page)
    return path
