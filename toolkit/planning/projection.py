"""Guidance plane and reverse projection (thesis sections 3.2.2 and 3.2.4)."""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from ..geometry import Plane, fit_plane, split_edges

__all__ = ["DepthMap", "guidance_plane", "reproject", "interpolate_on_surface", "interpolate_segments_on_surface",
           "surface_normals"]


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
    if len(pts) > 1500:  # plenty for a mean normal
        pts = pts[np.linspace(0, len(pts) - 1, 1500).astype(int)]
    up = fit_plane(pts if len(pts) >= 3 else contour).normal
    normal = surface_normals(pts, up=up, at=150).mean(axis=0)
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
    """Insert via-points until consecutive 3D points are at most ``max_spacing`` apart on the surface.

    Returns (uv, points): the segment on the plane with the inserted via-points, and on the surface.
    """
    return interpolate_segments_on_surface([seg2d], project, max_spacing)[0]


def interpolate_segments_on_surface(segs2d, project, max_spacing: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`interpolate_on_surface` of every segment, in one batch: each round projects only the
    new points. A segment with a gap longer than ``max_spacing`` has every edge split into
    ``ceil(gap / (0.95 max_spacing))`` parts, for at most 8 rounds; the others are left alone."""
    if not len(segs2d):
        return []
    lens = np.array([len(g) for g in segs2d])
    uv = np.vstack(segs2d).astype(float)
    pts = project(uv)
    first = np.cumsum(lens) - lens  # index of each segment's first point
    for _ in range(8):
        if len(uv) < 2:
            break
        gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        seg_of = np.repeat(np.arange(len(lens)), lens)  # the segment of each point
        owner = seg_of[:-1]
        inner = owner == seg_of[1:]  # an edge of a segment, not the jump to the next one
        too_far = np.zeros(len(lens), bool)
        np.logical_or.at(too_far, owner[inner], gaps[inner] > max_spacing)
        if not too_far.any():
            break
        split = inner & too_far[owner]
        n = np.where(split, np.maximum(1, np.ceil(gaps / (0.95 * max_spacing))).astype(int), 1)
        new_uv = split_edges(uv, n)
        at = np.r_[0, np.cumsum(n)]  # where the old points land
        new_pts = np.empty((len(new_uv), pts.shape[1]))
        added = np.ones(len(new_uv), bool)
        added[at] = False
        new_pts[at] = pts
        new_pts[added] = project(new_uv[added])
        first = at[first]
        lens = np.diff(np.r_[first, len(new_uv)])
        uv, pts = new_uv, new_pts
    return list(zip(np.split(uv, first[1:]), np.split(pts, first[1:])))


class DepthMap:
    """Reverse projection on a grid, for many lookups: the depth of :func:`reproject` at every
    node of a ``cell_mm`` grid over ``bounds``, bilinear in between.

    The weighted average of the surface points within ``radius`` of each node (weights
    ``(1 - d/radius)^2``, every point in the circle, as thesis section 3.2.4 says) is a
    convolution: the points' depths and counts are summed into the grid's cells and both sums
    are filtered with the weight kernel. Nodes with no point within ``radius`` take the
    nearest point's depth. Points outside the grid are reprojected exactly.

    Parameters
    ----------
    s2 : (M, 2) ndarray
        Surface points on the guidance plane [mm].
    depth : (M,) ndarray
        Their signed distances from the plane [mm].
    plane : Plane
    bounds : (xmin, ymin, xmax, ymax)
        Where lookups will fall, on the plane [mm].
    radius : float
        Search radius of the weighted average [mm].
    cell_mm : float
        Grid step [mm].
    """

    def __init__(self, s2, depth, plane, bounds, *, radius: float = 0.5, cell_mm: float = 0.1, tree=None):
        self.plane = plane
        self.radius = float(radius)
        self._s2 = s2
        self._tree = tree
        self.depth = np.asarray(depth, float)
        h = float(cell_mm)
        xmin, ymin, xmax, ymax = bounds
        self.x0, self.y0, self.h = xmin, ymin, h
        nx, ny = int(np.ceil((xmax - xmin) / h)) + 2, int(np.ceil((ymax - ymin) / h)) + 2
        k = int(np.ceil(self.radius / h))
        # sums over cells, padded by the kernel's reach so that points just outside count too
        col = np.rint((s2[:, 0] - xmin) / h).astype(np.int64) + k
        row = np.rint((s2[:, 1] - ymin) / h).astype(np.int64) + k
        W, H = nx + 2 * k, ny + 2 * k
        ok = (col >= 0) & (col < W) & (row >= 0) & (row < H)
        flat = row[ok] * W + col[ok]
        num = np.bincount(flat, weights=self.depth[ok], minlength=W * H).reshape(H, W).astype(np.float32)
        den = np.bincount(flat, minlength=W * H).reshape(H, W).astype(np.float32)
        yy, xx = np.mgrid[-k:k + 1, -k:k + 1] * h
        dist = np.hypot(xx, yy)
        kernel = np.where(dist < self.radius, (1.0 - dist / self.radius) ** 2, 0.0).astype(np.float32)
        num = cv2.filter2D(num, -1, kernel, borderType=cv2.BORDER_CONSTANT)[k:k + ny, k:k + nx]
        den = cv2.filter2D(den, -1, kernel, borderType=cv2.BORDER_CONSTANT)[k:k + ny, k:k + nx]
        grid = np.empty((ny, nx))
        some = den > 1e-6
        grid[some] = num[some] / den[some]
        if not some.all():  # nothing within the radius: the nearest point's depth
            r, c = np.nonzero(~some)
            _, j = self.tree.query(np.column_stack([xmin + c * h, ymin + r * h]), k=1)
            grid[r, c] = self.depth[j]
        self.grid = grid

    @property
    def tree(self) -> cKDTree:
        """A k-d tree of the surface points on the plane (built when first needed: lookups off
        the grid, and cells with no point within the radius)."""
        if self._tree is None:
            self._tree = cKDTree(self._s2)
        return self._tree

    def depth_at(self, uv: np.ndarray) -> np.ndarray:
        """Depth along the plane normal at plane points ``uv`` [mm]."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        fx = (uv[:, 0] - self.x0) / self.h
        fy = (uv[:, 1] - self.y0) / self.h
        ny, nx = self.grid.shape
        inside = (fx >= 0) & (fy >= 0) & (fx < nx - 1) & (fy < ny - 1)
        z = np.empty(len(uv))
        if inside.any():
            ix, iy = np.floor(fx[inside]).astype(int), np.floor(fy[inside]).astype(int)
            tx, ty = fx[inside] - ix, fy[inside] - iy
            g = self.grid
            z[inside] = ((1 - ty) * ((1 - tx) * g[iy, ix] + tx * g[iy, ix + 1])
                         + ty * ((1 - tx) * g[iy + 1, ix] + tx * g[iy + 1, ix + 1]))
        if not inside.all():
            out = ~inside
            z[out] = self.plane.signed_distance(reproject(uv[out], self.tree, self.depth, self.plane,
                                                          radius=self.radius))
        return z

    def __call__(self, uv: np.ndarray) -> np.ndarray:
        """World points on the surface for plane points ``uv``."""
        uv = np.asarray(uv, float).reshape(-1, 2)
        return self.plane.world_from_plane(uv) + self.depth_at(uv)[:, None] * self.plane.normal
