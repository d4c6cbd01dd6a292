"""A chessboard calibration target that any simulated camera can image (thesis sections 5.2.1, 5.2.2).

The lab calibrated the SFE and the stereo webcams with a chessboard of known square size,
imaged from several angles. Here every pixel's ray meets the board's plane, and the square
there decides the colour. Supersampling anti-aliases the edges. The same rays that make the
SFE's raw frames (distortion, rotation) can be used, so a calibration recovers the raw optics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import as_transform
from ..geometry import Intrinsics
from .render import camera_rays

__all__ = ["Chessboard", "render_chessboard"]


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
        base = camera_rays(intrinsics, w, h).astype(np.float64)
    else:
        base = np.asarray(rays, np.float64)
        h, w = base.shape[:2]
    # camera pose in the board frame
    board_from_camera = np.linalg.inv(T_b) @ T_c
    R, o = board_from_camera[:3, :3], board_from_camera[:3, 3]
    acc = np.zeros((h, w))
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    fx, fy = intrinsics.fx, intrinsics.fy
    for du in offsets:
        for dv in offsets:
            d = base.copy()
            d[..., 0] += du / fx  # sub-pixel shift (small-angle: exact for the ideal camera)
            d[..., 1] += dv / fy
            d = d @ R.T
            with np.errstate(divide="ignore", invalid="ignore"):
                t = -o[2] / d[..., 2]
                x = o[0] + t * d[..., 0]
                y = o[1] + t * d[..., 1]
            sq = board.square_mm
            cols, rows = board.squares
            m = board.margin_squares * sq
            on_board = (t > 0) & (x >= -m) & (x <= cols * sq + m) & (y >= -m) & (y <= rows * sq + m)
            in_squares = (x >= 0) & (x < cols * sq) & (y >= 0) & (y < rows * sq)
            parity = (np.floor(x / sq) + np.floor(y / sq)) % 2 == 0
            value = np.where(on_board, np.where(in_squares & parity, 20.0, 235.0), float(background))
            acc += np.where(np.isfinite(value), value, background)
    return np.clip(acc / supersample**2, 0, 255).astype(np.uint8)
