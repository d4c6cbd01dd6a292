"""Fuzzing the planner: random residues of many kinds, judged independently on the surface.

Each residue is a random valid simple polygon drawn on the world XY plane (vertex spacing left
uneven on purpose) and placed anywhere on the default dome, up to 0.5 mm from the rim, up to
20 mm across (:func:`toolkit.evaluation.planner_case`). ``plan_residue`` gets its vertices
lifted onto the wall and the wall points around it. Each plan is then judged by
:func:`toolkit.evaluation.surface_coverage`, which shares no code with the planner: the share
of the residue's own surface points (0.05 mm grid) within the tool radius of the tool-down
path, in 3D.

Reported: per kind, the worst coverage, the plans under 99.5 %, the refusals, and the planning
time (median, 95th percentile, maximum, per residue, all plans); the seed; the worst case; and
how far the planner's own ``metrics.coverage`` is from the judge's. A figure goes to
``out/planner_fuzz.png``.

Run: ``.venv/bin/python benchmarks/planner_fuzz.py [--n 1000] [--seed S]``.
"""

from __future__ import annotations

import argparse
import os
import time
from collections import defaultdict

import numpy as np

from toolkit.evaluation import planner_case
from toolkit.phantom import load_phantom
from toolkit.planning import plan_residue
from toolkit.shapes import RANDOM_KINDS

FLOOR = 0.995


def run(n: int, seed: int, progress: bool = True):
    phantom = load_phantom()
    rng = np.random.default_rng(seed)
    rows = []
    # warm up on a residue of another generator: the first plan loads the compiled spot kernel
    # (numba's cache), which is not planning time
    warm = planner_case(RANDOM_KINDS[0], np.random.default_rng(0), phantom)
    plan_residue(warm.contour, warm.surface)
    try:
        from tqdm import tqdm
        it = tqdm(range(n), desc="residues", disable=not progress)
    except ImportError:  # pragma: no cover
        it = range(n)
    for i in it:
        kind = RANDOM_KINDS[i % len(RANDOM_KINDS)]
        case = planner_case(kind, rng, phantom)
        t0 = time.perf_counter()
        try:
            plans = plan_residue(case.contour, case.surface)
            error = None
        except ValueError as exc:
            plans, error = [], str(exc)
        dt = time.perf_counter() - t0
        judged = [case.coverage(p) for p in plans]
        rows.append({
            "i": i, "kind": kind, "case": case, "time_s": dt, "error": error,
            "vertices": len(case.outline_xy),
            "judged": judged, "reported": [p.metrics.coverage for p in plans],
            "patterns": [p.pattern for p in plans], "plans": plans,
        })
    return rows


def report(rows, seed: int) -> dict:
    from shapely.geometry import Polygon

    by_kind = defaultdict(list)
    for r in rows:
        by_kind[r["kind"]].append(r)
    print(f"\nplanner fuzz: {len(rows)} residues, seed {seed}, coverage floor {FLOOR:.1%} (judged on the surface)")
    print(f"{'kind':>13} {'residues':>8} {'plans':>6} {'< floor':>8} {'refused':>8} {'worst':>8} "
          f"{'median ms':>10} {'p95 ms':>8} {'max ms':>8}")
    for kind in RANDOM_KINDS:
        rs = by_kind[kind]
        judged = [c for r in rs for c in r["judged"]]
        t = np.array([r["time_s"] for r in rs]) * 1e3
        print(f"{kind:>13} {len(rs):>8} {len(judged):>6} {sum(c < FLOOR for c in judged):>8} "
              f"{sum(r['error'] is not None for r in rs):>8} {min(judged, default=float('nan')):>8.5f} "
              f"{np.median(t):>10.1f} {np.percentile(t, 95):>8.1f} {t.max():>8.1f}")
    judged = [c for r in rows for c in r["judged"]]
    t = np.array([r["time_s"] for r in rows]) * 1e3
    gaps = [abs(a - b) for r in rows for a, b in zip(r["judged"], r["reported"])]
    n_fail = sum(c < FLOOR for c in judged)
    n_refused = sum(r["error"] is not None for r in rows)
    print(f"{'all':>13} {len(rows):>8} {len(judged):>6} {n_fail:>8} {n_refused:>8} {min(judged):>8.5f} "
          f"{np.median(t):>10.1f} {np.percentile(t, 95):>8.1f} {t.max():>8.1f}")
    worst = min((r for r in rows if r["judged"]), key=lambda r: min(r["judged"]))
    slowest = max(rows, key=lambda r: r["time_s"])
    for label, r in (("worst", worst), ("slowest", slowest)):
        poly = Polygon(r["case"].outline_xy)
        centre = np.asarray(poly.centroid.coords[0])
        print(f"{label} case: #{r['i']} {r['kind']}, {r['vertices']} vertices, {poly.area:.1f} mm^2, "
              f"centre ({centre[0]:.1f}, {centre[1]:.1f}) mm, {r['time_s'] * 1e3:.0f} ms, "
              f"judged {np.round(r['judged'], 4).tolist()}, reported {np.round(r['reported'], 4).tolist()}")
    print(f"planner's own coverage vs the judge: largest difference {max(gaps):.4f}")
    for r in rows:
        if r["error"] is not None:
            print(f"refused: #{r['i']} {r['kind']}: {r['error']}")
    return {"worst": min(judged), "failures": n_fail, "refused": n_refused, "max_ms": float(t.max()),
            "median_ms": float(np.median(t)), "worst_row": worst, "times_ms": t, "judged": judged}


def figure(rows, summary, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from toolkit.viz.planning import plot_plan

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.5))
    from shapely.geometry import Polygon

    for kind in RANDOM_KINDS:
        rs = [r for r in rows if r["kind"] == kind and r["judged"]]
        ax[0].scatter([Polygon(r["case"].outline_xy).area for r in rs], [min(r["judged"]) for r in rs], s=8, label=kind)
    ax[0].axhline(FLOOR, color="r", lw=1)
    ax[0].set_xscale("log")
    ax[0].set_ylim(min(0.99, min(summary["judged"]) - 0.001), 1.0015)
    ax[0].set_xlabel("residue area [mm^2]")
    ax[0].set_ylabel("worst plan's coverage on the surface (judged)")
    ax[0].legend(fontsize=7, ncol=2, loc="lower left")
    ax[0].set_title(f"{len(rows)} residues; red: the 99.5 % floor")
    ax[0].text(0.03, 0.55, f"{len(summary['judged'])} plans\nworst {min(summary['judged']):.3%}\n"
               f"{summary['failures']} below the floor, {summary['refused']} refused",
               transform=ax[0].transAxes, fontsize=9, bbox={"facecolor": "white", "alpha": 0.8})
    t = summary["times_ms"]
    ax[1].hist(t, bins=40)
    ax[1].axvline(100, color="r", lw=1, label="100 ms")
    ax[1].set_xlabel("planning time per residue, all plans [ms]")
    ax[1].set_ylabel("residues")
    ax[1].legend()
    ax[1].set_title(f"median {np.median(t):.0f} ms, max {t.max():.0f} ms")
    w = summary["worst_row"]
    plan = w["plans"][int(np.argmin(w["judged"]))]
    plot_plan(plan, ax=ax[2])
    ax[2].set_title(f"worst: {w['kind']} #{w['i']}, {plan.pattern}, judged {min(w['judged']):.2%}")
    fig.tight_layout()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=None, help="default: drawn and printed")
    ap.add_argument("--figure", default="out/planner_fuzz.png", help="where to save the figure (the planning page's is docs/planner_fuzz.png)")
    args = ap.parse_args()
    seed = args.seed if args.seed is not None else int(np.random.SeedSequence().entropy % 2**32)
    print(f"seed {seed} (rerun with --seed {seed})")
    rows = run(args.n, seed)
    summary = report(rows, seed)
    print(f"figure: {figure(rows, summary, args.figure)}")


if __name__ == "__main__":
    main()
