"""Calibration from files against OpenCV's own calibration, side by side in one run (issue 28).

Rendered board images of a stereo pair with known intrinsics (640x480, k1, k2, p1, p2; the
right camera 60 mm to the right and turned in by 9 degrees), written to disk as a lab's
recorder would (PNG, two pairs as 16-bit TIFF), for a ChArUco board (9x7 squares of 16 mm,
12 mm markers, 30 poses) and a chessboard (9x6 inner corners of 14 mm, 30 poses, less
tilted since it must be seen whole), three random pose sets each. Each set is calibrated twice:

- ``toolkit.sensors.calibrate_stereo_from_files(left, right, board)``;
- OpenCV by hand, as its tutorial does: ``cv2.imread``, ``CharucoDetector.detectBoard`` (or
  ``findChessboardCorners`` + ``cornerSubPix``), ``cv2.calibrateCamera`` per camera with
  ``CALIB_FIX_K3``; 8-bit files only (``cv2.imread`` reads a 16-bit TIFF to 8 bits by
  cutting it).

Both are judged against the true intrinsics. Goal: focal length within 0.5 %, principal point
within 1 px. Run: ``.venv/bin/python benchmarks/calibration.py``.
"""

from __future__ import annotations

import glob
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from toolkit.geometry import Intrinsics, rigid_transform
from toolkit.sensors import Charuco, Chessboard, calibrate_stereo_from_files
from toolkit.sim.chessboard import write_stereo_board_views

W, H = 640, 480
TRUTH = (Intrinsics(820.0, 818.0, 323.5, 241.2, (-0.11, 0.06, 0.001, -0.0008), W, H),
         Intrinsics(812.0, 811.0, 316.0, 244.5, (-0.09, 0.04, -0.0005, 0.0006), W, H))
R = Rotation.from_rotvec([0.0, np.radians(9.0), 0.0]).as_matrix()
RIGHT_FROM_LEFT = rigid_transform(R, -R @ np.array([60.0, 0.0, 0.0]))


def opencv_by_hand(files, board) -> tuple[Intrinsics, float]:
    """OpenCV's own calibration of one camera, as its tutorials write it."""
    obj, img = [], []
    for f in files:
        grey = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        if isinstance(board, Charuco):
            b = board.board()
            corners, ids, _, _ = cv2.aruco.CharucoDetector(b).detectBoard(grey)
            if ids is None or len(ids) < 6:
                continue
            o, p = b.matchImagePoints(corners, ids)
        else:
            ok, corners = cv2.findChessboardCorners(grey, board.inner_corners)
            if not ok:
                continue
            p = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1),
                                 (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-4))
            nx, ny = board.inner_corners
            o = np.zeros((nx * ny, 3), np.float32)
            o[:, :2] = np.mgrid[0:nx, 0:ny].T.reshape(-1, 2) * board.square_mm
        obj.append(np.asarray(o, np.float32).reshape(-1, 3))
        img.append(np.asarray(p, np.float32).reshape(-1, 1, 2))
    rms, K, D, _, _ = cv2.calibrateCamera(obj, img, (W, H), None, None, flags=cv2.CALIB_FIX_K3)
    return Intrinsics.from_matrix(K, D.ravel()[:4], width=W, height=H), float(rms)


def errors(K: Intrinsics, truth: Intrinsics) -> dict:
    return {"fx %": 100 * (K.fx / truth.fx - 1), "fy %": 100 * (K.fy / truth.fy - 1),
            "cx px": K.cx - truth.cx, "cy px": K.cy - truth.cy}


SETS = ((Charuco((9, 7), 16.0, 12.0), 30, {"tilt_rad": 0.6, "spread_mm": 60.0, "distance_mm": 300.0}),
        (Chessboard((9, 6), 14.0), 30, {"tilt_rad": 0.7, "spread_mm": 35.0}))
SEEDS = (2, 3, 4)


def main() -> pd.DataFrame:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for (board, n, how), seed in ((b, s) for b in SETS for s in SEEDS):
            name = type(board).__name__
            d = Path(tmp) / f"{name}_{seed}"
            d.mkdir()
            lefts, rights = write_stereo_board_views(d, board, *TRUTH, RIGHT_FROM_LEFT, n, seed=seed, deep=(3, 7), **how)
            t0 = time.perf_counter()
            cal = calibrate_stereo_from_files(lefts, rights, board)
            ours_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            theirs = [opencv_by_hand(sorted(glob.glob(str(d / f"{s}_*.png"))), board) for s in "LR"]
            theirs_s = time.perf_counter() - t0
            for k, side in enumerate(("left", "right")):
                ours_K = (cal.left, cal.right)[k]
                rows.append({"board": name, "seed": seed, "camera": side, "by": "calibrate_stereo_from_files",
                             "views": cal.n_views,
                             "rms px": ours_K.rms_px, **errors(ours_K, TRUTH[k]), "s": ours_s})
                K, rms = theirs[k]
                rows.append({"board": name, "seed": seed, "camera": side, "by": "OpenCV by hand (8-bit files)",
                             "views": n - 2, "rms px": rms, **errors(K, TRUTH[k]), "s": theirs_s})
            print(f"{name}, poses seed {seed}: {cal.n_views} pairs kept of {n}, rejected: {[r[3] for r in cal.rejected] or 'none'}; "
                  f"stereo RMS {cal.rms_px:.3f} px; baseline {cal.baseline_mm:.2f} mm (true 60.00)")
    df = pd.DataFrame(rows)
    print(df.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    worst = df.assign(**{c: df[c].abs() for c in ("fx %", "fy %", "cx px", "cy px")}).groupby(["board", "by"]).agg(
        {"fx %": "max", "fy %": "max", "cx px": "max", "cy px": "max", "rms px": "max", "s": "median"})
    print(f"\nworst over {len(SEEDS)} pose sets and both cameras (time: median per set):")
    print(worst.to_string(float_format=lambda v: f"{v:.3f}"))
    ours = df[df["by"] == "calibrate_stereo_from_files"]
    ok = (ours[["fx %", "fy %"]].abs().max().max() <= 0.5) and (ours[["cx px", "cy px"]].abs().max().max() <= 1.0)
    print(f"goal (focal within 0.5 %, principal point within 1 px) met by calibrate_stereo_from_files: {ok}; "
          "the time includes reading the files and the stereo calibration, which OpenCV by hand does not do")
    return df


if __name__ == "__main__":
    main()
