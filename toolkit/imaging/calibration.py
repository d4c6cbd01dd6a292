"""Camera calibration from chessboard images (thesis section 5.2.1 step 4, section 5.2.2)."""

from __future__ import annotations

import cv2
import numpy as np

from .._validate import as_positive_float
from ..geometry import Intrinsics

__all__ = ["calibrate_camera", "find_chessboard", "chessboard_points", "grey8"]


def calibrate_camera(chessboard_images, pattern_size, square_mm) -> Intrinsics:
    """Intrinsics (with up to 4th-order distortion: k1, k2, p1, p2) from chessboard images.

    Parameters
    ----------
    chessboard_images : sequence of (H, W[, 3]) uint8 or uint16 arrays
        Views of one board from different angles (at least 3 in which it is found); 16-bit
        views are stretched to 8 bits for the corner search.
    pattern_size : (int, int)
        Inner corners per row and column, as OpenCV counts them.
    square_mm : float
        Side of a square [mm].

    Returns
    -------
    Intrinsics
        With ``width`` and ``height`` of the images, and the calibration's RMS reprojection
        error as ``rms_px``. Raises ``ValueError`` when the board is found in fewer than 3 images.
    """
    try:
        nx, ny = (int(v) for v in pattern_size)
    except (TypeError, ValueError):
        raise ValueError(f"pattern_size must be two ints (inner corners), got {pattern_size!r}") from None
    sq = as_positive_float(square_mm, "square_mm")
    images = list(chessboard_images)
    if not images:
        raise ValueError("chessboard_images must hold at least 3 images, got none")
    objp = chessboard_points((nx, ny), sq).astype(np.float32)
    obj, img_pts, size = [], [], None
    for i, image in enumerate(images):
        img = grey8(image, f"chessboard_images[{i}]")
        if size is None:
            size = img.shape[::-1]
        elif img.shape[::-1] != size:
            raise ValueError(f"chessboard_images must all have one size, got {size} and {img.shape[::-1]}")
        corners = find_chessboard(img, (nx, ny))
        if corners is not None:
            obj.append(objp)
            img_pts.append(corners.astype(np.float32).reshape(-1, 1, 2))
    if len(obj) < 3:
        raise ValueError(f"the {nx}x{ny} chessboard was found in {len(obj)} of {len(images)} images; need at least 3")
    rms, K, D, _, _ = cv2.calibrateCamera(obj, img_pts, size, None, None, flags=cv2.CALIB_FIX_K3)
    return Intrinsics.from_matrix(K, D.ravel()[:4], width=size[0], height=size[1], rms_px=float(rms))


def chessboard_points(pattern_size, square_mm) -> np.ndarray:
    """The board's inner corners (N, 3) in its own frame (z = 0), in OpenCV's order (row by row).

    Examples
    --------
    >>> chessboard_points((3, 2), 2.0)[:4].tolist()
    [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, 2.0, 0.0]]
    """
    nx, ny = (int(v) for v in pattern_size)
    objp = np.zeros((nx * ny, 3))
    objp[:, :2] = np.mgrid[0:nx, 0:ny].T.reshape(-1, 2) * float(square_mm)
    return objp


def grey8(image, name: str = "image") -> np.ndarray:
    """``image`` as the 8-bit grey image the corner and marker detectors take.

    Grey or RGB, 8 or 16 bit; a 16-bit image is stretched linearly between its 0.1 and 99.9
    percentiles (a 12-bit sensor stored in 16 bits would otherwise look black). Anything else
    (RGBA, float, more channels) is refused with ``name`` in the message.
    """
    img = np.asarray(getattr(image, "image", image))
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    if img.ndim != 2 or img.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"{name} must be a grey or RGB image, 8 or 16 bit, got {img.dtype} {img.shape}"
                         + (" (RGBA: drop the alpha channel)" if img.ndim == 3 and img.shape[2] == 4 else ""))
    if img.dtype == np.uint16:
        lo, hi = np.percentile(img, [0.1, 99.9])
        scale = 255.0 / max(hi - lo, 1.0)
        img = np.clip((img.astype(np.float32) - lo) * scale, 0, 255).astype(np.uint8)
    return img


def find_chessboard(image, pattern_size) -> np.ndarray | None:
    """The board's inner corners (N, 2) [px] to sub-pixel accuracy, or None when it is not found.

    OpenCV may number the corners from any end. Two rules make every view (and both cameras
    of a pair) number them alike. The order is right-handed as seen (rows run along the
    board's x, columns along its y, and its z = x cross y faces the camera), which is the
    frame :func:`chessboard_points` describes. On a board with an even number of squares along
    one side, the two outer corner squares differ in colour, and the order starts at the dark
    one. A board with odd squares both ways looks the same turned by 180 degrees, and its
    order stays ambiguous.
    """
    img = grey8(image, "image")
    nx, ny = (int(v) for v in pattern_size)
    ok, corners = cv2.findChessboardCorners(img, (nx, ny))
    if not ok:
        return None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-4)
    c = cv2.cornerSubPix(img, corners, (5, 5), (-1, -1), crit).reshape(-1, 2).astype(np.float64)
    a, b = c[1] - c[0], c[nx] - c[0]
    if a[0] * b[1] - a[1] * b[0] > 0:  # (u right, v down): a board facing the camera turns negative
        c = c.reshape(ny, nx, 2)[:, ::-1].reshape(-1, 2).copy()
    # the centres of the two outer corner squares, one diagonal step beyond the first and last corners
    first = c[0] + 0.5 * (c[0] - c[nx + 1])
    last = c[-1] + 0.5 * (c[-1] - c[-nx - 2])
    h, w = img.shape

    def grey_at(p):
        u, v = int(np.clip(round(p[0]), 0, w - 1)), int(np.clip(round(p[1]), 0, h - 1))
        return float(img[max(0, v - 1):v + 2, max(0, u - 1):u + 2].mean())

    if grey_at(first) > grey_at(last) + 30:
        c = c[::-1].copy()
    return c
