"""``trials.html``: a run of trials as the thesis' Table 6.2, at scale.

The page holds the success rate with its Wilson 95 % interval, failures by reason (with each
failed trial's outcome picture, when the run stored one), a Table 6.2-style table of every
trial, the duration of each subtask against Table 6.1, and success by pattern, residue shape
and hard case. Every figure is embedded, so the page is one file.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import numpy as np
import pandas as pd

from .run import SUBTASKS
from .stats import png_img as _png, summary, wilson_interval

__all__ = ["write_report", "THESIS_TABLE_6_1"]

THESIS_TABLE_6_1 = {"scanning": 196.0, "3D reconstruction": 2.0, "tumor localization": 3.0, "planning": 1.0,
                    "execute": 136.0, "check": 2.0}


def table_6_2(df: pd.DataFrame) -> pd.DataFrame:
    """One row per trial, as Table 6.2: residues, detected, cleared, collision, success, reason."""
    rows = []
    for _, r in df.iterrows():
        res = json.loads(r["residues"]) if isinstance(r["residues"], str) else []
        shapes = json.loads(r["shapes"]) if isinstance(r["shapes"], str) else []
        rows.append({"trial": int(r["seed"]), "residues": ", ".join(shapes), "hard case": r["hard_case"] or "—",
                     "wet": "wet" if r["wet"] else "dry",
                     "detected": f"{sum(x['detected'] for x in res)}/{len(res)}" if res else "—",
                     "cleared": f"{sum(x['cleared'] for x in res)}/{len(res)}" if res else "—",
                     "collision": "yes" if r["collisions"] else "no", "rounds": int(r["rounds"]),
                     "success": "yes" if r["success"] else "NO", "reason": r["reason"] or "—"})
    return pd.DataFrame(rows)


def _per_residue(df: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for _, r in df.iterrows():
        for x in json.loads(r["residues"]) if isinstance(r["residues"], str) else []:
            rows.append({"shape": x["shape"], "cleared": x["cleared"], "detected": x["detected"]})
    return pd.DataFrame(rows, columns=["shape", "cleared", "detected"])


def _by(df: pd.DataFrame) -> dict:
    out = {}
    pats = []
    for _, r in df.iterrows():
        for p in json.loads(r["patterns"]) if isinstance(r["patterns"], str) else []:
            pats.append({"pattern": p, "success": bool(r["success"])})
    if pats:
        t = pd.DataFrame(pats).groupby("pattern")["success"].agg(["size", "sum", "mean"])
        out["by pattern (trials that used it)"] = t.rename(columns={"size": "trials", "sum": "succeeded",
                                                                    "mean": "rate"})
    res = _per_residue(df)
    if len(res):
        t = res.groupby("shape").agg(residues=("cleared", "size"), detected=("detected", "mean"),
                                     cleared=("cleared", "mean"))
        out["by residue shape (each residue)"] = t
    t = df.assign(case=df["hard_case"].replace("", "none")).groupby("case")["success"].agg(["size", "sum", "mean"])
    out["by hard case"] = t.rename(columns={"size": "trials", "sum": "succeeded", "mean": "rate"})
    return out


def _durations(df: pd.DataFrame) -> str:
    import matplotlib.pyplot as plt

    ok = df[df["reason"] != "procedure error"]
    if not len(ok):
        return ""
    fig, ax = plt.subplots(figsize=(8, 3.6), layout="constrained")
    motion = {"scanning", "execute", "check", "select"}  # robot time; the others are compute (wall time)
    names = [s for s in SUBTASKS if f"robot_s_{s}" in ok and s != "select"]
    data = [ok[f"{'robot' if s in motion else 'wall'}_s_{s}"].to_numpy(float) for s in names]
    ax.boxplot(data, orientation="horizontal", tick_labels=names)
    ax.set_xscale("symlog", linthresh=1.0)
    ax.set_title("time per trial and subtask [s]: robot time for motion, wall time for compute")
    for i, s in enumerate(names, 1):
        if s in THESIS_TABLE_6_1:
            ax.plot(THESIS_TABLE_6_1[s], i, "r*", ms=10, label="thesis Table 6.1" if i == 1 else None)
    ax.legend(loc="upper left")
    return _png(fig)


def _accumulating(df: pd.DataFrame) -> str:
    """Success rate and its Wilson 95 % interval as the trials accumulate, in seed order."""
    import matplotlib.pyplot as plt

    ok = df.sort_values("seed")["success"].astype(bool).to_numpy()
    if len(ok) < 2:
        return ""
    n = np.arange(1, len(ok) + 1)
    k = np.cumsum(ok)
    band = np.array([wilson_interval(int(a), int(b)) for a, b in zip(k, n)])
    fig, ax = plt.subplots(figsize=(8, 3.0), layout="constrained")
    ax.fill_between(n, 100 * band[:, 0], 100 * band[:, 1], color="tab:blue", alpha=0.2, label="Wilson 95 % interval")
    ax.plot(n, 100 * k / n, color="tab:blue", label="success rate")
    ax.plot(n[~ok], 100 * k[~ok] / n[~ok], "rx", label="a failure")
    ax.axhline(70, color="tab:red", ls=":", label="thesis: 7 of 10")
    ax.set(xlabel="trials (in seed order)", ylabel="succeeded [%]", ylim=(max(0, 100 * band[:, 0].min() - 5), 100.5),
           title="success as the trials accumulate")
    ax.legend(loc="lower right", fontsize=7)
    return _png(fig)


def write_report(df: pd.DataFrame, path, *, pictures=None, title: str = "Monte-Carlo trials",
                 ablations=None) -> Path:
    """Write the trials page for results ``df`` (:func:`run_trials`' table) to ``path``.

    ``pictures`` is the folder of failed trials' outcome pictures (``out/pictures``), if any;
    ``ablations`` the long table of :func:`toolkit.trials.ablation.run_ablations`, whose table
    and figure the page then shows.
    """
    if not isinstance(df, pd.DataFrame) or "success" not in df:
        raise TypeError(f"df must be the results table of run_trials, got {type(df).__name__}")
    path = Path(path)
    s = summary(df)
    lo, hi = s["wilson_95"]
    parts = [f"<h1>{html.escape(title)}</h1>",
             f"<p><b>{s['successes']} of {s['n']} trials succeeded</b> ({s['rate']:.1%}; Wilson 95 % interval "
             f"{lo:.1%} to {hi:.1%}). The thesis: 7 of 10 (40 % to 89 %). Success is judged by the simulator's "
             "tissue: every residue detected and cleared to at least 99.5 % of its area, the last check clean, "
             "no collision.</p>", _accumulating(df), "<h2>Failures by reason</h2>"]
    reasons = pd.DataFrame({"trials": s["by_reason"]})
    parts.append(reasons.to_html())
    failed = df[~df["success"].astype(bool)]
    for _, r in failed.iterrows():
        seed = int(r["seed"])
        img = ""
        if pictures is not None and (Path(pictures) / f"trial-{seed:07d}.png").exists():
            data = (Path(pictures) / f"trial-{seed:07d}.png").read_bytes()
            img = "<br><img src='data:image/png;base64," + base64.b64encode(data).decode() + "'>"
        detail = r.get("detail") if isinstance(r.get("detail"), str) else ""  # stored before trials had one: none
        if not detail and r["traceback"]:
            detail = r["traceback"].strip().splitlines()[-1]
        detail = html.escape(detail)
        parts.append(f"<div style='display:inline-block;vertical-align:top;margin:4px;max-width:300px'>"
                     f"<b>trial {seed}</b>: {html.escape(r['reason'])}<br><small>{detail}</small>{img}</div>")
    parts += ["<h2>Every trial (Table 6.2)</h2>", table_6_2(df).to_html(index=False),
              "<h2>Time per subtask against Table 6.1</h2>", _durations(df)]
    for name, t in _by(df).items():
        parts += [f"<h2>Success {html.escape(name)}</h2>", t.to_html(float_format=lambda v: f"{v:.2f}")]
    if ablations is not None:
        from .ablation import ablation_html

        parts.append(ablation_html(ablations))
    page = ("<!doctype html><html><head><meta charset='utf-8'><title>" + html.escape(title) +
            "</title><style>body{font-family:sans-serif;max-width:1100px;margin:auto}"
            "table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;padding:2px 6px}</style>"
            "</head><body>" + "\n".join(parts) + "</body></html>")
    path.write_text(page, encoding="utf-8")
    return path
