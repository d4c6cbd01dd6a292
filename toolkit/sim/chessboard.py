"""A chessboard calibration target that any simulated camera can image (thesis sections 5.2.1, 5.2.2).

The lab calibrated the SFE and the stereo webcams with a chessboard of known square size,
imaged from several angles. Here every pixel's ray meets the board's plane, and the square
there decides the colour. Supersampling anti-aliases the edges. The same rays that make the
SFE's raw frames (distortion, rotation) can be used, so a calibration recovers the raw optics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .._validate import as_transform
from ..geometry import Intrinsics
from .render import camera_rays

__all__ = ["Chessboard", "render_chessboard", "render_printed_board", "distorted_rays", "board_poses",
           "write_stereo_board_views"]


@dataclass(frozen=True)
class Chessboard:
    """A board of ``squares`` (columns, rows) squares of ``square_mm``, in its own frame.

    The board lies in its z = 0 plane, with its corner at the origin and squares along +x and
    +y. OpenCV's ``pattern_size`` is the inner corners: (columns - 1, rows - 1).
    """

    squares: tuple = (10, 7)
    square_mm: float = 1.0
    margin_squares: float = 1.0  # white border around the squares

    @property
    def pattern_size(self) -> tuple[int, int]:
        return (self.squares[0] - 1, self.squares[1] - 1)

    def inner_corners(self) -> np.ndarray:
        """Inner corners (N, 3) in the board frame, in OpenCV's order (row by row)."""
        nx, ny = self.pattern_size
        j, i = np.mgrid[1:ny + 1, 1:nx + 1]
        return np.column_stack([i.ravel() * self.square_mm, j.ravel() * self.square_mm, np.zeros(nx * ny)])


def render_chessboard(board: Chessboard, world_from_board, world_from_camera, intrinsics: Intrinsics, *,
                      width: int | None = None, height: int | None = None, rays: np.ndarray | None = None,
                      supersample: int = 3, background: int = 60) -> np.ndarray:
    """A grey uint8 image of the board seen by a camera (ideal pinhole, or given per-pixel ``rays``)."""
    T_b = as_transform(world_from_board, "world_from_board")
    T_c = as_transform(world_from_camera, "world_from_camera")
    if rays is None:
        w = int(width or intrinsics.width or 600)
        h = int(height or intrinsics.height or 600)
        base = camera_rays(intrinsics, w, h)
    else:
        base = np.asarray(rays)
    board_from_camera = np.linalg.inv(T_b) @ T_c  # the camera's pose in the board frame
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    acc = _cb_render(np.ascontiguousarray(base, np.float64), np.ascontiguousarray(board_from_camera[:3, :3]),
                     np.ascontiguousarray(board_from_camera[:3, 3]), offsets / intrinsics.fx, offsets / intrinsics.fy,
                     float(board.square_mm), int(board.squares[0]), int(board.squares[1]),
                     float(board.margin_squares * board.square_mm), float(background))
    return np.clip(acc / supersample**2, 0, 255).astype(np.uint8)


@numba.njit(parallel=True, cache=True)
def _cb_render(base, R, o, du, dv, sq, cols, rows, m, background):
    """The sum over the sub-pixel rays of each pixel of the board's grey where the ray meets its
    z = 0 plane (20 on dark squares, 235 on light ones and the border, ``background`` off it)."""
    h, w = base.shape[0], base.shape[1]
    acc = np.zeros((h, w))
    for i in numba.prange(h):
        for j in range(w):
            total = 0.0
            for a in range(du.size):
                for b in range(dv.size):
                    x0 = base[i, j, 0] + du[a]
                    x1 = base[i, j, 1] + dv[b]
                    x2 = base[i, j, 2]
                    d0 = x0 * R[0, 0] + x1 * R[0, 1] + x2 * R[0, 2]
                    d1 = x0 * R[1, 0] + x1 * R[1, 1] + x2 * R[1, 2]
                    d2 = x0 * R[2, 0] + x1 * R[2, 1] + x2 * R[2, 2]
                    value = background
                    if d2 != 0.0:
                        t = -o[2] / d2
                        x, y = o[0] + t * d0, o[1] + t * d1
                        if t > 0 and -m <= x <= cols * sq + m and -m <= y <= rows * sq + m:
                            value = 235.0
                            if 0 <= x < cols * sq and 0 <= y < rows * sq and \
                                    (np.floor(x / sq) + np.floor(y / sq)) % 2 == 0:
                                value = 20.0
                    total += value
            acc[i, j] = total
    return acc


def _board_plane(world_from_board, world_from_camera, intrinsics: Intrinsics, width, height, rays, supersample: int):
    """For each of ``supersample``² sub-pixel offsets: (t, x, y) per pixel, where its ray meets
    the board's z = 0 plane (x, y in the board frame [mm]; t > 0 in front of the camera)."""
    T_b = as_transform(world_from_board, "world_from_board")
    T_c = as_transform(world_from_camera, "world_from_camera")
    if rays is None:
        w = int(width or intrinsics.width or 600)
        h = int(height or intrinsics.height or 600)
        base = camera_rays(intrinsics, w, h).astype(np.float64)
    else:
        base = np.asarray(rays, np.float64)
    board_from_camera = np.linalg.inv(T_b) @ T_c  # the camera's pose in the board frame
    R, o = board_from_camera[:3, :3], board_from_camera[:3, 3]
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    for du in offsets:
        for dv in offsets:
            d = base.copy()
            d[..., 0] += du / intrinsics.fx  # sub-pixel shift (small-angle: exact for the ideal camera)
            d[..., 1] += dv / intrinsics.fy
            d = d @ R.T
            with np.errstate(divide="ignore", invalid="ignore"):
                t = -o[2] / d[..., 2]
                yield t, o[0] + t * d[..., 0], o[1] + t * d[..., 1]

def distorted_rays(intrinsics: Intrinsics, width: int, height: int) -> np.ndarray:
    """Each pixel's ray (H, W, 3), z = 1, for a camera *with* its distortion: the ideal rays
    of the undistorted pixel positions (``cv2.undistortPoints``), so a board rendered through
    them looks as that camera would see it."""
    import cv2

    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pix = np.column_stack([u.ravel(), v.ravel()]).reshape(-1, 1, 2)
    if intrinsics.distortion:
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 60, 1e-12)
        xy = cv2.undistortPoints(pix, intrinsics.matrix, intrinsics.dist_coeffs, R=None, P=None,
                                 criteria=crit).reshape(-1, 2)
    else:
        xy = np.column_stack([(pix[:, 0, 0] - intrinsics.cx) / intrinsics.fx, (pix[:, 0, 1] - intrinsics.cy) / intrinsics.fy])
    return np.dstack([xy[:, 0].reshape(height, width), xy[:, 1].reshape(height, width), np.ones((height, width))])


def render_printed_board(texture: np.ndarray, px_per_mm: float, world_from_board, world_from_camera,
                         intrinsics: Intrinsics, *, width: int | None = None, height: int | None = None,
                         rays: np.ndarray | None = None, supersample: int = 3, background: int = 60) -> np.ndarray:
    """A grey uint8 image of a printed board (a ChArUco board's ``image()``, say) lying in the
    board frame's z = 0 plane, pixel (i, j) of ``texture`` covering board points
    ([j, j + 1) / px_per_mm, [i, i + 1) / px_per_mm), seen by a camera (ideal pinhole, or the
    given per-pixel ``rays``, e.g. :func:`distorted_rays`). Supersampled, bilinear in the print."""
    import cv2

    tex = np.asarray(texture, np.float32)
    s = float(px_per_mm)
    acc = None
    for t, x, y in _board_plane(world_from_board, world_from_camera, intrinsics, width, height, rays, supersample):
        if acc is None:
            acc = np.zeros(t.shape)
        mx, my = x * s - 0.5, y * s - 0.5
        bad = ~(np.isfinite(mx) & np.isfinite(my) & (t > 0))
        mx = np.where(bad, -10.0, mx).astype(np.float32)
        my = np.where(bad, -10.0, my).astype(np.float32)
        acc += cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=float(background))
    return np.clip(acc / supersample**2, 0, 255).astype(np.uint8)


def board_poses(n: int, *, distance_mm: float, spread_mm: float, tilt_rad: float = 0.45, seed: int = 0,
                facing_camera: bool = False) -> list:
    """``n`` random poses (4, 4) of a board in front of a camera at the origin looking down +z
    (OpenCV's frame), its centre ``distance_mm`` away within ``spread_mm`` sideways, tilted up to
    ``tilt_rad``. The board's z axis points away from the camera (a print read from the front:
    rows down, columns right), or towards it with ``facing_camera``. The board's corner, not its
    centre, is its origin: callers shift by half its size (``centre_mm``) themselves."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng([int(seed), 47])
    flip = np.diag([1.0, -1.0, -1.0]) if facing_camera else np.eye(3)
    out = []
    for _ in range(int(n)):
        tilt = Rotation.from_rotvec(rng.uniform(-tilt_rad, tilt_rad, 3) * [1.0, 1.0, 0.4]).as_matrix()
        p = np.array([*rng.uniform(-spread_mm, spread_mm, 2), distance_mm + rng.uniform(-0.2, 0.2) * distance_mm])
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = tilt @ flip, p
        out.append(T)
    return out


def write_stereo_board_views(folder, board, left, right, right_from_left, n: int, *, seed: int = 0,
                             deep=(), distance_mm: float = 330.0, px_per_mm: float = 8.0, tilt_rad: float | None = None,
                             spread_mm: float | None = None) -> tuple[list, list]:
    """Render ``n`` poses of a calibration ``board`` seen by a stereo pair with known, distorted
    intrinsics ``left`` and ``right`` (the left camera at the origin, the right one at
    ``right_from_left``), and write them to ``folder`` as a lab's recorder would: ``L_00.png``,
    ``R_00.png``, ... (16-bit TIFF for the pose numbers in ``deep``: a 12-bit camera's frames).

    ``board`` is a printed board with ``image(px_per_mm)`` and ``squares`` (a
    :class:`toolkit.sensors.Charuco`), or a chessboard with ``inner_corners`` and
    ``square_mm`` (:class:`toolkit.sensors.Chessboard`), which must be seen whole, so it is
    held less tilted and nearer the middle by default (``tilt_rad``, ``spread_mm``: see
    :func:`board_poses`). Returns the (left, right) paths."""
    import cv2
    from pathlib import Path

    folder = Path(folder)
    world_from = [np.eye(4), np.linalg.inv(as_transform(right_from_left, "right_from_left"))]
    cams = (left, right)
    rays = [distorted_rays(K, K.width, K.height) for K in cams]
    printed = hasattr(board, "image")
    if printed:
        tex = (20 + board.image(px_per_mm).astype(np.float32) * (215 / 255)).astype(np.uint8)
        size = np.array(board.squares) * board.square_mm
        poses = board_poses(n, distance_mm=distance_mm, spread_mm=spread_mm or 0.21 * distance_mm,
                            tilt_rad=tilt_rad or 0.9, seed=seed)
    else:
        squares = Chessboard(squares=tuple(c + 1 for c in board.inner_corners), square_mm=board.square_mm)
        size = np.array(squares.squares) * board.square_mm
        poses = board_poses(n, distance_mm=distance_mm, spread_mm=spread_mm or 0.12 * distance_mm,
                            tilt_rad=tilt_rad or 0.6, seed=seed, facing_camera=True)
    centre = np.eye(4)
    centre[:2, 3] = -size / 2
    lefts, rights = [], []
    for k, T in enumerate(poses):
        for side, out in ((0, lefts), (1, rights)):
            if printed:
                img = render_printed_board(tex, px_per_mm, T @ centre, world_from[side], cams[side], rays=rays[side],
                                           supersample=2)
            else:
                img = render_chessboard(squares, T @ centre, world_from[side], cams[side], rays=rays[side],
                                        supersample=2)
            name = f"{'LR'[side]}_{k:02d}"
            if k in deep:
                path = folder / f"{name}.tif"
                cv2.imwrite(str(path), img.astype(np.uint16) * 16 + 100)
            else:
                path = folder / f"{name}.png"
                cv2.imwrite(str(path), img)
            out.append(path)
    return lefts, rights
