"""SFE path correction (thesis §5.3.2, Figs. 5.8-5.10): keep each via-point on the tumor the SFE sees.

The 3D model can be a little too large, and tissue can shift. Before each motion the
fluorescence frame is segmented; a target that projects outside the visible tumor is pulled
to the tumor's edge, in three steps (Fig. 5.9):

1. project the 3D target into the frame (pinhole model, eq. 4.16);
2. take the centroid of the visible tumor;
3. binary-search the tumor's edge on the line from the centroid to the target's pixel, and
   back-project that pixel at the target's depth.

The target is changed only when enough tumor is visible and the target lies outside it, in
the frame: a target the SFE cannot see is left alone, never pulled towards what it can.
"""

from __future__ import annotations

import numpy as np

from .._validate import as_points, as_positive_float
from ..geometry import project_points

__all__ = ["correct_target"]


def _mask(segmentation) -> np.ndarray:
    m = getattr(segmentation, "mask", segmentation)
    m = np.asarray(m)
    if m.ndim != 2:
        raise ValueError(f"segmentation must be an (H, W) mask (or have one as .mask), got shape {m.shape}")
    return m.astype(bool)


def correct_target(target_world, frame, segmentation, *, min_tumor_px: int = 400, steps: int = 24) -> np.ndarray:
    """The via-point ``target_world`` moved onto the visible tumor, or unchanged.

    Parameters
    ----------
    target_world : (3,) array_like
        The planned via-point [mm].
    frame : Frame
        The fluorescence frame, with the SFE pose it was taken from (tracked or believed)
        and its intrinsics.
    segmentation : (H, W) bool array, or anything with ``mask``
        Tumor pixels of ``frame``.
    min_tumor_px : int
        Correct only when at least this many tumor pixels are visible (a significant amount).
    steps : int
        Bisection steps along the line (24 reach far below a pixel).

    Returns
    -------
    (3,) ndarray
        The corrected target: at the same depth along the SFE's optical axis as the old one.
        Unchanged when fewer than ``min_tumor_px`` tumor pixels are visible, when the target
        is behind the SFE or outside the frame, or when it already projects onto tumor.
    """
    p = as_points(np.atleast_2d(np.asarray(target_world, float)), "target_world", dim=3)[0]
    mask = _mask(segmentation)
    T = np.asarray(frame.world_from_camera, float)
    K = frame.intrinsics
    if mask.shape != np.asarray(frame.image).shape[:2]:
        raise ValueError(f"segmentation must match the frame's size {np.asarray(frame.image).shape[:2]}, got {mask.shape}")
    as_positive_float(min_tumor_px, "min_tumor_px")
    h, w = mask.shape
    if np.count_nonzero(mask) < min_tumor_px:
        return p.copy()
    cam = (p - T[:3, 3]) @ T[:3, :3]
    if cam[2] <= 0:
        return p.copy()  # behind the SFE
    uv = project_points(p[None], T, K, distort=False)[0]

    def inside(q) -> bool:
        c, r = int(round(q[0])), int(round(q[1]))
        return 0 <= r < h and 0 <= c < w and bool(mask[r, c])

    if not (0 <= uv[0] <= w - 1 and 0 <= uv[1] <= h - 1):
        return p.copy()  # out of view: nothing to say about it
    if inside(uv):
        return p.copy()
    rows, cols = np.nonzero(mask)
    centroid = np.array([cols.mean(), rows.mean()])
    if not inside(centroid):  # a crescent: start from the tumor pixel nearest the centroid
        k = int(np.argmin((cols - centroid[0]) ** 2 + (rows - centroid[1]) ** 2))
        centroid = np.array([cols[k], rows[k]], float)
    lo, hi = 0.0, 1.0  # lo inside, hi outside
    for _ in range(int(steps)):
        mid = 0.5 * (lo + hi)
        if inside(centroid + mid * (uv - centroid)):
            lo = mid
        else:
            hi = mid
    edge = centroid + lo * (uv - centroid)
    xn = np.array([(edge[0] - K.cx) / K.fx, (edge[1] - K.cy) / K.fy, 1.0])
    return T[:3, :3] @ (cam[2] * xn) + T[:3, 3]
