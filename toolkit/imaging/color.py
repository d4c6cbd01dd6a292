"""Colour segmentation: the green lotion residues of the visible-light phantom (thesis §6.1.1)."""

from __future__ import annotations

import cv2
import numpy as np

from .._validate import as_finite_float
from ._image import as_image
from .field import find_field, resolve_field
from .regions import Segmentation, check_sizes, open_close, regions_from_mask

__all__ = ["segment_color"]


def segment_color(rgb, *, hue_deg=(80.0, 170.0), min_saturation: float = 0.3, min_value: float = 0.12,
                  median_px: int = 5, open_px: int = 7, close_px: int = 15, min_area_px: int = 50,
                  fov="auto") -> Segmentation:
    """Green residues of the visible-light phantom in an SFE colour frame (thesis section 6.1.1).

    A pixel is residue when its hue lies in ``hue_deg`` (green lotion: about 130°), it is
    saturated at least ``min_saturation`` and bright at least ``min_value`` (HSV, 0-1).
    Shading changes brightness but not hue, and specular highlights are white (unsaturated),
    so neither is taken for residue. The mask is median-filtered, opened and closed as in the
    fluorescence routine.

    Parameters
    ----------
    rgb : (H, W, 3) array_like
        Colour frame, uint8, uint16 or float.
    hue_deg : (float, float)
        Hue range [degrees, 0-360].
    min_saturation, min_value : float
        HSV thresholds in [0, 1].
    median_px, open_px, close_px, min_area_px : int
        As in :func:`segment_fluorescence`.
    fov : "auto", None or (H, W) bool array_like
        The field of view.

    Returns
    -------
    Segmentation
        T/B ratios are NaN: a colour frame has no fluorescence. ``steps`` holds ``hsv``,
        ``hue_mask``, ``opened``, ``closed`` and ``final``.

    Examples
    --------
    >>> img = np.full((80, 80, 3), (200, 120, 110), np.uint8)
    >>> img[20:50, 30:60] = (50, 200, 80)
    >>> seg = segment_color(img, fov=None)
    >>> seg.n_regions, seg.regions[0].area_px  # the 7 x 7 opening rounds the 900-pixel square's corners
    (1, 884)
    """
    img = as_image(rgb, "rgb", min_size=16)
    if img.ndim != 3:
        raise ValueError(f"rgb must be an (H, W, 3) colour image, got shape {img.shape}")
    try:
        lo, hi = (float(h) for h in hue_deg)
    except (TypeError, ValueError):
        raise TypeError(f"hue_deg must be a pair of numbers (degrees), got {hue_deg!r}") from None
    smin = as_finite_float(min_saturation, "min_saturation")
    vmin = as_finite_float(min_value, "min_value")
    median_px, open_px, close_px, min_area_px = check_sizes(median_px, open_px, close_px, min_area_px)
    field = resolve_field(fov, img.shape[:2])
    if field is None:
        field = find_field(img)
    u8 = np.clip(img + 0.5, 0, 255).astype(np.uint8)
    hsv = cv2.cvtColor(u8, cv2.COLOR_RGB2HSV_FULL)  # hue 0-255 for 0-360 degrees
    hue = hsv[..., 0].astype(np.float32) * (360.0 / 256.0)
    inside = (hue >= lo) & (hue <= hi) if lo <= hi else (hue >= lo) | (hue <= hi)
    mask = (inside & (hsv[..., 1] >= smin * 255) & (hsv[..., 2] >= vmin * 255) & field).astype(np.uint8) * 255
    steps: dict = {"hsv": hsv, "hue_mask": mask.astype(bool)}
    if median_px > 1:
        mask = cv2.medianBlur(mask, median_px)
    closed = open_close(mask, open_px, close_px, steps) & field
    steps["closed"] = closed
    return regions_from_mask(closed, field, red_s=None, corrected=None, exclude=np.zeros_like(closed), band_px=1,
                       min_area_px=min_area_px, min_tb=None, method="color", steps=steps)
