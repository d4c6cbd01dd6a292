"""Stereo calibration of the webcam pair and its registration to the world (thesis §5.2.2).

The lab calibrated the pair with a chessboard of known squares, imaged from several angles:
each camera's intrinsics, then the right camera's pose relative to the left
(``cv2.stereoCalibrate``) and the rectification that puts matching points on one image row.
The tracker triangulates in the left camera's frame. To act on the world it needs
``world_from_stereo``: here a chessboard laid at a known place on the phantom holder (its rim
plane) is triangulated corner by corner and fitted rigidly to where the corners are known to
be. That uses nothing the robot reports, whose 1-2 mm of error is the thing the tracker is
there to remove.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from .._validate import as_positive_float, as_transform
from ..geometry import Intrinsics, fit_rigid, rigid_transform
from ..imaging.calibration import chessboard_points, find_chessboard

__all__ = ["StereoCalibration", "calibrate_stereo", "register_to_world"]


@dataclass(frozen=True, eq=False)
class StereoCalibration:
    """Both webcams' intrinsics, the pair's geometry and its rectification.

    Attributes
    ----------
    left, right : Intrinsics
    right_from_left : (4, 4) ndarray
        Maps left-camera coordinates into the right camera's frame [mm].
    R1, R2, P1, P2, Q : ndarray
        ``cv2.stereoRectify``'s rectifying rotations, projections and disparity-to-depth map.
    rms_px : float
        RMS reprojection error of the stereo calibration [px].
    n_views : int
        Image pairs in which the board was found in both cameras.
    per_view_px : tuple of (float, float)
        Each kept pair's RMS reprojection error, left and right [px] (from files:
        :func:`toolkit.sensors.calibrate_stereo_from_files`).
    rejected : tuple of (int, str, str, str)
        Each pair left out: its number, the two files, and why.
    views : tuple of (str, str)
        The files of the pairs kept.
    world_from_stereo : (4, 4) ndarray or None
        The left camera's frame in the world, once registered (:func:`register_to_world`);
        saved with the rest by :meth:`to_dict`.
    """

    left: Intrinsics
    right: Intrinsics
    right_from_left: np.ndarray
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    rms_px: float
    n_views: int = 0
    per_view_px: tuple = ()
    rejected: tuple = ()
    views: tuple = ()
    world_from_stereo: np.ndarray | None = None

    def __post_init__(self):
        if self.world_from_stereo is not None:
            object.__setattr__(self, "world_from_stereo", as_transform(self.world_from_stereo, "world_from_stereo"))

    def registered(self, world_from_stereo) -> "StereoCalibration":
        """The same calibration with its ``world_from_stereo`` (from :func:`register_to_world`)."""
        return replace(self, world_from_stereo=as_transform(world_from_stereo, "world_from_stereo"))

    @property
    def baseline_mm(self) -> float:
        return float(np.linalg.norm(self.right_from_left[:3, 3]))

    @property
    def size(self) -> tuple[int, int]:
        return (self.left.width, self.left.height)

    def rectify(self, pixels, camera: str) -> np.ndarray:
        """Pixels (N, 2) of the ``"left"`` or ``"right"`` image in the rectified frame."""
        K, R, P = (self.left, self.R1, self.P1) if camera == "left" else (self.right, self.R2, self.P2)
        pts = np.asarray(pixels, np.float64).reshape(-1, 1, 2)
        if len(pts) == 0:
            return np.zeros((0, 2))
        return cv2.undistortPoints(pts, K.matrix, K.dist_coeffs, R=R, P=P).reshape(-1, 2)

    def triangulate(self, left_px, right_px) -> np.ndarray:
        """3D points (N, 3) in the left camera's frame [mm] from matching pixels of both images."""
        a = self.rectify(left_px, "left")
        b = self.rectify(right_px, "right")
        if len(a) != len(b):
            raise ValueError(f"left_px and right_px must match row for row, got {len(a)} and {len(b)}")
        if len(a) == 0:
            return np.zeros((0, 3))
        X = cv2.triangulatePoints(self.P1, self.P2, a.T, b.T)
        rect = (X[:3] / X[3]).T  # in the rectified left frame
        return rect @ self.R1  # R1 maps left camera -> rectified: undo it

    def to_dict(self) -> dict:
        return {"left": self.left.to_dict(), "right": self.right.to_dict(),
                "right_from_left": self.right_from_left.tolist(), "R1": self.R1.tolist(), "R2": self.R2.tolist(),
                "P1": self.P1.tolist(), "P2": self.P2.tolist(), "Q": self.Q.tolist(), "rms_px": self.rms_px,
                "n_views": self.n_views, "per_view_px": [list(v) for v in self.per_view_px],
                "rejected": [list(r) for r in self.rejected], "views": [list(v) for v in self.views],
                "world_from_stereo": None if self.world_from_stereo is None else self.world_from_stereo.tolist()}

    @classmethod
    def from_dict(cls, data: dict) -> "StereoCalibration":
        try:
            wfs = data.get("world_from_stereo")
            return cls(Intrinsics.from_dict(data["left"]), Intrinsics.from_dict(data["right"]),
                       as_transform(data["right_from_left"], "right_from_left"),
                       *(np.asarray(data[k], float) for k in ("R1", "R2", "P1", "P2", "Q")),
                       float(data["rms_px"]), int(data.get("n_views", 0)),
                       tuple(tuple(float(x) for x in v) for v in data.get("per_view_px", ())),
                       tuple((int(r[0]), str(r[1]), str(r[2]), str(r[3])) for r in data.get("rejected", ())),
                       tuple(tuple(str(x) for x in v) for v in data.get("views", ())),
                       None if wfs is None else as_transform(wfs, "world_from_stereo"))
        except (KeyError, TypeError, IndexError) as exc:
            raise ValueError(f"data must hold a StereoCalibration's fields, got a bad or missing {exc}") from None


def _pattern(pattern_size) -> tuple[int, int]:
    try:
        nx, ny = (int(v) for v in pattern_size)
    except (TypeError, ValueError):
        raise ValueError(f"pattern_size must be two ints (inner corners), got {pattern_size!r}") from None
    if nx < 2 or ny < 2:
        raise ValueError(f"pattern_size must be at least (2, 2) inner corners, got {pattern_size!r}")
    return nx, ny


def calibrate_stereo(left_images, right_images, pattern_size, square_mm) -> StereoCalibration:
    """Calibrate the webcam pair from chessboard views taken by both cameras at once.

    Parameters
    ----------
    left_images, right_images : sequences of (H, W[, 3]) uint8 images
        The same board poses, seen by the left and the right camera.
    pattern_size : (int, int)
        Inner corners, as OpenCV counts them.
    square_mm : float
        Side of a square [mm].

    Returns
    -------
    StereoCalibration
        Intrinsics with ``k1, k2, p1, p2`` distortion (``k3`` fixed at 0, as for the SFE), the
        pair's geometry refined jointly with them, and the rectification.

    Raises
    ------
    ValueError
        When the board is found in both images of fewer than 3 pairs, or the lists differ.
    """
    nx, ny = _pattern(pattern_size)
    sq = as_positive_float(square_mm, "square_mm")
    lefts, rights = list(left_images), list(right_images)
    if len(lefts) != len(rights):
        raise ValueError(f"left_images and right_images must pair up, got {len(lefts)} and {len(rights)}")
    objp = chessboard_points((nx, ny), sq).astype(np.float32)
    obj, pl, pr, size = [], [], [], None
    for i, (a, b) in enumerate(zip(lefts, rights)):
        a, b = getattr(a, "image", a), getattr(b, "image", b)
        shape = np.asarray(a).shape[:2][::-1]
        if size is None:
            size = shape
        elif shape != size or np.asarray(b).shape[:2][::-1] != size:
            raise ValueError(f"images must all have one size, got {size} and {shape} (pair {i})")
        ca, cb = find_chessboard(a, (nx, ny)), find_chessboard(b, (nx, ny))
        if ca is not None and cb is not None:
            obj.append(objp)
            pl.append(ca.astype(np.float32).reshape(-1, 1, 2))
            pr.append(cb.astype(np.float32).reshape(-1, 1, 2))
    if len(obj) < 3:
        raise ValueError(f"the {nx}x{ny} chessboard was found in both images of {len(obj)} of {len(lefts)} "
                         f"pairs; need at least 3")
    flags = cv2.CALIB_FIX_K3
    _, K1, D1, _, _ = cv2.calibrateCamera(obj, pl, size, None, None, flags=flags)
    _, K2, D2, _, _ = cv2.calibrateCamera(obj, pr, size, None, None, flags=flags)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-9)
    rms, K1, D1, K2, D2, R, T, _, _ = cv2.stereoCalibrate(obj, pl, pr, K1, D1, K2, D2, size, criteria=crit,
                                                          flags=flags | cv2.CALIB_USE_INTRINSIC_GUESS)
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(K1, D1, K2, D2, size, R, T, flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
    w, h = size
    left = Intrinsics.from_matrix(K1, D1.ravel()[:4], width=w, height=h)
    right = Intrinsics.from_matrix(K2, D2.ravel()[:4], width=w, height=h)
    return StereoCalibration(left, right, rigid_transform(_orthonormal(R), T.ravel()), R1, R2, P1, P2, Q,
                             float(rms), len(obj))


def _orthonormal(R) -> np.ndarray:
    U, _, Vt = np.linalg.svd(np.asarray(R, float))
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def register_to_world(calibration: StereoCalibration, left_image, right_image, pattern_size, square_mm,
                      world_from_board) -> tuple[np.ndarray, float]:
    """(``world_from_stereo``, RMS fit residual [mm]) from a chessboard at a known place.

    The board's inner corners are found in both images, triangulated in the left camera's
    frame and fitted rigidly to their known world positions: ``world_from_board`` applied to
    :func:`~toolkit.imaging.calibration.chessboard_points`, so its origin is the board's first
    inner corner, its x axis runs along the corner rows, and its z axis faces the cameras.
    """
    if not isinstance(calibration, StereoCalibration):
        raise TypeError(f"calibration must be a StereoCalibration, got {type(calibration).__name__}")
    nx, ny = _pattern(pattern_size)
    sq = as_positive_float(square_mm, "square_mm")
    T_wb = as_transform(world_from_board, "world_from_board")
    ca, cb = find_chessboard(getattr(left_image, "image", left_image), (nx, ny)), \
        find_chessboard(getattr(right_image, "image", right_image), (nx, ny))
    if ca is None or cb is None:
        missing = " and ".join(n for n, c in (("left", ca), ("right", cb)) if c is None)
        raise ValueError(f"the {nx}x{ny} registration board was not found in the {missing} image")
    X = calibration.triangulate(ca, cb)
    world = chessboard_points((nx, ny), sq) @ T_wb[:3, :3].T + T_wb[:3, 3]
    return fit_rigid(X, world)

