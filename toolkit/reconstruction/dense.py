"""Dense surface points from neighbouring scan frames: stereo rectified with the refined poses.

Sparse features give a few hundred points per frame pair. But neighbouring scan frames are a
calibrated stereo pair once bundle adjustment has fixed their poses, with a 4 mm baseline at
5-13 mm from the wall. So each side-by-side pair is rectified (``cv2.stereoRectify``) at half
resolution and matched by semi-global block matching (``cv2.StereoSGBM``), with the disparity
search window taken from the sparse points the pair shares. Every valid disparity becomes a
world point. Points from all pairs are then fused on a 0.1 mm grid of the world XY plane: the
median height per cell, after dropping those that disagree with it. That vote across pairs
removes the mismatches any single pair makes.

:func:`dense_points` is the stage ``reconstruct`` calls: every matched pair through
:func:`stereo_pair_points`, the fusion by :func:`fuse_heights`, and each fused point's
reprojection error and colour in the views it came from.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..geometry import invert_transform, project_points
from .._threads import in_threads
from .options import DenseOptions

__all__ = ["DensePoints", "dense_points", "fuse_heights", "stereo_pair_points"]


def _scaled_K(K: np.ndarray, scale: float) -> np.ndarray:
    Ks = K.copy()
    Ks[0, 0] *= scale
    Ks[1, 1] *= scale
    Ks[0, 2] = (K[0, 2] + 0.5) * scale - 0.5
    Ks[1, 2] = (K[1, 2] + 0.5) * scale - 0.5
    return Ks


def _rectify(T_left_cw, T_right_cw, Ks, size):
    """Rectification of a pair (camera_from_world poses): R1, R2, P1, P2, Q."""
    T = T_right_cw @ np.linalg.inv(T_left_cw)  # right_from_left
    zero = np.zeros(5)
    return cv2.stereoRectify(Ks, zero, Ks, zero, size, T[:3, :3], T[:3, 3].reshape(3, 1),
                             flags=cv2.CALIB_ZERO_DISPARITY, alpha=-1)[:5]


def stereo_pair_points(grey_l, grey_r, mask_l, mask_r, T_l, T_r, K, sparse_world, *, scale: float, block: int,
             stride: int, margin_px: int):
    """World points, their left-camera pixels (full resolution) and colours from one pair.

    Pairs one above the other are matched on transposed images. Returns None when this order
    makes the second camera the left (or upper) one, or the pair shares too few sparse points
    to bound the disparity search.
    """
    h, w = grey_l.shape
    size = (int(round(w * scale)), int(round(h * scale)))
    Ks = _scaled_K(K, scale)
    R1, R2, P1, P2, Q = _rectify(T_l, T_r, Ks, size)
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


def fuse_heights(X: np.ndarray, source: np.ndarray, *, cell_mm: float, tol_mm: float, min_sources: int):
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


@dataclass(frozen=True, eq=False)
class DensePoints:
    """The dense stage's fused points.

    Attributes
    ----------
    points : (D, 3) ndarray
        World points [mm], one per fused grid cell.
    errors : (D,) ndarray
        Reprojection error [px]: each contributing pixel's ray point moved to the fused height,
        reprojected, RMS over them.
    colors : (D, 3) uint8 ndarray
        Mean RGB of the contributing pixels.
    raw_count : int
        Points the stereo pairs gave before fusion.
    timings : dict
        Seconds (``dense``).
    """

    points: np.ndarray = field(repr=False)
    errors: np.ndarray = field(repr=False)
    colors: np.ndarray = field(repr=False)
    raw_count: int = 0
    timings: dict = field(default_factory=dict, repr=False)

    def __repr__(self) -> str:
        return f"DensePoints({len(self.points)} points fused from {self.raw_count})"


def dense_points(model, sparse, frames, options: DenseOptions = DenseOptions(), *,
                 max_error_px: float = 2.0) -> DensePoints:
    """Dense stereo of every matched pair of ``model`` (a SparseModel) with the refined poses of
    ``sparse`` (SparsePoints), fused; points with an error above ``max_error_px`` are dropped.

    Empty when ``options.dense`` is False or no pair gives points.
    """
    t0 = time.perf_counter()
    def none() -> DensePoints:
        return DensePoints(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3), np.uint8), 0,
                           {"dense": time.perf_counter() - t0})

    if not options.dense:
        return none()
    track, frame, poses_cw = model.track, model.frame, sparse.poses_cw
    K = model.intrinsics.matrix
    raw, raw_uv, raw_cam, raw_pair = [], [], [], []
    seen = {f: set(track[frame == f].tolist()) for f in range(len(model.greys))}

    def pair_points(pair):
        """The pair's dense points, from its first frame, or its second when that one gives none."""
        i, j = pair
        shared = np.fromiter(seen[i] & seen[j], int)
        shared = shared[sparse.good[shared]] if len(shared) else shared
        for a, b in ((i, j), (j, i)):
            out = stereo_pair_points(model.greys[a], model.greys[b], model.masks[a], model.masks[b], poses_cw[a],
                                     poses_cw[b], K, sparse.all_points[shared], scale=options.dense_scale,
                                     block=options.dense_block, stride=options.dense_stride,
                                     margin_px=options.margin_px)
            if out is not None:
                return a, out
        return None

    for found in in_threads(pair_points, model.matches):
        if found is not None:
            a, out = found
            raw.append(out[0])
            raw_uv.append(out[1])
            raw_cam.append(np.full(len(out[0]), a))
            raw_pair.append(np.full(len(out[0]), len(raw_pair)))
    if not raw:
        return none()
    Xr, uvr, camr = np.vstack(raw), np.vstack(raw_uv), np.concatenate(raw_cam)
    fused, cell = fuse_heights(Xr, np.concatenate(raw_pair), cell_mm=options.cell_mm, tol_mm=options.fuse_tol_mm,
                               min_sources=options.min_pairs)
    used = cell >= 0
    # reprojection error of each fused cell in the views of the raw points it fused: the raw point
    # moved to the cell's fused height, projected, against the pixel it came from
    e2 = np.zeros(len(fused))
    cnt = np.zeros(len(fused))
    cols = np.zeros((len(fused), 3))
    for a in np.unique(camr[used]):
        s_ = used & (camr == a)
        moved = Xr[s_].copy()
        moved[:, 2] = fused[cell[s_], 2]
        p = project_points(moved, invert_transform(poses_cw[a]), model.intrinsics, distort=False)
        np.add.at(e2, cell[s_], np.sum((p - uvr[s_]) ** 2, axis=1))
        np.add.at(cnt, cell[s_], 1)
        image = frames[a].image
        u = np.clip(np.round(uvr[s_]).astype(int), 0, [image.shape[1] - 1, image.shape[0] - 1])
        img = image if image.ndim == 3 else np.dstack([image] * 3)
        np.add.at(cols, cell[s_], img[u[:, 1], u[:, 0]].astype(float))
    errors = np.sqrt(e2 / np.maximum(cnt, 1))
    colors = np.clip(cols / np.maximum(cnt, 1)[:, None] + 0.5, 0, 255).astype(np.uint8)
    keep = errors <= max_error_px
    return DensePoints(fused[keep], errors[keep], colors[keep], len(Xr), {"dense": time.perf_counter() - t0})
