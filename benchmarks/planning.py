"""Planning time against outline vertex count (thesis Fig. 3.6), side by side with baselines.

For three residues (a long, narrow one and a serrated one like the thesis', and a ragged one:
Ø9 mm with 28 deep teeth, a 105 mm perimeter), resampled to 100 to 5000 outline vertices:

* each 2D pattern (zigzag, contour-parallel, mixed), with complete coverage (rest passes);
* ``plan_residue``: all plans, from noisy-free 3D contour and surface points, including the
  guidance plane, smoothing, reverse projection and interpolation;
* the baseline: plain shapely-buffer offsets (``buffer(-k r)`` until empty), the obvious way to
  compute contour-parallel rings, with no linking and no rest passes. Its coverage is printed
  too: it leaves corners and tendrils untreated.

Then the outline step side by side, on the 1000-vertex ragged residue: the smoothing closing
by Clipper2 offsets (ours) against shapely buffers (``buffer(+r).buffer(-r)`` at 16 segments
per quarter circle, what the planner used before), and the reading of the same points
unordered by our raster closing against shapely's buffer of the points.

Last, the ranking (issue 29, part 6): on the residues of the default phantom and of
``make_phantom(0..19)``, planned from the truth with the procedure's 0.3 mm margin, the healthy
tissue the first-ranked plan sweeps against the least of the complete plans, for the ranking by
healthy tissue first (the default) and the former weighted sum (1 mm^2 at 2 s).

Goals: all plans of a 1000-vertex residue, ragged ones included, in <= 20 ms on one core (the
thesis took about 1 s, Table 6.1); the first-ranked plan sweeps at most 1.15x the least healthy
tissue of the complete plans. Run: ``.venv/bin/python benchmarks/planning.py [--only ranking]``.
"""

from __future__ import annotations

import math
import numpy as np
import shapely
from shapely.geometry import LineString, Polygon

from _timing import best
from toolkit import shapes
from toolkit.planning import contour_parallel, mixed, plan_residue, zigzag

R = math.sqrt(7.07 / math.pi)
VERTICES = (100, 250, 500, 1000, 2000, 5000)


def resample(poly: np.ndarray, n: int) -> np.ndarray:
    ring = Polygon(poly).exterior
    return np.asarray(shapely.get_coordinates(
        shapely.line_interpolate_point(ring, np.linspace(0, ring.length, n, endpoint=False))))


def cap(x, y):
    return 13.0 - np.sqrt(400.0 - x**2 - y**2)


def on_cap(poly, centre=(3.0, -2.0)):
    xy = poly + centre
    contour = np.column_stack([xy, cap(*xy.T)])
    lo, hi = xy.min(axis=0) - 4, xy.max(axis=0) + 4
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], 0.2), np.arange(lo[1], hi[1], 0.2))
    return contour, np.column_stack([gx.ravel(), gy.ravel(), cap(gx, gy).ravel()])


def shapely_baseline(poly, r):
    """Contour-parallel rings by repeated shapely buffers: no links, no rest passes."""
    region = Polygon(poly)
    rings = []
    k = 1
    while True:
        off = region.buffer(-k * r)
        if off.is_empty:
            return rings
        for part in getattr(off, "geoms", [off]):
            rings.append(np.asarray(part.exterior.coords))
        k += 1


def coverage(segs, poly, r):
    swept = shapely.union_all([LineString(s).buffer(r) if len(s) > 1 else shapely.Point(s[0]).buffer(r) for s in segs])
    return swept.intersection(Polygon(poly)).area / Polygon(poly).area if segs else 0.0


def main():
    residues = {
        "long (ellipse 12x3.6 mm)": shapes.ellipse(6.0, 1.8),
        "serrated (Ø8 mm, 16 teeth)": shapes.serrated_blob(4.0, teeth=16, depth=0.25, seed=4),
        "ragged (Ø9 mm, 28 deep teeth)": shapes.serrated_blob(4.5, teeth=28, depth=0.5, seed=4),
    }
    for name, base in residues.items():
        print(f"\nresidue: {name}, tool radius {R:.2f} mm -- times in ms (best of 5)")
        print(f"{'vertices':>8} {'zigzag':>8} {'contour':>8} {'mixed':>8} {'plan_residue':>13} "
              f"{'shapely baseline':>17} {'ratio':>7} {'baseline coverage':>18}")
        for n in VERTICES:
            poly = resample(base, n)
            t_zz, _ = best(lambda: zigzag(poly, R))
            t_cp, _ = best(lambda: contour_parallel(poly, R))
            t_mx, _ = best(lambda: mixed(poly, R))
            contour, surface = on_cap(poly)
            t_plan, _ = best(lambda: plan_residue(contour, surface))
            t_base, _ = best(lambda: shapely_baseline(poly, R))
            cov_base = coverage(shapely_baseline(poly, R), poly, R)
            print(f"{n:>8} {t_zz * 1e3:>8.2f} {t_cp * 1e3:>8.2f} {t_mx * 1e3:>8.2f} {t_plan * 1e3:>13.2f} "
                  f"{t_base * 1e3:>17.2f} {t_base / t_cp:>6.2f}x {cov_base:>18.4f}")
    print("\nratio = shapely baseline time / our contour-parallel time (ours also links rings and"
          "\nadds rest passes to reach complete coverage; the baseline does neither).")
    outline_step(residues["ragged (Ø9 mm, 28 deep teeth)"])


def outline_step(base):
    """The outline step on 1000 vertices: Clipper2 closing vs shapely buffers; raster vs buffered points."""
    from toolkit.planning.outline import read_outline, smooth_outline

    poly = resample(base, 1000)
    region = Polygon(poly)
    rng = np.random.default_rng(0)
    cloud = poly[rng.permutation(len(poly))]
    ours_close = best(lambda: smooth_outline(region, 0.5))
    theirs_close = best(lambda: region.buffer(0.5, quad_segs=16).buffer(-0.5, quad_segs=16))
    ours_cloud = best(lambda: read_outline(cloud, ordered=False))
    gap = 0.2
    theirs_cloud = best(lambda: shapely.MultiPoint(cloud).buffer(gap, quad_segs=16).buffer(-gap / 2, quad_segs=16))
    print(f"\noutline step, ragged residue at 1000 vertices ({region.length:.0f} mm perimeter), best of 5:")
    print(f"{'step':<52} {'ours ms':>8} {'shapely ms':>11} {'ratio':>7}")
    print(f"{'smoothing: closing by 0.5 mm (Clipper2 vs buffers)':<52} {ours_close[0] * 1e3:>8.2f} "
          f"{theirs_close[0] * 1e3:>11.2f} {theirs_close[0] / ours_close[0]:>6.1f}x")
    print(f"{'unordered points: raster closing vs buffered points':<52} {ours_cloud[0] * 1e3:>8.2f} "
          f"{theirs_cloud[0] * 1e3:>11.2f} {theirs_cloud[0] / ours_cloud[0]:>6.1f}x")
    ours = smooth_outline(region, 0.5)
    print(f"the Clipper2 closing contains the input: {ours.buffer(1e-9).contains(region)}; "
          f"area {region.area:.2f} -> {ours.area:.2f} mm^2")


def ranking(n_phantoms: int = 20):
    """First-ranked plan against the least healthy tissue of the complete plans, both rankings."""
    import pandas as pd

    from toolkit.phantom import load_phantom, make_phantom

    rows = []
    for phantom in [load_phantom()] + [make_phantom(s) for s in range(n_phantoms)]:
        surface = phantom.sample_surface(30000, seed=0)
        for residue in phantom.residues:
            for name, weight in (("healthy first", None), ("weighted, 2 s per mm^2", 2.0)):
                plans = plan_residue(residue.contour, np.vstack([residue.interior, surface]), margin_mm=0.3,
                                     healthy_weight_s_per_mm2=weight)
                best_cov = max(p.metrics.coverage for p in plans)
                least = min(p.metrics.over_cover_mm2 for p in plans if p.metrics.coverage >= best_cov - 0.005)
                m = plans[0].metrics
                rows.append({"ranking": name, "phantom": phantom.name, "residue": residue.id,
                             "first": plans[0].pattern, "healthy mm^2": m.over_cover_mm2, "time s": m.est_time_s,
                             "x least healthy": m.over_cover_mm2 / max(least, 1e-9)})
    df = pd.DataFrame(rows)
    print(f"\nranking: the first-ranked plan of {df.residue.size // 2} residues ({n_phantoms + 1} phantoms), "
          "planned from the truth with the 0.3 mm margin")
    print(df[df.phantom == "default"].to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    summary = df.groupby("ranking")[["healthy mm^2", "time s", "x least healthy"]].agg(["mean", "max"])
    print(summary.to_string(float_format=lambda v: f"{v:.3f}"))
    print("goal: the first-ranked plan sweeps at most 1.15x the least healthy tissue of the complete plans")
    return df


if __name__ == "__main__":
    import sys

    if "--only" in sys.argv and sys.argv[sys.argv.index("--only") + 1] == "ranking":
        ranking()
    else:
        main()
        ranking()
