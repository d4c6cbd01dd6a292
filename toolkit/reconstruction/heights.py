"""The wall's height where the point cloud has none, from the tumor the scan's frames see.

Beyond the thesis. On a washed-out, feature-sparse patch (thesis trial #7) dense matching finds
no points, and the surface model there is the spline's guess: on the stored trials its error
grows with the surface's support (0.05 mm on the points, 0.6 mm at the 95th percentile 2-3 mm
away), and mostly below the wall, where the tool would follow it into the tissue (trial 80: a
tendril on the rim's steep wall, 0.8-2.0 mm below). Yet the tumor itself is a
feature: its edges and thin tendrils fluoresce, and every scan frame that sees them segments
them.

The cue is multi-view consistency of those segmentations (a plane sweep over the tumor masks,
as space carving does over silhouettes). Take a place (x, y) and a trial height z. Project
(x, y, z) into every frame that sees it and read its tumor mask there. At the wall's true
height all frames read the same thing, tumor or not. Off it, the rays of different frames
land on different parts of the wall, and near an edge they disagree. So for each query the
height offset whose cells, within ``window_mm``, have the least spread of mask values across
the frames is the wall. A window with no edge in it (the middle of a large blob, bare tissue)
reads the same at every height: it has no cue, and is left undecided rather than guessed. So is
a height where the frames read (almost) no tumor at all: beside a small tumor seen from one side
only, a height off the wall sends every frame's rays past it onto bare tissue, where they agree
better than at the true height, where real masks are a little misregistered (seed 238: a 2.5 mm²
residue at the rim, "decided" 1.2 mm below a model that was right within 0.1 mm, and the tool
followed it into the wall).

It needs the frames' poses to be right (the bundle adjustment's) and an edge within the window,
and a frame counts for a place only if it sees it at every height tried. On trial 80 the model
under the tendril's tip was 0.8-2.0 mm below the wall, depending on the run (the reconstruction
differs with the number of threads its libraries use); the masks found 60-90 % of that, where
only two to five frames see the place, and left alone what was already right. The heights it
decides err by 0.3-0.4 mm (SD) there, as often above the wall as below it. The procedure lets
them replace the cloud's few points there (an island of nine points 1.6 mm below the wall, in
one run) and counts them as support: the planner's clearance is for the spline's guess, which
sinks below the wall, and would lift the tool out of reach over a height measured too high.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from .._validate import as_finite_float, as_int, as_positive_float
from ..geometry import project_points
from .localize import frames_and_masks

__all__ = ["TumorHeights", "tumor_heights", "poorly_supported", "wall_with_heights"]


@dataclass(frozen=True, eq=False)
class TumorHeights:
    """What :func:`tumor_heights` found at each query place.

    Attributes
    ----------
    xy : (K, 2) ndarray
        The places [mm].
    offset_mm : (K,) ndarray
        How far above the surface model the wall is, along world z [mm]; NaN where undecided.
    contrast : (K,) ndarray
        1 - (least spread) / (median spread over the heights tried): 0 for no cue, near 1 for a
        sharp one.
    frames : (K,) ndarray
        How many frames saw the window, on average over its cells.
    """

    xy: np.ndarray
    offset_mm: np.ndarray
    contrast: np.ndarray
    frames: np.ndarray

    @property
    def decided(self) -> np.ndarray:
        return np.isfinite(self.offset_mm)

    def raising(self) -> "TumorHeights":
        """Only the heights above the model: those below it left undecided.

        The spline's own error in a hole of the cloud is a sag (it lies below the wall), which
        these heights correct; a height below the model has been, in the trials, the masks'
        failure: 1.2 mm below a right model beside trial 238's rim residue, 0.9 mm below it in
        the median over trial 662's feature-sparse star, which the tool then ran into. Left
        undecided, the model keeps its guess there, with the planner's clearance for it."""
        offset = np.where(self.offset_mm > 0.0, self.offset_mm, np.nan)
        return replace(self, offset_mm=offset)

    def points(self, surface) -> np.ndarray:
        """The decided places on the wall, (M, 3) [mm]: the model's height plus the offset."""
        ok = self.decided
        xy = self.xy[ok]
        return np.column_stack([xy, surface.height(xy[:, 0], xy[:, 1]) + self.offset_mm[ok]])


def poorly_supported(residues, surface, *, min_support_mm: float = 1.0, spacing_mm: float = 0.5,
                     margin_mm: float = 1.0) -> np.ndarray:
    """Places (M, 2) on a ``spacing_mm`` lattice over each residue, grown by ``margin_mm``,
    where the surface's support (:meth:`Surface.support_mm`, the distance within which ten of
    its points lie) exceeds ``min_support_mm``: where the model only guesses the wall."""
    d = as_positive_float(min_support_mm, "min_support_mm")
    s = as_positive_float(spacing_mm, "spacing_mm")
    m = as_finite_float(margin_mm, "margin_mm")
    out = []
    for r in residues:
        pts = np.vstack([np.asarray(r.contour, float).reshape(-1, 3), np.asarray(r.interior, float).reshape(-1, 3)])
        if not len(pts):
            continue
        x0, y0 = pts[:, :2].min(axis=0) - m
        x1, y1 = pts[:, :2].max(axis=0) + m
        X, Y = np.meshgrid(np.arange(x0, x1 + 1e-9, s), np.arange(y0, y1 + 1e-9, s))
        q = np.column_stack([X.ravel(), Y.ravel()])
        near, _ = cKDTree(pts[:, :2]).query(q, distance_upper_bound=m + 1e-9)
        q = q[np.isfinite(near)]
        sup = surface.support_mm(q[:, 0], q[:, 1])
        out.append(q[np.nan_to_num(sup, nan=0.0) > d])
    return np.vstack(out) if out else np.zeros((0, 2))


def tumor_heights(frames, segmentations, surface, xy, *, search_mm: float = 3.0, step_mm: float = 0.1,
                  window_mm: float = 1.5, grid_mm: float = 0.2, blur_px: float = 1.5, min_contrast: float = 0.4,
                  min_spread: float = 0.004, min_frames: int = 3, min_tumor: float = 0.03) -> TumorHeights:
    """The wall's height at places ``xy`` from the consistency of the frames' tumor masks.

    Parameters
    ----------
    frames : list of Frame
        The scan's frames, with refined poses (``Reconstruction.refined_frames``).
    segmentations : list
        One per frame, each with a ``mask`` (and optionally a ``field``) of the frame's size.
    surface : Surface
        The model whose height is checked.
    xy : (K, 2) array_like
        Places on the world XY plane [mm].
    search_mm : float
        Heights from ``-search_mm`` to ``+search_mm`` about the model are tried, every ``step_mm``.
    window_mm : float
        The cells within this of a place vote for its height; an edge of the tumor must be
        within it.
    grid_mm : float
        Cell spacing [mm].
    blur_px : float
        Gaussian blur of the masks [px], so that a height a little off reads a little
        inconsistent rather than not at all.
    min_contrast : float
        A height is decided only if its spread is below ``1 - min_contrast`` of the median
        over the heights tried (a sharp minimum), and not at the ends of the search.
    min_spread : float
        ... and if the median spread reaches this: a window with no edge in it has no cue.
    min_frames : int
        A cell counts where at least this many frames see it.
    min_tumor : float
        ... and if, at that height, the frames read at least this share of the tumor they read
        in the window at the height where they read the most: a small tumor whose rays all leave
        the window reads "no tumor" in every frame, agreeing without any cue.

    Returns
    -------
    TumorHeights
    """
    frames, segs = frames_and_masks(frames, segmentations)
    if not hasattr(surface, "height"):
        raise TypeError(f"surface must be a Surface (fit_surface), got {type(surface).__name__}")
    q = np.asarray(xy, float).reshape(-1, 2) if np.size(xy) else np.zeros((0, 2))
    if not np.all(np.isfinite(q)):
        raise ValueError("xy must be finite (K, 2) places [mm]")
    search = as_positive_float(search_mm, "search_mm")
    step = as_positive_float(step_mm, "step_mm")
    win = as_positive_float(window_mm, "window_mm")
    g = as_positive_float(grid_mm, "grid_mm")
    blur = as_finite_float(blur_px, "blur_px")
    cmin = as_finite_float(min_contrast, "min_contrast")
    smin = as_finite_float(min_spread, "min_spread")
    nmin = as_int(min_frames, "min_frames", min=2)
    tmin = as_finite_float(min_tumor, "min_tumor")
    if not 0.0 <= tmin < 1.0:
        raise ValueError(f"min_tumor must be in [0, 1), got {min_tumor!r}")
    empty = TumorHeights(q, np.full(len(q), np.nan), np.zeros(len(q)), np.zeros(len(q)))
    if not len(q) or not frames:
        return empty

    # the cells of every window: a lattice over the places' bounding box, kept near a place
    (x0, y0), (x1, y1) = q.min(axis=0) - win, q.max(axis=0) + win
    X, Y = np.meshgrid(np.arange(x0, x1 + 1e-9, g), np.arange(y0, y1 + 1e-9, g))
    cells = np.column_stack([X.ravel(), Y.ravel()])
    near, _ = cKDTree(q).query(cells, distance_upper_bound=win + 1e-9)
    cells = cells[np.isfinite(near)]
    z = surface.height(cells[:, 0], cells[:, 1])
    ok = np.isfinite(z)
    cells, z = cells[ok], z[ok]
    if not len(cells):
        return empty
    offsets = np.arange(-search, search + 1e-9, step)
    masks = [cv2.GaussianBlur(np.asarray(s.mask, np.float32), (0, 0), blur) if blur > 0
             else np.asarray(s.mask, np.float32) for s in segs]
    fields = [None if getattr(s, "field", None) is None else np.asarray(s.field, bool) for s in segs]
    K, N = len(offsets), len(cells)
    s1 = np.zeros(K * N)
    s2 = np.zeros_like(s1)
    n = np.zeros(N)  # frames voting for each cell: the same at every height
    # every cell at every trial height, offset-major: index k * N + i
    pts = np.column_stack([np.tile(cells, (K, 1)), (z[None, :] + offsets[:, None]).ravel()])
    for f, m, field in zip(frames, masks, fields):
        uv = project_points(pts, f.world_from_camera, f.intrinsics)
        h, w = m.shape
        u, v = uv[:, 0], uv[:, 1]
        ok = np.isfinite(u) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
        idx = np.flatnonzero(ok)
        if field is not None and len(idx):
            ok[idx] = field[np.rint(v[idx]).astype(int), np.rint(u[idx]).astype(int)]
        # a frame votes for a cell only if it sees the cell at every height tried: a frame that
        # saw it at some heights only would make those heights' spread differ for want of a view
        sees = ok.reshape(K, N).all(axis=0)
        if not sees.any():
            continue
        idx = np.flatnonzero(np.tile(sees, K))
        val = ndimage.map_coordinates(m, [v[idx], u[idx]], order=1)
        s1[idx] += val
        s2[idx] += val * val
        n += sees
    s1, s2 = s1.reshape(K, N), s2.reshape(K, N)
    weight = np.where(n >= nmin, n, 0.0)
    var = np.where(weight > 0, s2 / np.maximum(n, 1) - (s1 / np.maximum(n, 1)) ** 2, 0.0)

    members = cKDTree(cells).query_ball_point(q, win)
    out = np.full(len(q), np.nan)
    contrast = np.zeros(len(q))
    nframes = np.zeros(len(q))
    for i, idx in enumerate(members):
        if not idx:
            continue
        wsum = weight[idx].sum()
        if wsum <= 0:
            continue
        cost = (var[:, idx] * weight[idx]).sum(axis=1) / wsum
        nframes[i] = float(n[idx].mean())
        kb = int(np.argmin(cost))
        med = float(np.median(cost))
        contrast[i] = 1.0 - float(cost[kb]) / med if med > 0 else 0.0
        if med < smin or contrast[i] < cmin or kb in (0, len(offsets) - 1):
            continue
        # the share of the window the frames read as tumor at each height: where the rays of a
        # small tumor all leave the window, every frame reads bare tissue, consistent without a cue
        # (seed 238: a 2.5 mm² residue at the rim, "decided" 1.2 mm below the wall)
        share = (s1[:, idx] / np.maximum(n[idx], 1) * weight[idx]).sum(axis=1)
        if share[kb] < tmin * share.max():
            continue
        a, b, c = cost[kb - 1], cost[kb], cost[kb + 1]  # the minimum to a fraction of a step
        den = a - 2 * b + c
        frac = 0.5 * (a - c) / den if den > 0 else 0.0
        out[i] = float(offsets[kb] + np.clip(frac, -0.5, 0.5) * step)
    return TumorHeights(q, out, contrast, nframes)


def wall_with_heights(points, found: TumorHeights, surface, *, smoothing: float = 1.0, trend="quadratic",
                      replace_mm: float = 0.36, margin_mm: float = 1.0):
    """The wall model refitted with the heights ``found`` on ``surface``: (Surface, wall points).

    The decided places' points (:meth:`TumorHeights.points`) replace the cloud's ``points``
    within ``replace_mm`` of them (the places' lattice cells: an island of a few points in a hole
    of the cloud, on trial 80 nine points 1.6 mm below the wall), and count as support. Their
    error (0.3-0.4 mm SD on trial 80) is as often above the wall as below it, while the planner's
    clearance is for the spline's guess, which sinks below it. The procedure passes only the
    heights above the model (:meth:`TumorHeights.raising`). ``smoothing``, ``trend`` and
    ``margin_mm`` are :func:`fit_surface`'s.
    """
    from .surface import fit_surface

    wall = found.points(surface)
    if not len(wall):
        return surface, wall
    cloud = cloud_beside(points, wall, replace_mm=replace_mm)
    return fit_surface(np.vstack([cloud, wall]), smoothing=smoothing, trend=trend, margin_mm=margin_mm), wall


def cloud_beside(points, wall, *, replace_mm: float = 0.36) -> np.ndarray:
    """The cloud's ``points`` farther than ``replace_mm`` (in x, y) from every measured ``wall``
    point: what :func:`wall_with_heights` keeps of the cloud, and what the planner may lift
    via-points onto beside the measured wall."""
    pts = np.asarray(points, float).reshape(-1, 3)
    wall = np.asarray(wall, float).reshape(-1, 3)
    replace_mm = as_positive_float(replace_mm, "replace_mm")
    if not len(wall) or not len(pts):
        return pts
    near, _ = cKDTree(wall[:, :2]).query(pts[:, :2], distance_upper_bound=replace_mm)
    return pts[~np.isfinite(near)]
