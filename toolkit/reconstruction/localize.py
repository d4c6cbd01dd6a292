"""Tumor localization on the reconstructed surface (thesis section 4.3, Figs. 4.11-4.14).

1. The ray of every segmented tumor pixel (eq. 4.16) meets the TPS surface (Algorithm 6).
2. The hits mark cells of a 2D grid map on the world XY plane (Fig. 4.14); the patches of all
   frames add up, so one residue seen in several frames becomes one region.
3. Beyond the thesis, each marked cell is checked against every frame that saw it: it stays
   tumor only if at least ``min_share`` of those frames segmented it. A false detection in one
   frame is outvoted by the frames that saw healthy tissue there.
4. Outer contours of the map (holes are treated too), one region per residue; contours and the
   cells inside go back onto the surface as the residue's P_c and interior points.
"""

from __future__ import annotations

import cv2
import numpy as np
import shapely
from shapely.geometry import Polygon

from .._validate import as_finite_float, as_int, as_positive_float
from ..frames import Frame
from ..geometry import pixel_rays, project_points
from ..residue import Residue
from .intersect import intersect_rays

__all__ = ["localize_residues", "smallest_residue_mm2", "tumor_grid_map"]


def frames_and_masks(frames, segmentations) -> tuple:
    """``(frames, segmentations)`` as lists, checked: one segmentation per frame, each a
    ``mask`` of its frame's size."""
    frames = list(frames)
    segs = list(segmentations)
    if len(frames) != len(segs):
        raise ValueError(f"segmentations must have one entry per frame ({len(frames)}), got {len(segs)}")
    for k, f in enumerate(frames):
        if not isinstance(f, Frame):
            raise TypeError(f"frames[{k}] must be a Frame, got {type(f).__name__}")
        m = getattr(segs[k], "mask", None)
        if m is None or np.shape(m) != f.image.shape[:2]:
            raise ValueError(f"segmentations[{k}] must have a mask of shape {f.image.shape[:2]}, "
                             f"got {None if m is None else np.shape(m)}")
    return frames, segs


def tumor_grid_map(frames, segmentations, surface, *, grid_mm: float = 0.1, pixel_step: int = 2,
                   min_share: float = 0.5):
    """The 2D binary map of tumor on the world XY plane (thesis Fig. 4.14), steps 1-3 of
    :func:`localize_residues`: (grid (ny, nx) uint8, extent (x0, x1, y0, y1)), row i at
    y0 + i * grid_mm and column j at x0 + j * grid_mm."""
    frames, segs = frames_and_masks(frames, segmentations)
    if not hasattr(surface, "height") or not hasattr(surface, "extent"):
        raise TypeError(f"surface must be a Surface (fit_surface), got {type(surface).__name__}")
    g = as_positive_float(grid_mm, "grid_mm")
    share = as_finite_float(min_share, "min_share")
    pixel_step = as_int(pixel_step, "pixel_step", min=1)

    x0, x1, y0, y1 = surface.extent
    nx, ny = int(np.floor((x1 - x0) / g)) + 1, int(np.floor((y1 - y0) / g)) + 1
    grid = np.zeros((ny, nx), np.uint8)  # row = y index (world +y down the rows), col = x index
    for f, seg in zip(frames, segs):
        mask = np.asarray(seg.mask, bool)
        if not mask.any():
            continue
        v, u = np.nonzero(mask[::pixel_step, ::pixel_step])
        px = np.column_stack([u * pixel_step, v * pixel_step]).astype(float)
        rays = pixel_rays(px, f.world_from_camera, f.intrinsics)
        hits = intersect_rays(surface, rays.origins, rays.directions)
        hits = hits[np.isfinite(hits[:, 0])]
        ix = np.round((hits[:, 0] - x0) / g).astype(int)
        iy = np.round((hits[:, 1] - y0) / g).astype(int)
        ok = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        grid[iy[ok], ix[ok]] = 1
    if not grid.any():
        return grid, (x0, x0 + (nx - 1) * g, y0, y0 + (ny - 1) * g)
    # close the gaps between neighbouring rays' hits
    gap = max(1, int(np.ceil(0.15 / g)))
    grid = cv2.morphologyEx(grid, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * gap + 1,) * 2))

    if share > 0:
        iy, ix = np.nonzero(grid)
        cx, cy = x0 + ix * g, y0 + iy * g
        cells = np.column_stack([cx, cy, surface.height(cx, cy)])
        seen = np.zeros(len(cells))
        votes = np.zeros(len(cells))
        for f, seg in zip(frames, segs):
            uv = project_points(cells, f.world_from_camera, f.intrinsics)
            h, w = f.image.shape[:2]
            ui, vi = np.round(uv[:, 0]), np.round(uv[:, 1])
            inside = np.isfinite(ui) & (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
            field = getattr(seg, "field", None)
            idx = np.nonzero(inside)[0]
            uu, vv = ui[idx].astype(int), vi[idx].astype(int)
            if field is not None:
                in_field = np.asarray(field, bool)[vv, uu]
                idx, uu, vv = idx[in_field], uu[in_field], vv[in_field]
            seen[idx] += 1
            votes[idx] += np.asarray(seg.mask, bool)[vv, uu]
        keep = votes >= share * np.maximum(seen, 1)
        grid[iy[~keep], ix[~keep]] = 0
    return grid, (x0, x0 + (nx - 1) * g, y0, y0 + (ny - 1) * g)


def smallest_residue_mm2(frames, surface, *, grid_mm: float = 0.1, min_pixels: int = 25,
                         min_cells: int = 4) -> float:
    """The smallest region :func:`localize_residues` keeps by default [mm^2], from the imaging.

    ``min_pixels`` SFE pixels on the wall at the frames' median working distance (a pixel
    spans distance / f there), but at least ``min_cells`` cells of the grid map: below that a
    region is the grid's rounding, not something segmentation saw.

    Examples
    --------
    A camera 10 mm above a flat wall with f = 500 px: a pixel spans 0.02 mm, 25 of them 0.01 mm^2,
    less than 4 cells of 0.1 mm:

    >>> from toolkit.frames import Frame
    >>> from toolkit.geometry import Intrinsics
    >>> from toolkit.reconstruction import fit_surface
    >>> g = np.mgrid[-5:5.1:0.5, -5:5.1:0.5].reshape(2, -1).T
    >>> wall = fit_surface(np.column_stack([g, np.zeros(len(g))]))
    >>> pose = np.diag([1.0, -1.0, -1.0, 1.0]); pose[2, 3] = 10.0
    >>> frame = Frame(np.zeros((50, 50, 3), np.uint8), pose, Intrinsics(500.0, 500.0, 24.5, 24.5))
    >>> round(smallest_residue_mm2([frame], wall), 4)
    0.04
    """
    dist = []
    for f in frames:
        c = f.world_from_camera[:3, 3]
        axis = f.world_from_camera[:3, 2]
        hit = intersect_rays(surface, c[None, :], axis[None, :])[0]
        if np.all(np.isfinite(hit)):
            dist.append(float(np.linalg.norm(hit - c)))
    fx = float(np.median([f.intrinsics.fx for f in frames])) if frames else 1.0
    pixel_mm = (np.median(dist) if dist else 0.0) / fx
    return float(max(min_pixels * pixel_mm**2, min_cells * grid_mm**2))


def localize_residues(frames, segmentations, surface, *, grid_mm: float = 0.1, pixel_step: int = 2,
                      min_share: float = 0.5, min_area_mm2: float | None = None) -> list:
    """Residues in 3D from per-frame segmentations and the surface model (thesis §4.3).

    Parameters
    ----------
    frames : list of Frame
        The frames, with the poses to trust (for example ``Reconstruction.refined_frames``).
    segmentations : list of Segmentation
        One per frame (``segment_color`` or ``segment_fluorescence``), in the same order.
    surface : Surface
        The cavity's surface model (``fit_surface``).
    grid_mm : float
        Cell size of the grid map on the world XY plane [mm].
    pixel_step : int
        Every ``pixel_step``-th tumor pixel in each direction casts a ray.
    min_share : float
        A cell stays tumor when at least this share of the frames that saw it segmented it.
        0 keeps every hit (the thesis' union).
    min_area_mm2 : float, optional
        Smaller regions (on the XY plane) are dropped. Default: from the imaging
        (:func:`smallest_residue_mm2`: 25 SFE pixels on the wall, at least 4 grid cells), so
        that a residue segmentation saw is never dropped for being small; the vote of
        ``min_share`` already removes what only one frame saw.

    Returns
    -------
    list of Residue
        Ordered contour P_c and interior points, both (N, 3) on the surface; ids 1, 2, ... by
        decreasing area.
    """
    frames = list(frames)
    if min_area_mm2 is not None:
        min_area_mm2 = as_finite_float(min_area_mm2, "min_area_mm2")
    grid, (x0, _, y0, _) = tumor_grid_map(frames, segmentations, surface, grid_mm=grid_mm, pixel_step=pixel_step,
                                          min_share=min_share)
    min_area = smallest_residue_mm2(frames, surface, grid_mm=grid_mm) if min_area_mm2 is None else min_area_mm2
    g = float(grid_mm)
    if not grid.any():
        return []
    contours, _ = cv2.findContours(grid, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    found = []
    for c in contours:
        c = c[:, 0, :].astype(float)
        if len(c) < 3:
            continue
        # cell centres of the boundary lie half a cell inside the region's edge
        poly = Polygon(np.column_stack([x0 + c[:, 0] * g, y0 + c[:, 1] * g])).buffer(0.5 * g, join_style="mitre")
        if poly.is_empty:
            continue
        if poly.geom_type != "Polygon":
            poly = max(poly.geoms, key=lambda p: p.area)
        if poly.area < min_area:
            continue
        fill = np.zeros_like(grid)
        cv2.drawContours(fill, [c.astype(np.int32)[:, None, :]], -1, 1, thickness=-1)
        iy, ix = np.nonzero(fill)
        inner = np.column_stack([x0 + ix * g, y0 + iy * g])
        ring = np.asarray(poly.exterior.coords)[:-1]
        ring = _lc_densify(ring, g)
        zc = surface.height(ring[:, 0], ring[:, 1])
        zi = surface.height(inner[:, 0], inner[:, 1])
        okc, oki = np.isfinite(zc), np.isfinite(zi)
        if okc.sum() < 3:
            continue
        found.append((poly.area, np.column_stack([ring[okc], zc[okc]]), np.column_stack([inner[oki], zi[oki]])))
    found.sort(key=lambda r: -r[0])
    return [Residue(k + 1, contour, interior, label="localized") for k, (_, contour, interior) in enumerate(found)]


def _lc_densify(ring: np.ndarray, step: float) -> np.ndarray:
    """Points along a closed polygon at most ``step`` apart."""
    line = shapely.LinearRing(ring)
    n = max(int(np.ceil(line.length / step)), 3)
    pts = shapely.line_interpolate_point(line, np.linspace(0, line.length, n, endpoint=False))
    return shapely.get_coordinates(pts)
