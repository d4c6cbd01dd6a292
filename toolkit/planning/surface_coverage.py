"""Coverage as the tool meets tissue: the residue's surface points within the tool radius of the path, in 3D.

On a curved wall a disc that covers a point on the guidance plane can miss it on the surface:
the surface rises or falls between the path and the point, and the 3D distance is the planar
one times up to ``sqrt(1 + slope^2)``. :func:`planning_radius` gives the radius to plan with so
that planar coverage implies surface coverage, and :class:`SurfaceSamples` measures the result.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import shapely

__all__ = ["SurfaceSamples", "planning_radius"]

_MAX_SAMPLES = 2500  # grid points over the residue: each stands for at most 0.04 % of its area


def planning_radius(region, tool_radius: float, depth_at, *, margin: float = 0.0) -> tuple[float, float]:
    """(radius to plan with on the guidance plane [mm], steepest slope of the wall over the residue).

    The wall's depth over the guidance plane is fitted by a quadratic on a grid over the
    residue and one tool radius around it; its gradient is largest at a vertex of that
    grid's hull. Planning with ``tool_radius / sqrt(1 + slope^2)`` keeps every point the
    planar disc covers within ``tool_radius`` of the path in 3D.
    """
    r = float(tool_radius)
    x0, y0, x1, y1 = region.bounds
    pad = r + margin
    gx, gy = np.meshgrid(np.linspace(x0 - pad, x1 + pad, 9), np.linspace(y0 - pad, y1 + pad, 9))
    u, v = gx.ravel(), gy.ravel()
    d = depth_at(np.column_stack([u, v]))
    A = np.column_stack([np.ones_like(u), u, v, u * u, u * v, v * v])
    c = np.linalg.lstsq(A, d, rcond=None)[0]
    du = c[1] + 2 * c[3] * u + c[4] * v
    dv = c[2] + c[4] * u + 2 * c[5] * v
    slope = float(np.sqrt(du * du + dv * dv).max())
    return r / math.sqrt(1.0 + slope * slope), slope


class SurfaceSamples:
    """Grid points of a region on the guidance plane, lifted onto the surface.

    Parameters
    ----------
    region : shapely Polygon or MultiPolygon
        The residue as read from the input (before smoothing), on the guidance plane.
    lift : callable
        ``lift(uv) -> (N, 3)`` world points on the surface (reverse projection).
    plane : Plane, optional
        The guidance plane ``uv`` lies on, with ``plane.plane_from_world(lift(uv)) == uv``
        (a :class:`~toolkit.planning.projection.DepthMap`'s). With it, :meth:`coverage` visits
        only the samples near each path edge (their planar distance never exceeds the 3D one);
        without it, every sample is checked against every edge.
    """

    def __init__(self, region, lift, plane=None):
        area = float(region.area)
        self.spacing = max(0.05, math.sqrt(area / _MAX_SAMPLES))
        x0, y0, x1, y1 = region.bounds
        h = self.spacing
        xs, ys = np.arange(x0 + h / 2, x1, h), np.arange(y0 + h / 2, y1, h)
        gx, gy = np.meshgrid(xs, ys)
        gx, gy = gx.ravel(), gy.ravel()
        inside = shapely.contains_xy(region, gx, gy)
        uv = np.column_stack([gx[inside], gy[inside]])
        index = np.full(len(gx), -1, np.int64)  # sample number per grid node (-1: outside)
        index[np.flatnonzero(inside)] = np.arange(len(uv))
        if len(uv) == 0:
            uv = np.asarray(region.representative_point().coords)
            xs, ys, index = uv[:, 0], uv[:, 1], np.zeros(1, np.int64)
        self.uv = uv
        self.points = lift(uv)
        self.plane = plane
        self._grid = (float(xs[0]), float(ys[0]), index.reshape(len(ys), len(xs)))  # origin node, numbers

    def coverage(self, segments, tool_radius: float) -> tuple[float, np.ndarray]:
        """(share of the samples within ``tool_radius`` of the path in 3D, mask of the missed ones).

        The path is the polyline through each segment's via-points, as the tool moves between
        them (a one-point segment is a spot); distances are exact point-to-edge distances.
        """
        r = float(tool_radius)
        segs = [np.asarray(g, float).reshape(-1, 3) for g in segments if len(g)]
        if not segs:
            return 0.0, np.ones(len(self.points), bool)
        a = np.vstack([g[:-1] if len(g) > 1 else g for g in segs])
        b = np.vstack([g[1:] if len(g) > 1 else g for g in segs])
        covered = np.zeros(len(self.points), np.bool_)
        if self.plane is None:
            _cover_all(self.points, a, b, r, covered)
        else:
            x0, y0, index = self._grid
            _cover_near(self.points, index, x0, y0, self.spacing, a, b,
                        self.plane.plane_from_world(a), self.plane.plane_from_world(b), r, covered)
        missed = ~covered
        return 1.0 - float(missed.mean()), missed


@numba.njit(cache=True, inline="always")
def _within(p, a, b, r2) -> bool:
    """Is ``p`` within sqrt(r2) of the edge a-b (3D)?"""
    ex, ey, ez = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    px, py, pz = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    ee = ex * ex + ey * ey + ez * ez
    t = 0.0
    if ee > 0.0:
        t = min(1.0, max(0.0, (px * ex + py * ey + pz * ez) / ee))
    dx, dy, dz = px - t * ex, py - t * ey, pz - t * ez
    return dx * dx + dy * dy + dz * dz <= r2


@numba.njit(cache=True)
def _cover_all(points, a, b, r, covered):
    r2 = r * r
    for i in range(len(points)):
        for e in range(len(a)):
            if _within(points[i], a[e], b[e], r2):
                covered[i] = True
                break


@numba.njit(cache=True)
def _cover_near(points, index, x0, y0, h, a, b, a2, b2, r, covered):
    """Mark the samples within ``r`` of each edge, visiting only grid nodes within ``r`` of the
    edge's planar bounding box (plus a node for the grid's rounding)."""
    r2 = r * r
    ny, nx = index.shape
    for e in range(len(a)):
        j0 = max(0, int(np.floor((min(a2[e, 0], b2[e, 0]) - r - x0) / h)) - 1)
        j1 = min(nx - 1, int(np.ceil((max(a2[e, 0], b2[e, 0]) + r - x0) / h)) + 1)
        i0 = max(0, int(np.floor((min(a2[e, 1], b2[e, 1]) - r - y0) / h)) - 1)
        i1 = min(ny - 1, int(np.ceil((max(a2[e, 1], b2[e, 1]) + r - y0) / h)) + 1)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                k = index[i, j]
                if k < 0 or covered[k]:
                    continue
                if _within(points[k], a[e], b[e], r2):
                    covered[k] = True
