"""The adapter's colour markers in a webcam image (thesis §5.3.1, Fig. 5.6: segmentation then centroid).

A marker is a ball, lit from one side, so its colour is strongest on the lit side. A centroid
weighted by colour strength is therefore pulled towards the light, the same way in both
cameras, and that pull survives triangulation as a bias of a tenth of a millimetre. So the
blobs are found by a low threshold on colour dominance (which keeps the dark side), and each
is then located by its *edge*: along 32 rays from the blob's binary centroid, the edge is
where the dominance falls to half-way between the ball's own value 2 px inside and the
background just outside (the 50 % point of a blurred step, whatever the shading), found to
sub-pixel by linear interpolation; a least-squares circle through those edge points gives the
centre. On a strongly shaded 15 px ball it stays within 0.1 px, against a pull of more than
0.2 px for the blueness-weighted centroid (``tests/test_control.py``). ``method="centroid"``
gives the plain binary centroid.

Blobs that are too small, too large or not round (a marker cut by the shaft or the image
border) are dropped, never patched: an occluded marker is missing, not guessed.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

from .._validate import as_finite_float

__all__ = ["detect_markers", "COLORS"]

COLORS = {"red": 0, "green": 1, "blue": 2}


def _image(image) -> np.ndarray:
    img = getattr(image, "image", image)
    img = np.asarray(img)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be a uint8 (H, W, 3) RGB array, got {img.dtype} {img.shape}")
    return img


def detect_markers(image, *, color: str = "blue", method: str = "edge", min_dominance: float = 40.0,
                   min_value: float = 60.0, min_area_px: int = 12, max_area_px: int = 5000, min_fill: float = 0.6,
                   return_areas: bool = False):
    """Centroids (M, 2) [px, (u, v)] of the colour markers in an RGB image.

    Parameters
    ----------
    image : (H, W, 3) uint8 array, or anything with such an ``image``
    color : {"blue", "green", "red"}
        The markers' colour channel.
    method : {"edge", "centroid"}
        Sub-pixel edge points and a circle fit (default), or the binary mask's centroid.
    min_dominance : float
        A pixel is marker when its ``color`` channel exceeds both others by this much [grey levels].
    min_value : float
        ... and the channel itself exceeds this.
    min_area_px, max_area_px : int
        Blob sizes accepted.
    min_fill : float
        A blob must fill at least this share of its minimum enclosing circle (a ball's image
        fills about 0.9; a half-hidden one less).
    return_areas : bool
        Also return each blob's area [px].

    Returns
    -------
    (M, 2) float array
        Binary-mask centroids, sorted by u. Fewer rows when markers are missing or occluded;
        never invented ones.

    Examples
    --------
    >>> img = np.zeros((40, 60, 3), np.uint8)
    >>> _ = cv2.circle(img, (20, 15), 5, (20, 40, 230), -1)
    >>> detect_markers(img).round(2).tolist()
    [[20.0, 15.0]]
    """
    img = _image(image)
    if color not in COLORS:
        raise ValueError(f"color must be one of {sorted(COLORS)}, got {color!r}")
    if method not in ("edge", "centroid"):
        raise ValueError(f"method must be 'edge' or 'centroid', got {method!r}")
    dom = as_finite_float(min_dominance, "min_dominance")
    val = as_finite_float(min_value, "min_value")
    c = COLORS[color]
    dom_f, mask = _mk_dominance(np.ascontiguousarray(img), c, dom, val)
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    # the blobs' tests on all of them at once: noise makes hundreds of one-pixel blobs
    x, y, w, h, area = stats[1:].T
    radius = 0.5 * np.maximum(w, h)  # roundness: the blob against the circle through its extent
    ok = (min_area_px <= area) & (area <= max_area_px) & (area >= min_fill * np.pi * radius * radius)
    ok &= (x != 0) & (y != 0) & (x + w < img.shape[1]) & (y + h < img.shape[0])  # not cut by the border
    keep = (np.flatnonzero(ok) + 1).tolist()
    pts = centroids[keep].reshape(-1, 2) if keep else np.zeros((0, 2))
    if method == "edge" and keep:
        for row, k in enumerate(keep):
            x, y, w, h, area = stats[k]
            fit = _edge_circle(dom_f, pts[row], float(np.sqrt(area / np.pi)))
            if fit is not None and np.hypot(*(fit - pts[row])) < 0.25 * max(w, h):
                pts[row] = fit
    areas = stats[keep, cv2.CC_STAT_AREA].astype(float) if keep else np.zeros(0)
    order = np.argsort(pts[:, 0], kind="stable")
    return (pts[order], areas[order]) if return_areas else pts[order]


@numba.njit(cache=True, nogil=True)
def _mk_dominance(img, c, min_dominance, min_value):
    """In one pass: how far channel ``c`` exceeds the larger other channel (float32), and the
    marker mask (uint8 0/1) where that is above ``min_dominance`` and the channel above ``min_value``."""
    h, w = img.shape[0], img.shape[1]
    a, b = (1, 2) if c == 0 else ((0, 2) if c == 1 else (0, 1))
    dom = np.empty((h, w), np.float32)
    mask = np.empty((h, w), np.uint8)
    for i in range(h):
        for j in range(w):
            v = np.int64(img[i, j, c])
            d = v - max(np.int64(img[i, j, a]), np.int64(img[i, j, b]))
            dom[i, j] = d
            mask[i, j] = 1 if (d > min_dominance and v > min_value) else 0
    return dom, mask


_ANGLES = np.linspace(0.0, 2.0 * np.pi, 32, endpoint=False)
_DIRS = np.column_stack([np.cos(_ANGLES), np.sin(_ANGLES)])


def _edge_circle(dominance: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray | None:
    """Centre of the circle through the blob's sub-pixel edge points (Kasa fit), or None.

    Along each ray the ball's own level is read 2 px inside the binary edge, close enough to
    the limb that shading has not changed it much, and far enough to be clear of the blur.
    """
    steps = radius + np.linspace(-4.0, 4.0, 81)  # 0.1 px apart, around the binary radius
    steps = steps[steps > 0.5]
    i_in = int(np.searchsorted(steps, radius - 2.0))
    i_out = int(np.searchsorted(steps, radius + 2.5))
    out = _mk_edge_circle(np.ascontiguousarray(dominance, np.float32), float(centre[0]), float(centre[1]), steps,
                          i_in, i_out, _DIRS)
    return None if np.isnan(out[0]) else out


@numba.njit(cache=True)
def _mk_edge_circle(dom, cx, cy, steps, i_in, i_out, dirs):
    """The edge points along each ray (bilinear samples, the border replicated) and the
    least-squares circle through them (normal equations of x^2 + y^2 = 2ax + 2by + c)."""
    h, w = dom.shape
    n = steps.size
    prof = np.empty(n)
    M = np.zeros((3, 3))
    rhs = np.zeros(3)
    count = 0
    for a in range(dirs.shape[0]):
        for k in range(n):
            x = min(max(cx + dirs[a, 0] * steps[k], 0.0), w - 1.0)
            y = min(max(cy + dirs[a, 1] * steps[k], 0.0), h - 1.0)
            x0, y0 = min(int(x), w - 2), min(int(y), h - 2)
            fx, fy = x - x0, y - y0
            prof[k] = ((1 - fy) * ((1 - fx) * dom[y0, x0] + fx * dom[y0, x0 + 1])
                       + fy * ((1 - fx) * dom[y0 + 1, x0] + fx * dom[y0 + 1, x0 + 1]))
        inside = prof[i_in]
        outside = np.median(prof[i_out:])
        if inside - outside < 20:
            continue
        level = 0.5 * (inside + outside)
        for i in range(i_in, n - 1):
            if prof[i] >= level and prof[i + 1] < level:
                f = (prof[i] - level) / (prof[i] - prof[i + 1])
                r = steps[i] + f * (steps[i + 1] - steps[i])
                ex, ey = cx + r * dirs[a, 0], cy + r * dirs[a, 1]
                row = (2 * ex, 2 * ey, 1.0)
                b = ex * ex + ey * ey
                for p in range(3):
                    rhs[p] += row[p] * b
                    for q in range(3):
                        M[p, q] += row[p] * row[q]
                count += 1
                break
    result = np.full(2, np.nan)
    if count < 16:
        return result
    sol = np.linalg.solve(M, rhs)
    result[0], result[1] = sol[0], sol[1]
    return result
