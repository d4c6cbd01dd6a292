"""The phantom's procedural brain texture: mottled pink-grey tissue, sulci, a branching vessel network.

The texture covers the phantom top-down (pixel ``(col, row)`` is world ``(x, y)``, rows from +y
down); :func:`blur_region` washes a disc of it out, the feature-sparse patches of thesis trial #7.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy import ndimage

__all__ = ["TISSUE_RGB", "VESSEL_RGB", "CAPILLARY_RGB", "blur_region", "brain_texture", "smooth_noise"]

TISSUE_RGB = np.array([0.80, 0.63, 0.62])
VESSEL_RGB = np.array([0.42, 0.09, 0.13])
CAPILLARY_RGB = np.array([0.60, 0.24, 0.27])


def smooth_noise(rng: np.random.Generator, shape, sigma_px: float) -> np.ndarray:
    """Gaussian-filtered white noise with unit standard deviation (coarse grid, then resized)."""
    factor = max(1.0, sigma_px / 3.0)
    small = (max(4, int(np.ceil(shape[0] / factor))), max(4, int(np.ceil(shape[1] / factor))))
    field = ndimage.gaussian_filter(rng.standard_normal(small), sigma_px / factor, mode="wrap")
    field = cv2.resize(field.astype(np.float32), (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)
    return (field - field.mean()) / (field.std() + 1e-12)



def brain_texture(rng: np.random.Generator, n_px: int, ppm: float):
    """Brain-like RGB texture in [0, 1]: mottled pink-grey tissue, sulci, vessels, capillaries."""
    shape = (n_px, n_px)
    grey = 0.55 + 0.45 * (0.5 + 0.5 * np.tanh(smooth_noise(rng, shape, 5.0 * ppm)))  # saturation
    bright = 1.0 + 0.07 * smooth_noise(rng, shape, 2.0 * ppm) + 0.05 * smooth_noise(rng, shape, 0.5 * ppm)
    bright += 0.03 * smooth_noise(rng, shape, 0.06 * ppm)
    mean_grey = TISSUE_RGB.mean()
    tissue = mean_grey + (TISSUE_RGB[None, None, :] - mean_grey) * grey[..., None]
    # sulci: meandering dark lines along zero crossings of band-pass noise
    band = smooth_noise(rng, shape, 1.1 * ppm)
    sulci = np.exp(-((band / 0.09) ** 2))
    bright *= 1.0 - 0.18 * sulci
    img = tissue * bright[..., None]

    alpha = np.zeros(shape, np.float32)  # vessel opacity
    shade = np.zeros(shape, np.float32)  # 1: large vessel colour, 0: capillary colour
    half = n_px / ppm / 2.0
    segments = []
    for _ in range(9):  # large vessels entering from outside the field
        a = rng.uniform(0, 2 * np.pi)
        start = 1.05 * half * np.array([np.cos(a), np.sin(a)])
        _tx_grow(rng, segments, start, a + np.pi + rng.normal(0, 0.35), rng.uniform(0.3, 0.45), half)
    # medium trees and capillaries start on jittered grids, so no region is left bare
    for start in _jittered_grid(rng, 6, half):
        _tx_grow(rng, segments, start, rng.uniform(0, 2 * np.pi), rng.uniform(0.12, 0.22), half)
    for start in _jittered_grid(rng, 16, half):
        _tx_grow(rng, segments, start, rng.uniform(0, 2 * np.pi), rng.uniform(0.04, 0.08), half)
    seg = np.array(segments)  # (S, 5): x0, y0, x1, y1, width [mm]
    seg = seg[np.argsort(seg[:, 4], kind="stable")]  # thin first, so large vessels lie on top
    shift = 4
    scale = ppm * (1 << shift)
    ends = np.rint(np.column_stack([(seg[:, 0] + half), (half - seg[:, 1]), (seg[:, 2] + half), (half - seg[:, 3])])
                   * scale).astype(int).tolist()
    thick = np.maximum(1, np.rint(seg[:, 4] * ppm)).astype(int).tolist()
    opacity = np.minimum(1.0, 0.4 + 2.5 * seg[:, 4]).tolist()
    tone = np.minimum(1.0, seg[:, 4] / 0.25).tolist()
    for (x0, y0, x1, y1), th, a, t in zip(ends, thick, opacity, tone):
        cv2.line(alpha, (x0, y0), (x1, y1), a, th, cv2.LINE_AA, shift)
        cv2.line(shade, (x0, y0), (x1, y1), t, th, cv2.LINE_AA, shift)
    alpha = cv2.GaussianBlur(alpha, (0, 0), 0.6)
    shade = cv2.GaussianBlur(shade, (0, 0), 0.6)
    colour = shade[..., None] * VESSEL_RGB + (1 - shade[..., None]) * CAPILLARY_RGB
    img = img * (1 - alpha[..., None]) + colour * alpha[..., None]
    return np.clip(img, 0.0, 1.0)



def _jittered_grid(rng, n: int, half: float) -> np.ndarray:
    """One random point in each cell of an n x n grid over [-half, half]^2."""
    cell = 2 * half / n
    i, j = np.meshgrid(np.arange(n), np.arange(n))
    corner = np.column_stack([i.ravel(), j.ravel()]) * cell - half
    return corner + rng.uniform(0, cell, (n * n, 2))



def _tx_grow(rng, segments, start, heading, width, half):
    """Grow one branching vessel tree by a random walk with bifurcations; append segments."""
    stack = [(float(start[0]), float(start[1]), float(heading), float(width))]
    step = 0.25
    bound = 1.1 * half
    while stack and len(segments) < 60000:
        x, y, h, w = stack.pop()
        travelled = 0.0
        max_len = 2.0 + 40.0 * w
        n_steps = int(max_len / step) + 2  # the walk ends by then
        turns = iter(rng.normal(0, 0.16, n_steps).tolist())
        draws = iter(rng.random(n_steps).tolist())
        while w > 0.03 and travelled < max_len and abs(x) < bound and abs(y) < bound:
            h += next(turns)
            nx, ny = x + step * math.cos(h), y + step * math.sin(h)
            segments.append((x, y, nx, ny, w))
            travelled += step
            if next(draws) < 0.06 + 0.1 * (w < 0.15):
                side = 1.0 if rng.random() < 0.5 else -1.0
                stack.append((nx, ny, h + side * rng.uniform(0.5, 1.1), w * rng.uniform(0.5, 0.75)))
                w *= rng.uniform(0.85, 0.95)
                h -= side * rng.uniform(0.1, 0.3)
            w *= 0.996
            x, y = nx, ny



def blur_region(texture: np.ndarray, region: dict, ppm: float, half: float) -> np.ndarray:
    """The texture with a disc washed out: blurred to its local mean, so no feature survives there.

    ``region``: ``{"center_mm": [x, y], "radius_mm": r}``; the edge fades over 1 mm.
    """
    import cv2

    cx, cy = (float(v) for v in region["center_mm"])
    r = float(region["radius_mm"])
    n = texture.shape[0]
    coords = (np.arange(n) + 0.5) / ppm - half
    X, Y = np.meshgrid(coords, -coords)  # rows run from +y (top) to -y, as the texture does
    dist = np.hypot(X - cx, Y - cy)
    weight = np.clip((r + 0.5 - dist) / 1.0, 0.0, 1.0)[..., None].astype(np.float32)
    # blur only the disc's box and the kernel's reach around it (OpenCV's float kernel reaches
    # 4 std): the same values there as blurring the whole texture, at a fraction of the cost
    sigma = 1.5 * ppm
    rows, cols = np.nonzero(weight[..., 0] > 0)
    out = np.array(texture, dtype=np.result_type(texture.dtype, np.float32))
    if rows.size == 0:
        return out
    reach = int(np.ceil(4 * sigma)) + 2
    r0, r1 = max(rows.min() - reach, 0), min(rows.max() + 1 + reach, n)
    c0, c1 = max(cols.min() - reach, 0), min(cols.max() + 1 + reach, texture.shape[1])
    box = (slice(r0, r1), slice(c0, c1))
    blurred = cv2.GaussianBlur(np.ascontiguousarray(texture[box], np.float32), (0, 0), sigma)
    if r0 > 0 or c0 > 0 or r1 < n or c1 < texture.shape[1]:  # the kernel reaches past the box's inner edges
        inner = (slice(rows.min() - r0, rows.max() + 1 - r0), slice(cols.min() - c0, cols.max() + 1 - c0))
        w = weight[box][inner]
        region_box = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))
        out[region_box] = texture[region_box] * (1.0 - w) + blurred[inner] * w
        return out
    return texture * (1.0 - weight) + blurred * weight
