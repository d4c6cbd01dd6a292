"""Matplotlib figures of the reconstruction: the point cloud, the surface, and localized residues."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_point_cloud", "plot_grid_map"]


def plot_point_cloud(points, colors=None, *, residues=(), truth=(), max_points: int = 40_000, axes=None,
                     title: str = ""):
    """Top view and side view of a point cloud, with localized residues (yellow) and, when given,
    the true outlines (cyan, dashed), as in thesis Fig. 6.6."""
    pts = np.asarray(points, float)
    if axes is None:
        fig = plt.figure(figsize=(12, 5.2), layout="constrained")
        axes = [fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2, projection="3d")]
    step = max(1, len(pts) // max_points)
    p = pts[::step]
    c = None if colors is None else np.asarray(colors)[::step] / 255.0
    top, side = axes
    top.scatter(p[:, 0], p[:, 1], s=0.3, c=c if c is not None else p[:, 2], cmap=None if c is not None else "viridis")
    for r in truth:
        ring = np.vstack([r.contour, r.contour[:1]])
        top.plot(ring[:, 0], ring[:, 1], "--", color="cyan", lw=1.2)
    for r in residues:
        ring = np.vstack([r.contour, r.contour[:1]])
        top.plot(ring[:, 0], ring[:, 1], color="yellow", lw=1.5)
        top.text(*r.centroid[:2], f"#{r.id}", color="yellow", ha="center", va="center", fontsize=9)
    top.set_aspect("equal")
    top.set_xlabel("x [mm]")
    top.set_ylabel("y [mm]")
    top.set_title(title or f"{len(pts)} points, top view")
    side.scatter(p[:, 0], p[:, 1], p[:, 2], s=0.2, c=c if c is not None else p[:, 2])
    for r in residues:
        side.scatter(r.interior[::4, 0], r.interior[::4, 1], r.interior[::4, 2] + 0.05, s=0.5, color="lime")
    side.set_xlabel("x [mm]")
    side.set_ylabel("y [mm]")
    side.set_zlabel("z [mm]")
    side.set_title("the cavity and its residues (green)")
    side.view_init(elev=35, azim=-60)
    return axes


def plot_grid_map(grid, extent, residues=(), *, ax=None, title: str = "grid map of tumor hits (Fig. 4.14)"):
    """The 2D binary map on the world XY plane and the extracted contours."""
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 5))
    x0, x1, y0, y1 = extent
    ax.imshow(grid, origin="lower", extent=(x0, x1, y0, y1), cmap="gray", interpolation="nearest")
    for r in residues:
        ring = np.vstack([r.contour, r.contour[:1]])
        ax.plot(ring[:, 0], ring[:, 1], color="red", lw=1.2)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(title)
    return ax
