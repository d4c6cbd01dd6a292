"""Matplotlib figures of SFE imaging: segmentations, their steps, and the T/B table."""

from __future__ import annotations

import matplotlib.patheffects as pe
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_segmentation", "plot_segmentation_steps", "segmentation_table"]

_OUTLINE = [pe.withStroke(linewidth=2.5, foreground="black")]


def _show(ax, image, title=None, **kw):
    img = np.asarray(image)
    if img.dtype != np.uint8 and img.ndim == 3:
        img = np.clip(img / max(float(img.max()), 1e-9), 0, 1)
    ax.imshow(img, **kw)
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)


def plot_segmentation(rgb, segmentation, *, ax=None, truth=None, band: bool = True, title: str | None = None):
    """The frame with the segmented contours (yellow), the T/B background band (grey, Fig. 4.9),
    each region's T/B, and optionally the true tumor outline (cyan, dashed)."""
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 5))
    _show(ax, rgb, title)
    if band and segmentation.band.any():
        overlay = np.zeros(segmentation.band.shape + (4,))
        overlay[segmentation.band] = (0.8, 0.8, 0.8, 0.45)
        ax.imshow(overlay)
    if truth is not None and np.asarray(truth).any():
        ax.contour(np.asarray(truth, float), [0.5], colors="cyan", linewidths=1.0, linestyles="--")
    for reg in segmentation.regions:
        c = np.vstack([reg.contour, reg.contour[:1]])
        ax.plot(c[:, 0], c[:, 1], color="yellow", lw=1.4)
        label = f"#{reg.label}" + ("" if np.isnan(reg.tb_ratio) else f"  T/B {reg.tb_ratio:.2f}")
        ax.text(reg.centroid[0], reg.centroid[1], label, color="yellow", fontsize=8, ha="center",
                path_effects=_OUTLINE)
    return ax


def plot_segmentation_steps(rgb, segmentation, *, axes=None):
    """The routine of Fig. 4.4 step by step (after Figs. 4.5-4.8): input, red channel,
    crosstalk-corrected, smoothed (or normalised), the Chan-Vese zero crossing, opened, closed,
    and the final regions with their band."""
    st = segmentation.steps
    panels = [("input", rgb), ("red channel (fluorescence)", np.asarray(rgb)[..., 0] if np.ndim(rgb) == 3 else rgb),
              ("crosstalk-corrected (eq. 4.14)", st["corrected"]), ("3x3 median", st["smoothed"])]
    if "normalised" in st:
        panels.append(("background-normalised, reflections out", st["normalised"]))
    cv = st["chan_vese"]
    if segmentation.method == "adaptive":  # candidates first, Chan-Vese in each one's window, shapes kept
        panels += [("candidates: Otsu split and 3 sigma, opened by reconstruction", st["candidates"]),
                   (f"Chan-Vese in each candidate's window (up to {cv.n_iter} iterations)", st["zero_crossing"]),
                   ("closing by reconstruction", st["closed"])]
    else:
        panels += [(f"zero crossing after {cv.n_iter} Chan-Vese iterations", st["zero_crossing"]),
                   ("opening", st["opened"]), ("closing", st["closed"])]
    n = len(panels) + 1
    if axes is None:
        cols = 3
        _, axes = plt.subplots(int(np.ceil(n / cols)), cols, figsize=(4 * cols, 4 * np.ceil(n / cols)),
                               layout="constrained")
    axes = np.ravel(axes)
    for ax, (title, img) in zip(axes, panels):
        _show(ax, img, title, cmap="gray" if np.ndim(img) == 2 else None)
    plot_segmentation(rgb, segmentation, ax=axes[len(panels)], title="final contours, T/B band (Fig. 4.9)")
    for ax in axes[n:]:
        ax.set_axis_off()
    return axes


def segmentation_table(segmentations, names=None):
    """One row per region of each segmentation: frame, region, area, centroid and T/B (pandas)."""
    import pandas as pd

    tables = []
    for k, seg in enumerate(segmentations):
        t = seg.to_frame().reset_index()
        t.insert(0, "frame", names[k] if names is not None else k)
        tables.append(t)
    columns = ["frame", "region", "area_px", "centroid_x", "centroid_y", "tb_ratio", "tb_ratio_corrected"]
    if not tables:
        return pd.DataFrame(columns=columns)
    return pd.concat(tables, ignore_index=True)[columns].round(
        {"centroid_x": 1, "centroid_y": 1, "tb_ratio": 2, "tb_ratio_corrected": 2})
