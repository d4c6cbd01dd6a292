"""Fluorescence segmentation speed and accuracy, side by side with scikit-image in one run.

1. ``chan_vese`` against ``skimage.segmentation.chan_vese``: the same image (a 608 x 608
   crosstalk-corrected, median-filtered frame), the same initial circle, ν = 0, a fixed number of
   iterations (tol = 0), and the same scheme; the masks' IoU is printed too. Goal: >= 10x.
2. ``segment_fluorescence`` (the whole routine of Fig. 4.4) on a 608 x 608 frame with 10 Chan-Vese
   iterations, both methods. Goal: <= 33 ms (30 fps). The thesis took 0.65 s per image.
3. Accuracy: Dice against the generated ground truth for T/B from 1.5 to 7, both methods.

Run: ``.venv/bin/python benchmarks/segmentation.py``.
"""

from __future__ import annotations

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


def main():
    frame = make_fluorescence_image(5, tb_ratio=3.0)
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
    for method in ("local", "thesis"):
        t = best(lambda: segment_fluorescence(frame.rgb, method=method, max_iter=n_iter), repeat=30)
        print(f"{method:<34} {t[0] * 1e3:8.1f} {t[1] * 1e3:10.1f} {0.65 / t[0]:9.0f}x")

    print("\nDice against ground truth (6 generated frames per T/B; mean / worst)")
    print(f"{'T/B':>5} {'local':>14} {'thesis':>14}")
    for tb in (1.5, 1.8, 2.2, 3.0, 5.0, 7.0):
        frames = [make_fluorescence_image(seed, tb_ratio=tb) for seed in range(6)]
        row = []
        for method in ("local", "thesis"):
            d = [dice(segment_fluorescence(f.rgb, method=method).mask, f.tumor) for f in frames]
            row.append(f"{np.mean(d):.3f} / {np.min(d):.3f}")
        print(f"{tb:5.1f} {row[0]:>14} {row[1]:>14}")


if __name__ == "__main__":
    main()
