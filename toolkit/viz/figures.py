"""Matplotlib figures of the phantom and its residues."""

from __future__ import annotations

import matplotlib.patheffects as pe
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

__all__ = ["plot_texture", "plot_height_map", "plot_cross_section", "plot_residue_outlines", "phantom_figure",
           "contact_sheet"]

RESIDUE_COLOURS = ["#ffd700", "#00e5ff", "#ff5cf4", "#ffffff"]


def _axes(ax):
    if ax is None:
        _, ax = plt.subplots()
    return ax


def _rim(ax, phantom, **kw):
    t = np.linspace(0, 2 * np.pi, 361)
    r = phantom.rim_radius_mm
    ax.plot(r * np.cos(t), r * np.sin(t), **{"color": "white", "lw": 1, "ls": "--", **kw})


def plot_texture(phantom, *, ax=None, outlines: bool = True):
    """Top view of the texture in world coordinates, with the rim and residue outlines."""
    ax = _axes(ax)
    ax.imshow(phantom.texture, extent=phantom.texture_extent, origin="upper", interpolation="antialiased")
    _rim(ax, phantom)
    if outlines:
        for i, res in enumerate(phantom.residues):
            poly = np.vstack([res.polygon, res.polygon[:1]])
            colour = RESIDUE_COLOURS[i % len(RESIDUE_COLOURS)]
            ax.plot(poly[:, 0], poly[:, 1], color=colour, lw=1)
            ax.annotate(f"#{res.id}", (poly[:, 0].mean(), poly[:, 1].max() + 0.4), color=colour, fontsize=10,
                        weight="bold", ha="center", va="bottom",
                        path_effects=[pe.withStroke(linewidth=2.5, foreground="black")])
    ax.set(xlabel="x [mm]", ylabel="y [mm]", title=f"phantom '{phantom.name}': texture (top view)")
    ax.set_aspect("equal")
    return ax


def plot_height_map(phantom, *, ax=None, resolution_mm: float = 0.1):
    """Height map z(x, y) of the cavity wall, with the residue outlines."""
    ax = _axes(ax)
    r = phantom.rim_radius_mm + 1.0
    g = np.arange(-r, r + resolution_mm, resolution_mm)
    gx, gy = np.meshgrid(g, g)
    z = np.where(phantom.is_inside_rim(gx, gy), phantom.height(gx, gy), np.nan)
    im = ax.imshow(z, extent=(g[0], g[-1], g[0], g[-1]), origin="lower", cmap="viridis")
    ax.contour(gx, gy, z, levels=np.arange(-7, 0, 1.0), colors="k", linewidths=0.4)
    for res in phantom.residues:
        poly = np.vstack([res.polygon, res.polygon[:1]])
        ax.plot(poly[:, 0], poly[:, 1], color="#39ff14", lw=1)
    ax.figure.colorbar(im, ax=ax, label="z [mm]", shrink=0.8)
    ax.set(xlabel="x [mm]", ylabel="y [mm]", title="height map (rim at z = 0)")
    ax.set_aspect("equal")
    return ax


def plot_cross_section(phantom, *, ax=None, y_mm: float = 0.0):
    """Profile z(x) along y = ``y_mm``: the spherical cap and the wall's roughness."""
    ax = _axes(ax)
    x = np.linspace(-phantom.rim_radius_mm - 2, phantom.rim_radius_mm + 2, 2000)
    z = phantom.height(x, np.full_like(x, y_mm))
    R, zc = phantom.curvature_radius_mm, phantom.curvature_radius_mm - phantom.depth_mm
    inside = np.abs(x) < phantom.rim_radius_mm
    cap = np.where(inside, zc - np.sqrt(np.maximum(R**2 - x**2 - y_mm**2, 0)), 0.0)
    ax.plot(x, cap, color="0.6", lw=1, label="ideal cap")
    ax.plot(x, z, color="C3", lw=1, label="phantom wall")
    ax.set(xlabel="x [mm]", ylabel="z [mm]", title=f"cross-section at y = {y_mm:g} mm")
    ax.set_aspect("equal")
    ax.legend(loc="lower right", fontsize=8)
    return ax


def plot_residue_outlines(residues, *, ax=None):
    """Each residue's outline on its own guidance plane, with area and circularity."""
    ax = _axes(ax)
    offset = 0.0
    for i, res in enumerate(residues):
        poly = res.outline_2d - res.outline_2d.mean(axis=0)
        poly = np.vstack([poly, poly[:1]])
        width = np.ptp(poly[:, 0])
        shifted = poly + [offset + width / 2, 0.0]
        ax.fill(shifted[:, 0], shifted[:, 1], color="#3ccc55", alpha=0.6)
        ax.plot(shifted[:, 0], shifted[:, 1], color="k", lw=0.8)
        ax.text(offset + width / 2, poly[:, 1].min() - 0.8,
                f"#{res.id} {res.label}\nA = {res.area_mm2:.2f} mm²\nf_circ = {res.circularity:.2f}",
                ha="center", va="top", fontsize=8)
        offset += width + 2.0
    ax.set(xlabel="guidance-plane u [mm]", ylabel="v [mm]", title="residues on their guidance planes")
    ax.set_aspect("equal")
    ax.margins(0.1, 0.35)
    return ax


def phantom_figure(phantom) -> Figure:
    """A four-panel overview: texture, height map, cross-section and residue outlines."""
    fig = plt.figure(figsize=(13, 9.5), layout="constrained")
    grid = fig.add_gridspec(2, 2, height_ratios=[1.4, 1])
    plot_texture(phantom, ax=fig.add_subplot(grid[0, 0]))
    plot_height_map(phantom, ax=fig.add_subplot(grid[0, 1]))
    plot_cross_section(phantom, ax=fig.add_subplot(grid[1, 0]))
    plot_residue_outlines(phantom.residues, ax=fig.add_subplot(grid[1, 1]))
    return fig


def _grid_index(values: np.ndarray) -> tuple[np.ndarray, int]:
    """Row or column index of scattered grid coordinates: values closer than a third of the
    largest gap share an index (believed camera centres scatter by a millimetre or so)."""
    order = np.sort(values)
    gaps = np.diff(order)
    if len(gaps) == 0 or gaps.max() <= 0:
        return np.zeros(len(values), int), 1
    breaks = order[1:][gaps > gaps.max() / 3.0]
    return np.searchsorted(breaks, values, side="right"), len(breaks) + 1


def contact_sheet(frames, *, tile_px: int = 150) -> np.ndarray:
    """The frames of a raster scan as one RGB image, laid out like a map.

    Tiles sit where the frames' (believed) camera centres are: world +x to the right, +y up.
    """
    import cv2

    centres = np.array([f.world_from_camera[:3, 3] for f in frames]).reshape(-1, 3)
    cols, n_cols = _grid_index(centres[:, 0])
    rows, n_rows = _grid_index(centres[:, 1])
    sheet = np.zeros((n_rows * tile_px, n_cols * tile_px, 3), np.uint8)
    for f, col, r in zip(frames, cols, rows):
        row = n_rows - 1 - int(r)
        img = f.image if f.image.ndim == 3 else np.dstack([f.image] * 3)
        sheet[row * tile_px:(row + 1) * tile_px, col * tile_px:(col + 1) * tile_px] = cv2.resize(img, (tile_px, tile_px))
    return sheet
