"""Fluorescence segmentation speed and accuracy, side by side with scikit-image in one run.

1. ``chan_vese`` against ``skimage.segmentation.chan_vese``: the same image (a 608 x 608
   crosstalk-corrected, median-filtered frame), the same initial circle, ν = 0, a fixed number of
   iterations (tol = 0), and the same scheme; the masks' IoU is printed too. Goal: >= 10x.
2. ``segment_fluorescence`` (the whole routine of Fig. 4.4) on a 608 x 608 frame with 10 Chan-Vese
   iterations, both methods. Goal: <= 33 ms (30 fps). The thesis took 0.65 s per image.
3. Accuracy: Dice against the generated ground truth for T/B from 1.5 to 7, both methods.
4. Across image families (``--only families``): the defaults on the project's own generator and on
   the independent families of ``toolkit.imaging.families`` (drawn from their own margins, shapes,
   backgrounds, reflections and noise), mean and worst Dice per family and T/B, every method.
   Goals (issue 31): worst Dice >= 0.95 for T/B >= 2 on every family, >= 0.90 at T/B 1.5.
5. Cross-family (``--only cross``): ``method="adaptive"`` tuned on one family's frames (a small
   grid of ν and the closing) and tested on every family's other frames.

Run: ``.venv/bin/python benchmarks/segmentation.py [--only speed|accuracy|families|cross] [--seeds N]``.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
from skimage.segmentation import chan_vese as sk_chan_vese

from _timing import best
from toolkit.imaging import (
    chan_vese,
    correct_crosstalk,
    dice,
    initial_level_set,
    make_fluorescence_image,
    segment_fluorescence,
)
from toolkit.imaging.families import FAMILIES, make_family_image

TB_FAMILIES = (1.5, 2.0, 2.87, 3.95, 5.0)  # the thesis' T/B, 2.87 +- 1.08, down to 1.5


def speed(frame):
    image = cv2.medianBlur(correct_crosstalk(frame.rgb), 3)
    phi0 = initial_level_set(image.shape, "circle", size_px=50)
    n_iter = 10
    ours = best(lambda: chan_vese(image, nu=0.0, max_iter=n_iter, tol=0.0, init=phi0), repeat=15)
    # scikit-image rescales to 0-1: its lambdas carry 255^2 for the same evolution as ours at 0-255
    sk = dict(mu=1.0, lambda1=2.0 * 255**2, lambda2=2.1 * 255**2, dt=0.1, max_num_iter=n_iter, tol=0.0,
              init_level_set=phi0)
    img64 = image.astype(np.float64)
    theirs = best(lambda: sk_chan_vese(img64, **sk), repeat=3)
    a = chan_vese(image, nu=0.0, max_iter=n_iter, tol=0.0, init=phi0).mask
    b = sk_chan_vese(img64, **sk)
    iou = (a & b).sum() / (a | b).sum()

    print(f"Chan-Vese, {image.shape[1]}x{image.shape[0]}, {n_iter} iterations, same start and parameters (nu = 0)")
    print(f"{'implementation':<34} {'best ms':>8} {'median ms':>10} {'ms/iter':>8}")
    print(f"{'toolkit chan_vese (numba)':<34} {ours[0] * 1e3:8.1f} {ours[1] * 1e3:10.1f} {ours[0] * 1e3 / n_iter:8.2f}")
    print(f"{'skimage.segmentation.chan_vese':<34} {theirs[0] * 1e3:8.1f} {theirs[1] * 1e3:10.1f} "
          f"{theirs[0] * 1e3 / n_iter:8.2f}")
    print(f"ratio: {theirs[0] / ours[0]:.1f}x faster (goal >= 10x); masks agree to IoU {iou:.4f}")

    print(f"\nsegment_fluorescence, 608x608, {n_iter} Chan-Vese iterations (goal <= 33 ms; thesis 650 ms)")
    print(f"{'method':<34} {'best ms':>8} {'median ms':>10} {'vs thesis':>10}")
    times = {}
    for _ in range(3):  # the methods alternate, so a busy spell hits them alike
        for method in METHODS_COMPARED:
            t = best(lambda: segment_fluorescence(frame.rgb, method=method, max_iter=n_iter), repeat=10)
            times[method] = min(times.get(method, (np.inf, np.inf)), t)
    for method, t in times.items():
        print(f"{method:<34} {t[0] * 1e3:8.1f} {t[1] * 1e3:10.1f} {0.65 / t[0]:9.0f}x")
    print(f"adaptive / local: {times['adaptive'][0] / times['local'][0]:.2f}x on this frame (issue 31's goal <= 1.3x)")
    # and over a frame of every family (T/B 2.87), the methods alternating frame by frame
    frames = [make_family_image(f, seed, tb_ratio=2.87).rgb for f in FAMILIES for seed in (0, 1)]
    total = {m: 0.0 for m in ("local", "adaptive")}
    for rgb in frames:
        for m in total:
            total[m] += best(lambda: segment_fluorescence(rgb, method=m), repeat=7)[0]
    print(f"over {len(frames)} frames of the three families: local {total['local'] / len(frames) * 1e3:.1f} ms, "
          f"adaptive {total['adaptive'] / len(frames) * 1e3:.1f} ms per frame, "
          f"{total['adaptive'] / total['local']:.2f}x")



def accuracy():
    print("\nDice against ground truth (6 generated frames per T/B; mean / worst)")
    print(f"{'T/B':>5} {'local':>14} {'thesis':>14}")
    for tb in (1.5, 1.8, 2.2, 3.0, 5.0, 7.0):
        frames = [make_fluorescence_image(seed, tb_ratio=tb) for seed in range(6)]
        row = []
        for method in ("local", "thesis"):
            d = [dice(segment_fluorescence(f.rgb, method=method).mask, f.tumor) for f in frames]
            row.append(f"{np.mean(d):.3f} / {np.min(d):.3f}")
        print(f"{tb:5.1f} {row[0]:>14} {row[1]:>14}")


METHODS_COMPARED = ("local", "adaptive", "thesis")
#: the grid the cross-family tuning searches (the two options a lab is most likely to tune)
TUNING_GRID = [dict(nu=nu, close_px=c) for nu in (60.0, 125.0, 250.0) for c in (9, 15)]
TUNING_GRID_TEXT = "nu in (60, 125, 250) x close_px in (9, 15)"


def _draws():
    draw = {"project": lambda seed, tb: make_fluorescence_image(seed, tb_ratio=tb)}
    draw.update({f: (lambda seed, tb, f=f: make_family_image(f, seed, tb_ratio=tb)) for f in FAMILIES})
    return draw


def _worst(frames, **kw):
    """Worst Dice over frames per T/B: {tb: worst}."""
    return {tb: min(dice(segment_fluorescence(f.rgb, **kw).mask, f.tumor) for f in fs) for tb, fs in frames.items()}


def families(seeds: int):
    """Mean and worst Dice per image family and T/B, for the defaults of every method."""
    draw = _draws()
    print(f"\nDice across image families ({seeds} frames per family and T/B; mean / worst), defaults")
    print(f"{'family':<10} {'T/B':>5}" + "".join(f" {m:>14}" for m in METHODS_COMPARED))
    worst = {}
    for name, make in draw.items():
        for tb in TB_FAMILIES:
            frames = [make(seed, tb) for seed in range(seeds)]
            row = []
            for method in METHODS_COMPARED:
                d = [dice(segment_fluorescence(f.rgb, method=method).mask, f.tumor) for f in frames]
                row.append(f"{np.mean(d):.3f} / {np.min(d):.3f}")
                worst[(name, tb, method)] = float(np.min(d))
            print(f"{name:<10} {tb:5.2f}" + "".join(f" {r:>14}" for r in row))
    for method in METHODS_COMPARED:
        for name in draw:
            at2 = min(worst[(name, tb, method)] for tb in TB_FAMILIES if tb >= 2.0)
            print(f"{method:>8} {name:<9} worst Dice {at2:.3f} for T/B >= 2 (goal >= 0.95), "
                  f"{worst[(name, 1.5, method)]:.3f} at T/B 1.5 (goal >= 0.90)")


def cross_family(seeds: int, method: str = "adaptive"):
    """Tune on one family, test on the others: the grid option with the best worst Dice on the
    tuning family (frames seeds..2 seeds-1), then the worst Dice of those options on each
    family's test frames (seeds 0..seeds-1)."""
    draw = _draws()
    tune = {name: {tb: [make(seed, tb) for seed in range(seeds, 2 * seeds)] for tb in TB_FAMILIES}
            for name, make in draw.items()}
    test = {name: {tb: [make(seed, tb) for seed in range(seeds)] for tb in TB_FAMILIES} for name, make in draw.items()}
    print(f"\nCross-family ({method}): tuned on one family's frames over {TUNING_GRID_TEXT}, tested on every "
          f"family's other frames; worst Dice for T/B >= 2 / at 1.5")
    print(f"{'tuned on':<10} {'options':<26}" + "".join(f" {n:>13}" for n in draw))
    for name in draw:
        def score(kw):
            w = _worst(tune[name], method=method, **kw)
            return min(min(v for tb, v in w.items() if tb >= 2.0), w[1.5] + 0.05)
        best_kw = max(TUNING_GRID, key=score)
        cells = []
        for other in draw:
            w = _worst(test[other], method=method, **best_kw)
            cells.append(f"{min(v for tb, v in w.items() if tb >= 2.0):.3f}/{w[1.5]:.3f}")
        opts = ", ".join(f"{k}={v:g}" for k, v in best_kw.items())
        print(f"{name:<10} {opts:<26}" + "".join(f" {c:>13}" for c in cells))



def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", choices=("speed", "accuracy", "families", "cross"))
    p.add_argument("--seeds", type=int, default=14, help="frames per family and T/B (families)")
    args = p.parse_args()
    if args.only in (None, "speed"):
        speed(make_fluorescence_image(5, tb_ratio=3.0))
    if args.only in (None, "accuracy"):
        accuracy()
    if args.only in (None, "families"):
        families(args.seeds)
    if args.only in (None, "cross"):
        cross_family(max(args.seeds // 2, 2))


if __name__ == "__main__":
    main()
