"""Chessboard targets for calibration: OpenCV must recover the cameras that imaged them."""

import cv2
import numpy as np
import pytest

from toolkit.geometry import look_at, project_points, rigid_transform, rotation_about
from toolkit.sim.chessboard import Chessboard, render_chessboard
from toolkit.sim.sfe import SfeOptics

BOARD = Chessboard((10, 7), 1.0)


def views(n=14, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        R = rotation_about([rng.uniform(-1, 1), rng.uniform(-1, 1), 0.2], rng.uniform(0.15, 0.55))
        yield rigid_transform(R, [-5.0, -3.5, 0.0]), look_at([rng.uniform(-2, 2), rng.uniform(-2, 2), 9.0], [0, 0, 0])


def detect(img):
    ok, corners = cv2.findChessboardCorners(img, BOARD.pattern_size)
    if not ok:
        return None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-4)
    return cv2.cornerSubPix(img, corners, (5, 5), (-1, -1), crit)


def test_corners_land_where_the_pinhole_model_puts_them():
    optics = SfeOptics()
    T_b, T_c = next(iter(views()))
    img = render_chessboard(BOARD, T_b, T_c, optics.intrinsics)
    corners = detect(img)
    assert corners is not None
    world = (T_b[:3, :3] @ BOARD.inner_corners().T).T + T_b[:3, 3]
    expect = project_points(world, T_c, optics.intrinsics)
    found = corners.reshape(-1, 2)
    # OpenCV may list the corners from either end: match each to its nearest
    d = np.linalg.norm(expect[:, None, :] - found[None, :, :], axis=2)
    assert d.min(axis=1).mean() < 0.12 and d.min(axis=1).max() < 0.4  # pixels
    assert len(set(d.argmin(axis=1))) == len(expect)


def test_calibration_recovers_the_sfe_raw_optics():
    """Section 5.2.1 step 4: calibrate on the cropped, de-rotated, still distorted frames."""
    optics = SfeOptics()
    obj, img_pts = [], []
    for T_b, T_c in views():
        img = render_chessboard(BOARD, T_b, T_c, optics.intrinsics, rays=optics.distorted_rays, supersample=2)
        corners = detect(img)
        if corners is not None:
            obj.append(BOARD.inner_corners().astype(np.float32))
            img_pts.append(corners)
    assert len(obj) >= 6
    rms, K, D, _, _ = cv2.calibrateCamera(obj, img_pts, (600, 600), None, None,
                                          flags=cv2.CALIB_FIX_K3)
    assert rms < 0.3
    assert K[0, 0] == pytest.approx(optics.fx, rel=0.01)
    assert K[0, 2] == pytest.approx(optics.cx, abs=2.0)
    assert D.ravel()[0] == pytest.approx(optics.distortion[0], abs=0.03)  # k1


def test_board_geometry():
    assert BOARD.pattern_size == (9, 6)
    corners = BOARD.inner_corners()
    assert corners.shape == (54, 3) and corners[0].tolist() == [1.0, 1.0, 0.0] and corners[1].tolist() == [2.0, 1.0, 0.0]
