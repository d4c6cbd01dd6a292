"""Dense surface points from neighbouring scan frames: stereo rectified with the refined poses.

Sparse features give a few hundred points per frame pair. But neighbouring scan frames are a
calibrated stereo pair once bundle adjustment has fixed their poses, with a 4 mm baseline at
5-13 mm from the wall. So each side-by-side pair is rectified (``cv2.stereoRectify``) at half
resolution and matched by semi-global block matching (``cv2.StereoSGBM``), with the disparity
search window taken from the sparse points the pair shares. Every valid disparity becomes a
world point. Points from all pairs are then fused on a 0.1 mm grid of the world XY plane: the
median height per cell, after dropping those that disagree with it. That vote across pairs
removes the mismatches any single pair makes.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = []  # internal: see toolkit.reconstruction.reconstruct


def _dn_scaled_K(K: np.ndarray, scale: float) -> np.ndarray:
    Ks = K.copy()
    Ks[0, 0] *= scale
    Ks[1, 1] *= scale
    Ks[0, 2] = (K[0, 2] + 0.5) * scale - 0.5
    Ks[1, 2] = (K[1, 2] + 0.5) * scale - 0.5
    return Ks


def _dn_rectify(T_left_cw, T_right_cw, Ks, size):
    """Rectification of a pair (camera_from_world poses): R1, R2, P1, P2, Q."""
    T = T_right_cw @ np.linalg.inv(T_left_cw)  # right_from_left
    zero = np.zeros(5)
    return cv2.stereoRectify(Ks, zero, Ks, zero, size, T[:3, :3], T[:3, 3].reshape(3, 1),
                             flags=cv2.CALIB_ZERO_DISPARITY, alpha=-1)[:5]


def _dn_pair(grey_l, grey_r, mask_l, mask_r, T_l, T_r, K, sparse_world, *, scale: float, block: int,
             stride: int, margin_px: int):
    """World points, their left-camera pixels (full resolution) and colours from one pair.

    Pairs one above the other are matched on transposed images. Returns None when this order
    makes the second camera the left (or upper) one, or the pair shares too few sparse points
    to bound the disparity search.
    """
    h, w = grey_l.shape
    size = (int(round(w * scale)), int(round(h * scale)))
    Ks = _dn_scaled_K(K, scale)
    R1, R2, P1, P2, Q = _dn_rectify(T_l, T_r, Ks, size)
    vertical = abs(P2[1, 3]) > abs(P2[0, 3])  # one above the other: match along columns
    axis = 1 if vertical else 0
    if P2[axis, 3] > 0:
        return None  # the other order makes this camera the left (or upper) one
    if len(sparse_world) < 8:
        return None
    # disparity window from the shared sparse points
    Xl = sparse_world @ T_l[:3, :3].T + T_l[:3, 3]
    Xr = sparse_world @ T_r[:3, :3].T + T_r[:3, 3]
    ok = (Xl[:, 2] > 0) & (Xr[:, 2] > 0)
    if ok.sum() < 8:
        return None
    ul = (P1[:3, :3] @ (R1 @ Xl[ok].T)).T
    ur = (P2[:3, :3] @ (R1 @ Xl[ok].T)).T + P2[:3, 3]  # P2 takes rectified-left coordinates
    disp = ul[:, axis] / ul[:, 2] - ur[:, axis] / ur[:, 2]
    lo, hi = np.percentile(disp, [1, 99])
    d_min = int(np.floor((lo - 8) / 16.0) * 16)
    n_disp = int(np.ceil((hi + 8 - d_min) / 16.0) * 16)
    if d_min < 0 or n_disp <= 0 or n_disp > 512:
        return None

    maps_l = cv2.initUndistortRectifyMap(Ks, np.zeros(5), R1, P1, size, cv2.CV_32FC1)
    maps_r = cv2.initUndistortRectifyMap(Ks, np.zeros(5), R2, P2, size, cv2.CV_32FC1)
    small_l = cv2.resize(grey_l, size, interpolation=cv2.INTER_AREA)
    small_r = cv2.resize(grey_r, size, interpolation=cv2.INTER_AREA)
    rl = cv2.remap(small_l, *maps_l, cv2.INTER_LINEAR)
    rr = cv2.remap(small_r, *maps_r, cv2.INTER_LINEAR)
    ml = cv2.remap(cv2.resize(mask_l, size, interpolation=cv2.INTER_NEAREST), *maps_l, cv2.INTER_NEAREST)
    mr = cv2.remap(cv2.resize(mask_r, size, interpolation=cv2.INTER_NEAREST), *maps_r, cv2.INTER_NEAREST)
    if margin_px > 0:
        k = np.ones((2 * margin_px + 1,) * 2, np.uint8)
        ml, mr = cv2.erode(ml, k), cv2.erode(mr, k)
    if vertical:  # transpose, so the epipolar lines run along rows
        rl, rr = np.ascontiguousarray(rl.T), np.ascontiguousarray(rr.T)
    sgbm = cv2.StereoSGBM_create(minDisparity=d_min, numDisparities=n_disp, blockSize=block,
                                 P1=8 * block * block, P2=32 * block * block, uniquenessRatio=10,
                                 speckleWindowSize=50, speckleRange=2, disp12MaxDiff=1,
                                 mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)  # 3-way: twice as fast, as good here
    d = sgbm.compute(rl, rr).astype(np.float32) / 16.0
    if vertical:
        d = d.T

    ys, xs = np.mgrid[0:size[1]:stride, 0:size[0]:stride]
    dd = d[ys, xs]
    if vertical:
        xr, yr = xs, np.round(ys - dd).astype(int)
    else:
        xr, yr = np.round(xs - dd).astype(int), ys
    good = (dd > d_min) & (ml[ys, xs] > 0) & (xr >= 0) & (xr < size[0]) & (yr >= 0) & (yr < size[1])
    good[good] &= mr[yr[good], xr[good]] > 0
    xs, ys, dd = xs[good], ys[good], dd[good]
    # rectified left camera: X = (x - cx) B / d, ...; Q does it
    hom = np.column_stack([xs, ys, dd, np.ones(len(xs))]) @ Q.T
    Xrect = hom[:, :3] / hom[:, 3:4]
    Xcam = Xrect @ R1  # R1^T applied: rectified -> left camera
    Twc = np.linalg.inv(T_l)
    Xw = Xcam @ Twc[:3, :3].T + Twc[:3, 3]
    # the left camera's full-resolution pixel of every point (for colours and errors)
    uv = Xcam[:, :2] / Xcam[:, 2:3] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    return Xw, uv


def _dn_fuse(X: np.ndarray, source: np.ndarray, *, cell_mm: float, tol_mm: float, min_sources: int):
    """Median-height fusion on an XY grid.

    A cell is kept when points from at least ``min_sources`` different stereo pairs (``source``)
    agree with its median height to ``tol_mm``: one pair's mismatch cannot make a point alone.
    Returns the fused points and, per input point, its fused cell (-1 where it was dropped).
    """
    if len(X) == 0:
        return np.zeros((0, 3)), np.zeros(0, int)
    ix = np.floor(X[:, 0] / cell_mm).astype(np.int64)
    iy = np.floor(X[:, 1] / cell_mm).astype(np.int64)
    key = (iy - iy.min()) * (ix.max() - ix.min() + 1) + (ix - ix.min())
    order = np.lexsort((X[:, 2], key))
    ks = key[order]
    starts = np.concatenate([[0], np.nonzero(np.diff(ks))[0] + 1])
    counts = np.diff(np.concatenate([starts, [len(ks)]]))
    med = X[order[starts + counts // 2], 2]  # sorted by z within a cell: the middle one
    cell_of = np.repeat(np.arange(len(starts)), counts)
    agree = np.abs(X[order, 2] - med[cell_of]) <= tol_mm
    # distinct sources among the agreeing points of each cell
    pair_key = cell_of[agree].astype(np.int64) * (int(source.max()) + 1) + source[order][agree]
    distinct_cells = np.unique(pair_key) // (int(source.max()) + 1)
    n_sources = np.bincount(distinct_cells, minlength=len(starts))
    support = np.bincount(cell_of, weights=agree, minlength=len(starts))
    keep_cell = n_sources >= min_sources
    use = agree & keep_cell[cell_of]
    sums = np.zeros((len(starts), 3))
    np.add.at(sums, cell_of[use], X[order[use]])
    fused = sums[keep_cell] / support[keep_cell, None]
    new_id = -np.ones(len(starts), int)
    new_id[keep_cell] = np.arange(int(keep_cell.sum()))
    cell = -np.ones(len(X), int)
    cell[order[use]] = new_id[cell_of[use]]
    return fused, cell
