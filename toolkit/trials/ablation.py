"""Ablations: the same seeds with one step of the procedure taken away (issue 29, part 4).

Each arm is a set of :meth:`TrialSpec.from_seed` overrides, run on the same seeds as the full
procedure. :func:`ablation_table` gives each arm its success rate with the Wilson 95 % interval
and a two-proportion comparison with the full procedure: Fisher's exact test, two-sided, on the
2 x 2 table of successes and failures. Fisher's is exact at any count, which matters here: with
success rates near 100 % the normal approximation of the z-test does not hold for a few
failures in 200.

A difference is called measurable at p < 0.05. A step whose arm shows none is not proven
useless: only its effect is smaller than the trials can see. Two hundred trials per arm tell a
drop from 99 % to about 94 % at that level.

``python -m toolkit.trials --ablations --n 200`` (``make ablations``) runs the arms into
``DIR/<arm>/``, resumably, and writes ``DIR/ablations.html`` and the long table (one row per arm and seed) as
``DIR/ablations.parquet``; ``make ablations`` stores that in ``data/trials/ablations.parquet``, which
``trials.html`` and the trials page (``docs/trials.md``) then show.
"""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd

from .stats import png_img as _png, summary

__all__ = ["ABLATIONS", "THESIS_WALL", "STORED_ABLATIONS", "ablation_table", "ablation_figure", "ablation_markdown",
           "run_ablations", "ablation_html", "save_ablation_figure"]

#: the thesis' wall model: the spline alone, no heights from the tumor masks, no clearance
THESIS_WALL = {"surface_trend": None, "tumor_heights": False, "planner": {"wall": None}}

#: arm name -> TrialSpec.from_seed overrides ("options" are merged into each spec's own)
ABLATIONS = {
    "full procedure": {},
    "stereo only (no SFE correction)": {"options": {"correct_with_sfe": False}},
    "open loop (no feedback)": {"options": {"open_loop": True}},
    "the thesis' segmentation": {"options": {"segmentation": "thesis"}},
    "the thesis' wall model": {"options": THESIS_WALL},
    "wet cavities only": {"wet": True},
}
BASELINE = "full procedure"
STORED_ABLATIONS = Path(__file__).resolve().parents[2] / "data" / "trials" / "ablations.parquet"


def _slug(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")


def run_ablations(n: int, *, seed: int = 0, arms=None, client=None, out=None, progress: bool = True,
                  trial=None) -> pd.DataFrame:
    """Run every arm of ``arms`` (names of :data:`ABLATIONS`, or a dict of name -> overrides; all
    by default) on seeds ``seed`` to ``seed + n - 1``, each into ``out/<arm>/`` (resumable).

    Returns the long table: :func:`run_trials`' columns plus ``arm``.
    """
    from .batch import _client, run_trials
    from .run import run_trial

    if arms is None:
        arms = dict(ABLATIONS)
    elif not isinstance(arms, dict):
        unknown = [a for a in arms if a not in ABLATIONS]
        if unknown:
            raise ValueError(f"arms must be names of ABLATIONS ({sorted(ABLATIONS)}), got {unknown}")
        arms = {a: ABLATIONS[a] for a in arms}
    c, close = _client(client)
    try:
        tables = []
        for name, overrides in arms.items():
            where = None if out is None else Path(out) / _slug(name)
            df = run_trials(n, seed=seed, client=c, out=where, progress=progress, overrides=overrides,
                            trial=run_trial if trial is None else trial)
            tables.append(df.assign(arm=name))
    finally:
        close()
    return pd.concat(tables, ignore_index=True)


def ablation_table(runs: pd.DataFrame, *, baseline: str = BASELINE, alpha: float = 0.05) -> pd.DataFrame:
    """One row per arm of the long table ``runs`` (a column ``arm``): trials, successes, rate,
    Wilson 95 % interval, failures by reason, and against ``baseline`` on the seeds both ran:
    the difference in rate and Fisher's exact two-sided p. With a ``healthy_removed_mm2`` column,
    also the median healthy tissue removed per trial and, paired by seed, the Wilcoxon
    signed-rank two-sided p against ``baseline`` (a step can leave the success rate alone and
    still spare the cortex).

    Examples
    --------
    >>> runs = pd.DataFrame({"arm": ["full procedure"] * 10 + ["open loop"] * 10, "seed": list(range(10)) * 2,
    ...                      "success": [True] * 10 + [True] * 5 + [False] * 5, "reason": [""] * 15 + ["collision"] * 5})
    >>> t = ablation_table(runs)
    >>> t.loc["open loop", ["succeeded", "trials"]].tolist(), round(float(t.loc["open loop", "p vs full procedure"]), 4)
    ([5, 10], 0.0325)
    """
    from scipy.stats import fisher_exact, wilcoxon

    if not isinstance(runs, pd.DataFrame) or not {"arm", "seed", "success"} <= set(runs.columns):
        raise TypeError("runs must be the long table of run_ablations (columns arm, seed, success, reason)")
    if baseline not in set(runs["arm"]):
        raise ValueError(f"baseline {baseline!r} is not an arm of runs ({sorted(set(runs['arm']))})")
    base = runs[runs["arm"] == baseline].set_index("seed")["success"].astype(bool)
    if "healthy_removed_mm2" in runs:
        base_healthy = runs[runs["arm"] == baseline].set_index("seed")["healthy_removed_mm2"]
    rows = []
    order = [baseline] + [a for a in dict.fromkeys(runs["arm"]) if a != baseline]
    for arm in order:
        part = runs[runs["arm"] == arm]
        s = summary(part)
        lo, hi = s["wilson_95"]
        mine = part.set_index("seed")["success"].astype(bool)
        common = mine.index.intersection(base.index)
        a, b = mine.loc[common], base.loc[common]
        ka, kb, n = int(a.sum()), int(b.sum()), len(common)
        p = float(fisher_exact([[ka, n - ka], [kb, n - kb]])[1]) if n else float("nan")
        why = ", ".join(f"{r} {k}" for r, k in s["by_reason"].items() if k) or "none"
        healthy, healthy_p = float("nan"), float("nan")
        if "healthy_removed_mm2" in part:
            healthy = float(part["healthy_removed_mm2"].median())
            mine_h = part.set_index("seed")["healthy_removed_mm2"].loc[common]
            base_h = base_healthy.loc[common]
            if arm != baseline and n and (mine_h != base_h).any():
                healthy_p = float(wilcoxon(mine_h.to_numpy(float), base_h.to_numpy(float)).pvalue)
        rows.append({"arm": arm, "trials": s["n"], "succeeded": s["successes"], "rate": s["rate"],
                     "wilson low": lo, "wilson high": hi, "failures": why,
                     f"difference vs {baseline}": (ka - kb) / n if n else float("nan"),
                     f"p vs {baseline}": p if arm != baseline else float("nan"),
                     "measurable": bool(arm != baseline and p < alpha),
                     "healthy mm2 median": healthy, f"healthy p vs {baseline}": healthy_p})
    return pd.DataFrame(rows).set_index("arm")


def ablation_markdown(runs: pd.DataFrame) -> str:
    """The trials page's table of the ablations: :func:`ablation_table` of the long table ``runs``.

    Examples
    --------
    >>> runs = pd.DataFrame({"arm": ["full procedure"] * 10 + ["open loop"] * 10, "seed": list(range(10)) * 2,
    ...                      "success": [True] * 10 + [True] * 5 + [False] * 5, "reason": [""] * 15 + ["collision"] * 5})
    >>> print(ablation_markdown(runs).splitlines()[-1])
    | open loop | 5 of 10 | 50.0 % (23.7 % to 76.3 %) | collision 5 | -50.0 %, p = 0.033: **measurable** |  |
    """
    t = ablation_table(runs)
    lines = [f"| arm | succeeded | rate (Wilson 95 %) | failures | against the {BASELINE} (Fisher, two-sided) "
             f"| healthy tissue removed, median (Wilcoxon, paired) |",
             "| --- | --- | --- | --- | --- | --- |"]
    for arm, r in t.iterrows():
        vs = "" if arm == BASELINE else (f"{100 * r[f'difference vs {BASELINE}']:+.1f} %, p = {_p(r[f'p vs {BASELINE}'])}"
                                         + (": **measurable**" if r["measurable"] else ": none measurable"))
        hp = r[f"healthy p vs {BASELINE}"]
        healthy = "" if pd.isna(r["healthy mm2 median"]) else f"{r['healthy mm2 median']:.1f} mm²" + (
            "" if pd.isna(hp) else f" (p = {_p(hp)})")
        lines.append(f"| {arm} | {int(r['succeeded'])} of {int(r['trials'])} | {100 * r['rate']:.1f} % "
                     f"({100 * r['wilson low']:.1f} % to {100 * r['wilson high']:.1f} %) | {r['failures']} | {vs} "
                     f"| {healthy} |")
    return "\n".join(lines)


def _p(p: float) -> str:
    return f"{p:.1e}" if p < 1e-3 else f"{p:.3f}"


def save_ablation_figure(runs: pd.DataFrame, path) -> Path:
    """:func:`ablation_figure` of the long table ``runs``, as a PNG file (the trials page's)."""
    import matplotlib.pyplot as plt

    path = Path(path)
    fig = _figure(ablation_table(runs), runs)
    fig.savefig(path, format="png", dpi=80)
    plt.close(fig)
    return path


def ablation_figure(table: pd.DataFrame, runs: pd.DataFrame | None = None) -> str:
    """The arms' success rates with their Wilson 95 % intervals, as an embedded PNG; with the
    long table ``runs``, beside them the healthy tissue each arm removed more than the full
    procedure on the same seed."""
    return _png(_figure(table, runs))


def _figure(table: pd.DataFrame, runs: pd.DataFrame | None = None):
    import matplotlib.pyplot as plt

    t = table.iloc[::-1]
    y = list(range(len(t)))
    healthy = runs is not None and "healthy_removed_mm2" in runs
    fig, axes = plt.subplots(1, 2 if healthy else 1, figsize=(12 if healthy else 8, 0.45 * len(t) + 1.4),
                             layout="constrained", sharey=True, squeeze=False,
                             gridspec_kw={"width_ratios": [3, 2]} if healthy else None)
    ax = axes[0, 0]
    rate, lo, hi = 100 * t["rate"], 100 * t["wilson low"], 100 * t["wilson high"]
    colour = ["tab:red" if m else "tab:blue" for m in t["measurable"]]
    for k, (r, a, b, c) in enumerate(zip(rate, lo, hi, colour)):
        ax.errorbar([r], [k], xerr=[[max(r - a, 0.0)], [max(b - r, 0.0)]], fmt="o", color=c, capsize=3)  # 1 - 1e-16
    ax.axvline(100 * table["rate"].iloc[0], color="grey", ls=":", lw=1)
    ax.set_yticks(y, [f"{a} ({int(k)}/{int(n)})" for a, k, n in zip(t.index, t["succeeded"], t["trials"])])
    ax.set(xlabel="trials succeeded [%], with the Wilson 95 % interval",
           title="the same seeds with one step taken away\n(red: differs from the full procedure, p < 0.05)")
    ax.title.set_fontsize(9)
    if healthy:
        ax = axes[0, 1]
        base = runs[runs["arm"] == BASELINE].set_index("seed")["healthy_removed_mm2"]
        diffs = []
        for arm in t.index:
            mine = runs[runs["arm"] == arm].set_index("seed")["healthy_removed_mm2"]
            common = mine.index.intersection(base.index)
            diffs.append((mine.loc[common] - base.loc[common]).to_numpy(float))
        p = t[f"healthy p vs {BASELINE}"]
        box = ax.boxplot(diffs, positions=y, orientation="horizontal", widths=0.5, patch_artist=True,
                         medianprops={"color": "black"})
        for patch, pk in zip(box["boxes"], p):
            patch.set_facecolor("tab:red" if pk < 0.05 else "tab:blue")
            patch.set_alpha(0.5)
        ax.axvline(0.0, color="grey", ls=":", lw=1)
        ax.set_xscale("symlog", linthresh=5.0)  # linear within 5 mm² (most arms), logarithmic beyond (open loop)
        ticks = [-50, -20, -5, 0, 5, 20, 50]
        ax.set_xticks(ticks, [str(v) for v in ticks])
        ax.xaxis.set_minor_locator(plt.NullLocator())
        ax.set(xlabel="healthy tissue removed minus the full procedure's,\nseed by seed [mm², linear within ±5]",
               title="healthy tissue (red: differs from the full procedure,\nWilcoxon signed-rank, p < 0.05)")
        ax.title.set_fontsize(9)
        axes[0, 0].set_yticks(y, [f"{a} ({int(k)}/{int(n)})" for a, k, n in zip(t.index, t["succeeded"], t["trials"])])
    return fig


def ablation_html(runs: pd.DataFrame) -> str:
    """The ablations' section of a page: the table and the figure."""
    t = ablation_table(runs)
    show = t.copy()
    show["rate"] = [f"{r:.1%} ({lo:.1%} to {hi:.1%})" for r, lo, hi in zip(t["rate"], t["wilson low"], t["wilson high"])]
    show = show.drop(columns=["wilson low", "wilson high"])
    return ("<h2>Ablations</h2><p>The same seeds with one step of the procedure taken away; each arm against the "
            "full procedure by Fisher's exact test (two-sided).</p>"
            + show.to_html(float_format=lambda v: f"{v:.3f}", escape=True) + ablation_figure(t, runs))


def main_ablations(n: int, *, seed: int, out: Path, client=None, progress: bool = True) -> pd.DataFrame:
    """What ``python -m toolkit.trials --ablations`` does: run, print the table, write the page."""
    runs = run_ablations(n, seed=seed, client=client, out=out, progress=progress)
    t = ablation_table(runs)
    for arm, r in t.iterrows():
        lo, hi = r["wilson low"], r["wilson high"]
        vs = "" if arm == BASELINE else f"; p = {r['p vs full procedure']:.3f}{' (measurable)' if r['measurable'] else ''}"
        print(f"{arm}: {int(r['succeeded'])} of {int(r['trials'])} ({r['rate']:.1%}, Wilson 95 % {lo:.1%} to "
              f"{hi:.1%}); failures: {r['failures']}{vs}")
    runs.to_parquet(Path(out) / "ablations.parquet", index=False)
    page = Path(out) / "ablations.html"
    page.write_text("<!doctype html><html><head><meta charset='utf-8'><title>Ablations</title></head><body>"
                    + ablation_html(runs) + "</body></html>", encoding="utf-8")
    print(f"report: {page}")
    return runs
