"""Calibrate the stereo webcams from board images on disk, and say how well it went.

A lab photographs a board with both webcams at once from 10-30 poses, and saves the pairs.
:func:`calibrate_stereo_from_files` reads them (paths or glob patterns, 8 or 16 bit), finds
the board in each, calibrates each camera and then the pair (``cv2.calibrateCamera``,
``cv2.stereoCalibrateExtended``), and returns today's
:class:`~toolkit.control.StereoCalibration` with what a lab needs to trust it:

- ``rms_px``, the pair's RMS reprojection error;
- ``per_view_px``, each kept pair's error, left and right;
- each camera's own ``rms_px`` (its intrinsics are calibrated first from every view it saw
  the board in, a ChArUco view seen by one camera only included; the pair's geometry is then
  fitted with them held, as OpenCV advises);
- ``rejected``, each pair it left out and why: unreadable, another size, the board not found
  (in which camera), too few corners seen by both, or an outlier (its error over
  ``outlier_factor`` times the median, and over 1 px; such pairs are dropped once and the
  pair calibrated again).

Two boards (``board=``):

- :class:`Chessboard` ``(inner_corners, square_mm)``: it must be seen whole in both images;
- :class:`Charuco` ``(squares, square_mm, marker_mm, dictionary=...)``: a chessboard with
  ArUco markers in its white squares (OpenCV's ``aruco`` module), so each corner is known by
  its number, and a view that shows part of the board still counts. Labs prefer it.

``Charuco.image(px_per_mm)`` draws the board to print (or to render, as the tests do).
"""

from __future__ import annotations

import glob
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .._validate import as_positive_float
from ..control.calibration import StereoCalibration, _orthonormal
from ..geometry import Intrinsics, rigid_transform
from ..imaging.calibration import chessboard_points, find_chessboard, grey8
from .images import load_image

__all__ = ["Chessboard", "Charuco", "calibrate_stereo_from_files", "ARUCO_DICTIONARIES"]

ARUCO_DICTIONARIES = tuple(n for n in dir(cv2.aruco) if n.startswith("DICT_"))


def _pair_of_ints(value, name: str, least: int) -> tuple[int, int]:
    try:
        a, b = value
        if any(isinstance(v, bool) or int(v) != v for v in (a, b)):
            raise ValueError
        a, b = int(a), int(b)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be two whole numbers (cols, rows), got {value!r}") from None
    if min(a, b) < least:
        raise ValueError(f"{name} must be at least ({least}, {least}), got {value!r}")
    return a, b


@dataclass(frozen=True)
class Chessboard:
    """A plain chessboard: ``inner_corners`` (cols, rows), as OpenCV counts them, and the side
    of a square [mm]. Its corners number from the first inner corner, as
    :func:`toolkit.imaging.find_chessboard` orders them (with an even number of squares along
    one side, a view and its 180-degree turn are told apart)."""

    inner_corners: tuple
    square_mm: float

    def __post_init__(self):
        object.__setattr__(self, "inner_corners", _pair_of_ints(self.inner_corners, "inner_corners", 2))
        object.__setattr__(self, "square_mm", as_positive_float(self.square_mm, "square_mm"))

    def detect(self, grey: np.ndarray):
        """(ids (N,), image points (N, 2), board points (N, 3)), or a str saying why not."""
        c = find_chessboard(grey, self.inner_corners)
        if c is None:
            return f"the {self.inner_corners[0]}x{self.inner_corners[1]} chessboard was not found"
        return np.arange(len(c)), c, chessboard_points(self.inner_corners, self.square_mm)


@dataclass(frozen=True)
class Charuco:
    """A ChArUco board of ``squares`` (cols, rows), squares of ``square_mm`` with markers of
    ``marker_mm`` from OpenCV's ``dictionary`` (default ``"DICT_5X5_100"``). A view needs
    ``min_corners`` corners (default 6) seen by both cameras."""

    squares: tuple
    square_mm: float
    marker_mm: float
    dictionary: str = "DICT_5X5_100"
    min_corners: int = 6

    def __post_init__(self):
        object.__setattr__(self, "squares", _pair_of_ints(self.squares, "squares", 3))
        object.__setattr__(self, "square_mm", as_positive_float(self.square_mm, "square_mm"))
        object.__setattr__(self, "marker_mm", as_positive_float(self.marker_mm, "marker_mm"))
        if self.marker_mm >= self.square_mm:
            raise ValueError(f"marker_mm must be smaller than square_mm ({self.square_mm}), got {self.marker_mm}")
        if self.dictionary not in ARUCO_DICTIONARIES:
            raise ValueError(f"dictionary must be one of OpenCV's aruco dictionaries (such as 'DICT_5X5_100', "
                             f"'DICT_4X4_50'), got {self.dictionary!r}")
        cells = self.squares[0] * self.squares[1] // 2
        size = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).bytesList.shape[0]
        if cells > size:
            raise ValueError(f"dictionary {self.dictionary!r} has {size} markers, the {self.squares[0]}x"
                             f"{self.squares[1]} board needs {cells}")
        if int(self.min_corners) < 4:
            raise ValueError(f"min_corners must be at least 4, got {self.min_corners!r}")

    @property
    def inner_corners(self) -> tuple[int, int]:
        return (self.squares[0] - 1, self.squares[1] - 1)

    def board(self):
        """The ``cv2.aruco.CharucoBoard``."""
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(self.squares, self.square_mm, self.marker_mm, d)

    def image(self, px_per_mm: float = 10.0, *, margin_mm: float = 0.0) -> np.ndarray:
        """The board drawn at ``px_per_mm`` (uint8 grey), with a white ``margin_mm`` around it:
        pixel (u, v) is at board point ((u + 0.5) / px_per_mm - margin_mm, ...)."""
        s = as_positive_float(px_per_mm, "px_per_mm")
        m = int(round(margin_mm * s))
        w, h = (int(round(n * self.square_mm * s)) + 2 * m for n in self.squares)
        return self.board().generateImage((w, h), marginSize=m, borderBits=1)

    def detect(self, grey: np.ndarray):
        """(ids (N,), image points (N, 2), board points (N, 3)), or a str saying why not."""
        board = self.board()
        corners, ids, markers, _ = cv2.aruco.CharucoDetector(board).detectBoard(grey)
        if ids is None or len(ids) < self.min_corners:
            n = 0 if ids is None else len(ids)
            return (f"the ChArUco board: {n} corners found ({0 if markers is None else len(markers)} markers), "
                    f"need {self.min_corners}")
        ids = np.asarray(ids).ravel()
        obj = np.asarray(board.getChessboardCorners(), np.float64)[ids]
        xy = obj[:, :2] - obj[:, :2].mean(axis=0)
        if np.linalg.svd(xy, compute_uv=False)[-1] < 0.5 * self.square_mm:
            return f"the ChArUco board: its {len(ids)} corners found lie on one line (a view needs a patch)"
        return ids, np.asarray(corners, np.float64).reshape(-1, 2), obj


def _files(spec, name: str) -> list:
    if isinstance(spec, (str, os.PathLike)):
        text = str(spec)
        files = sorted(glob.glob(text)) if any(ch in text for ch in "*?[") else [text]
        if not files:
            raise FileNotFoundError(f"{name}: no file matches {text!r}")
        return [Path(f) for f in files]
    try:
        files = [Path(p) for p in spec]
    except TypeError:
        raise TypeError(f"{name} must be a glob pattern or a list of paths, got {type(spec).__name__}") from None
    if not files:
        raise ValueError(f"{name} must name at least 3 images, got none")
    return files


def _mono(own, size, flags):
    """One camera's intrinsics from every view in which it saw the board (``cv2.calibrateCamera``)."""
    obj = [o.astype(np.float32) for o, _ in own]
    img = [p.astype(np.float32).reshape(-1, 1, 2) for _, p in own]
    rms, K, D, _, _ = cv2.calibrateCamera(obj, img, size, None, None, flags=flags)
    return K, D, float(rms)


def _stereo_views(views, own, size, flags):
    """(rms, K1, D1, K2, D2, R, T, per-view errors (N, 2), each camera's own RMS) from matched views.

    Each camera is calibrated on its own first, from every view it saw the board in (a ChArUco
    view seen by one camera only still counts there); the pair's geometry is then fitted with
    those intrinsics held (``CALIB_FIX_INTRINSIC``, as OpenCV advises), on the corners both
    cameras saw."""
    K1, D1, rms1 = _mono(own[0], size, flags)
    K2, D2, rms2 = _mono(own[1], size, flags)
    obj = [v["obj"].astype(np.float32) for v in views]
    pl = [v["left"].astype(np.float32).reshape(-1, 1, 2) for v in views]
    pr = [v["right"].astype(np.float32).reshape(-1, 1, 2) for v in views]
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-9)
    R0, T0 = np.eye(3), np.zeros((3, 1))
    out = cv2.stereoCalibrateExtended(obj, pl, pr, K1, D1, K2, D2, size, R0, T0, criteria=crit,
                                      flags=flags | cv2.CALIB_FIX_INTRINSIC)
    rms, K1, D1, K2, D2, R, T = out[:7]
    per_view = np.asarray(out[-1], float).reshape(-1, 2)
    return float(rms), K1, D1, K2, D2, R, T, per_view, (rms1, rms2)


def calibrate_stereo_from_files(left, right, board, *, min_views: int = 3, outlier_factor: float = 3.0,
                                flags: int = cv2.CALIB_FIX_K3) -> StereoCalibration:
    """The webcam pair's :class:`~toolkit.control.StereoCalibration` from board images on disk.

    Parameters
    ----------
    left, right : str, path or sequence of paths
        The two cameras' images (a glob pattern such as ``"calib/left_*.png"``, matched in name
        order, or lists). The n-th left image and the n-th right image are one pose.
    board : Chessboard or Charuco
    min_views : int
        Pairs that must be kept (at least 3).
    outlier_factor : float
        A pair whose error (left or right) is over this times the median, and over 1 px, is
        rejected and the pair calibrated again without it, once.
    flags : int
        ``cv2.calibrateCamera`` flags (default ``CALIB_FIX_K3``: k1, k2, p1, p2).

    Returns
    -------
    StereoCalibration
        With ``rms_px``, ``per_view_px`` and ``rejected`` (see the module notes); its
        intrinsics carry their own ``rms_px``.

    Raises
    ------
    ValueError
        When the lists differ in length, or fewer than ``min_views`` pairs are left; the
        message lists the rejected pairs and why.
    """
    if not isinstance(board, (Chessboard, Charuco)):
        raise TypeError(f"board must be a Chessboard or a Charuco, got {type(board).__name__}")
    lefts, rights = _files(left, "left"), _files(right, "right")
    if len(lefts) != len(rights):
        raise ValueError(f"left and right must pair up image for image, got {len(lefts)} left and "
                         f"{len(rights)} right images")
    if int(min_views) < 3:
        raise ValueError(f"min_views must be at least 3, got {min_views!r}")
    factor = as_positive_float(outlier_factor, "outlier_factor")
    views, rejected, size = [], [], None
    own = ([], [])  # per camera: (pair, image size, board points, image points) wherever it saw the board
    for i, (a, b) in enumerate(zip(lefts, rights)):
        why = None
        try:
            images = [grey8(load_image(p), str(p)) for p in (a, b)]
        except (OSError, ValueError) as exc:
            rejected.append((i, str(a), str(b), f"unreadable: {exc}"))
            continue
        shapes = [img.shape[::-1] for img in images]
        if shapes[0] != shapes[1]:
            why = f"left is {shapes[0][0]}x{shapes[0][1]}, right {shapes[1][0]}x{shapes[1][1]}"
        elif size is not None and shapes[0] != size:
            why = f"{shapes[0][0]}x{shapes[0][1]}, the others {size[0]}x{size[1]}"
        if why is None:
            found = [board.detect(img) for img in images]
            for side, f in enumerate(found):
                if not isinstance(f, str):
                    own[side].append((i, shapes[0], f[2], f[1]))
            missing = [side for side, f in zip(("left", "right"), found) if isinstance(f, str)]
            if missing:
                why = f"{found[0] if 'left' in missing else found[1]} in the {' and '.join(missing)} image"
            else:
                (ia, pa, oa), (ib, pb, _) = found
                common, ka, kb = np.intersect1d(ia, ib, return_indices=True)
                need = board.min_corners if isinstance(board, Charuco) else len(oa)
                if len(common) < need:
                    why = f"{len(common)} corners seen by both cameras, need {need}"
                else:
                    size = size or shapes[0]
                    views.append({"index": i, "files": (str(a), str(b)), "obj": oa[ka], "left": pa[ka],
                                  "right": pb[kb]})
        if why is not None:
            rejected.append((i, str(a), str(b), why))
    if len(views) < min_views:
        listed = "; ".join(f"pair {i}: {why}" for i, _, _, why in rejected[:6])
        raise ValueError(f"the board was usable in {len(views)} of {len(lefts)} image pairs, need {min_views}"
                         + (f" ({listed}{'; ...' if len(rejected) > 6 else ''})" if rejected else ""))
    def mono(side, drop=()):
        return [(o, p) for i, shape, o, p in own[side] if shape == size and i not in drop]

    rms, K1, D1, K2, D2, R, T, per_view, rms_cam = _stereo_views(views, (mono(0), mono(1)), size, flags)
    worst = per_view.max(axis=1)
    limit = max(1.0, factor * float(np.median(worst)))
    out = np.flatnonzero(worst > limit)
    if len(out) and len(views) - len(out) >= min_views:
        for k in out:
            v = views[k]
            rejected.append((v["index"], *v["files"], f"an outlier: {worst[k]:.2f} px, over {limit:.2f} px "
                             f"({factor:g}x the median)"))
        drop = {views[k]["index"] for k in out}
        views = [v for v in views if v["index"] not in drop]
        rms, K1, D1, K2, D2, R, T, per_view, rms_cam = _stereo_views(views, (mono(0, drop), mono(1, drop)), size,
                                                                     flags)
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(K1, D1, K2, D2, size, R, T, flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
    w, h = size
    left_K = Intrinsics.from_matrix(K1, D1.ravel()[:4], width=w, height=h, rms_px=rms_cam[0])
    right_K = Intrinsics.from_matrix(K2, D2.ravel()[:4], width=w, height=h, rms_px=rms_cam[1])
    return StereoCalibration(left_K, right_K, rigid_transform(_orthonormal(R), T.ravel()), R1, R2, P1, P2, Q,
                             rms, len(views), per_view_px=tuple(map(tuple, per_view.tolist())),
                             rejected=tuple(sorted(rejected)), views=tuple(v["files"] for v in views))
