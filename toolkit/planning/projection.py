"""Guidance plane and reverse projection (thesis sections 3.2.2 and 3.2.4)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import Plane, fit_plane

__all__ = ["guidance_plane", "reproject", "interpolate_on_surface", "surface_normals"]


def surface_normals(points: np.ndarray, *, k: int = 16, up=(0.0, 0.0, 1.0), at: int | None = None) -> np.ndarray:
    """Normals by PCA of the ``k`` nearest neighbours, oriented towards ``up``.

    With ``at``, normals are estimated at that many evenly spread points only (neighbours are
    still searched among all points): enough for a mean normal, and much faster.
    """
    n = len(points)
    k = int(min(k, n))
    where = points if at is None or at >= n else points[np.linspace(0, n - 1, at).astype(int)]
    _, idx = cKDTree(points).query(where, k=k)
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0]
    return normals * np.where(normals @ np.asarray(up, float) < 0, -1.0, 1.0)[:, None]


def guidance_plane(contour: np.ndarray, surface: np.ndarray) -> Plane:
    """The plane through the contour's centroid perpendicular to the residue's mean surface normal.

    The mean normal is the average of point normals of the surface points around the residue
    (thesis section 3.2.2, which used PCL's normal estimation).
    """
    centre = contour.mean(axis=0)
    extent = float(np.max(np.linalg.norm(contour - centre, axis=1)))
    near = surface[np.linalg.norm(surface - centre, axis=1) <= extent + 0.5]
    pts = near if len(near) >= 8 else np.vstack([contour, surface])
    if len(pts) > 3000:  # plenty for a mean normal
        pts = pts[np.linspace(0, len(pts) - 1, 3000).astype(int)]
    up = fit_plane(pts if len(pts) >= 3 else contour).normal
    normal = surface_normals(pts, up=up, at=400).mean(axis=0)
    if not np.all(np.isfinite(normal)) or np.linalg.norm(normal) < 1e-9:
        normal = up
    return Plane.from_point_normal(centre, normal)


def reproject(uv: np.ndarray, tree: cKDTree, depth: np.ndarray, plane: Plane, *, radius: float = 0.5,
              k: int = 16) -> np.ndarray:
    """Thesis section 3.2.4: 2D via-points back onto the surface.

    The depth along the plane normal is the weighted average of the surface points within
    ``radius`` (weights (1 - d/radius)^2), or the nearest point's depth when none is that close.
    """
    kk = int(min(k, tree.n))
    d, idx = tree.query(uv, k=kk, distance_upper_bound=radius)
    d = d.reshape(len(uv), kk)
    idx = idx.reshape(len(uv), kk)
    found = np.isfinite(d)
    w = np.where(found, (1.0 - np.minimum(d, radius) / radius) ** 2 + 1e-12, 0.0)
    safe_idx = np.where(found, idx, 0)
    z = (w * depth[safe_idx]).sum(axis=1) / np.maximum(w.sum(axis=1), 1e-300)
    none = ~found.any(axis=1)
    if none.any():
        _, nearest = tree.query(uv[none], k=1)
        z[none] = depth[nearest]
    return plane.world_from_plane(uv) + z[:, None] * plane.normal


def interpolate_on_surface(seg2d: np.ndarray, project, max_spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Insert via-points until consecutive 3D points are at most ``max_spacing`` apart on the surface."""
    uv = seg2d
    pts = project(uv)
    for _ in range(8):
        if len(uv) < 2:
            break
        gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if gaps.max() <= max_spacing:
            break
        n_new = np.maximum(0, np.ceil(gaps / (0.95 * max_spacing)).astype(int) - 1)
        pieces = [uv[:1]]
        for i, m in enumerate(n_new):
            if m:
                t = np.arange(1, m + 1)[:, None] / (m + 1)
                pieces.append(uv[i] + t * (uv[i + 1] - uv[i]))
            pieces.append(uv[i + 1:i + 2])
        uv = np.vstack(pieces)
        pts = project(uv)
    return uv, pts
