"""Camera calibration from chessboard images (thesis section 5.2.1 step 4, section 5.2.2)."""

from __future__ import annotations

import cv2
import numpy as np

from .._validate import as_positive_float
from ..geometry import Intrinsics

__all__ = ["calibrate_camera"]


def calibrate_camera(chessboard_images, pattern_size, square_mm) -> Intrinsics:
    """Intrinsics (with up to 4th-order distortion: k1, k2, p1, p2) from chessboard images.

    Parameters
    ----------
    chessboard_images : sequence of (H, W[, 3]) uint8 arrays
        Views of one board from different angles (at least 3 in which it is found).
    pattern_size : (int, int)
        Inner corners per row and column, as OpenCV counts them.
    square_mm : float
        Side of a square [mm].

    Returns
    -------
    Intrinsics
        With ``width`` and ``height`` of the images. Raises ``ValueError`` when the board is
        found in fewer than 3 images.
    """
    try:
        nx, ny = (int(v) for v in pattern_size)
    except (TypeError, ValueError):
        raise ValueError(f"pattern_size must be two ints (inner corners), got {pattern_size!r}") from None
    sq = as_positive_float(square_mm, "square_mm")
    images = list(chessboard_images)
    if not images:
        raise ValueError("chessboard_images must hold at least 3 images, got none")
    objp = np.zeros((nx * ny, 3), np.float32)
    objp[:, :2] = np.mgrid[0:nx, 0:ny].T.reshape(-1, 2) * sq
    obj, img_pts, size = [], [], None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-4)
    for i, image in enumerate(images):
        img = np.asarray(image)
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        if img.dtype != np.uint8 or img.ndim != 2:
            raise ValueError(f"chessboard_images[{i}] must be a uint8 grey or RGB image, got {img.dtype} {img.shape}")
        if size is None:
            size = img.shape[::-1]
        elif img.shape[::-1] != size:
            raise ValueError(f"chessboard_images must all have one size, got {size} and {img.shape[::-1]}")
        ok, corners = cv2.findChessboardCorners(img, (nx, ny))
        if ok:
            obj.append(objp)
            img_pts.append(cv2.cornerSubPix(img, corners, (5, 5), (-1, -1), crit))
    if len(obj) < 3:
        raise ValueError(f"the {nx}x{ny} chessboard was found in {len(obj)} of {len(images)} images; need at least 3")
    _, K, D, _, _ = cv2.calibrateCamera(obj, img_pts, size, None, None, flags=cv2.CALIB_FIX_K3)
    return Intrinsics.from_matrix(K, D.ravel()[:4], width=size[0], height=size[1])
