"""Coverage as the tool meets tissue: the residue's surface points within the tool radius of the path, in 3D.

On a curved wall a disc that covers a point on the guidance plane can miss it on the surface:
the surface rises or falls between the path and the point, and the 3D distance is the planar
one times up to ``sqrt(1 + slope^2)``. :func:`planning_radius` gives the radius to plan with so
that planar coverage implies surface coverage, and :class:`SurfaceSamples` measures the result.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from scipy.spatial import cKDTree

from ..geometry import split_edges

__all__ = ["SurfaceSamples", "planning_radius"]

# a path resampled every 0.25 mm overstates a sample's distance by at most 0.25^2 / (8 r) (5 um at r = 1.5)
_PATH_STEP_MM = 0.25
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
    """

    def __init__(self, region, lift):
        area = float(region.area)
        self.spacing = max(0.05, math.sqrt(area / _MAX_SAMPLES))
        x0, y0, x1, y1 = region.bounds
        h = self.spacing
        gx, gy = np.meshgrid(np.arange(x0 + h / 2, x1, h), np.arange(y0 + h / 2, y1, h))
        gx, gy = gx.ravel(), gy.ravel()
        inside = shapely.contains_xy(region, gx, gy)
        uv = np.column_stack([gx[inside], gy[inside]])
        if len(uv) == 0:
            uv = np.asarray(region.representative_point().coords)
        self.uv = uv
        self.points = lift(uv)

    def distances(self, segments, *, step: float | None = None, bound: float = np.inf) -> np.ndarray:
        """Each sample's distance [mm] to the nearest point of the path resampled every ``step``
        (never less than the true distance to the path); ``inf`` beyond ``bound``."""
        step = step if step is not None else _PATH_STEP_MM
        path = np.vstack([split_edges(g, np.maximum(1, np.ceil(np.linalg.norm(np.diff(g, axis=0), axis=1) / step)
                                                    .astype(int))) if len(g) > 1 else g for g in segments])
        d, _ = cKDTree(path).query(self.points, k=1, distance_upper_bound=bound * (1 + 1e-9))
        return d

    def coverage(self, segments, tool_radius: float) -> tuple[float, np.ndarray]:
        """(share of the samples within ``tool_radius`` of the path in 3D, mask of the missed ones)."""
        missed = self.distances(segments, bound=tool_radius) > tool_radius
        return 1.0 - float(missed.mean()), missed
