"""Fluorescence crosstalk correction and signal-to-noise (thesis section 4.2.4, eqs. 4.13-4.14)."""

from __future__ import annotations

import cv2
import numpy as np

from .._validate import as_finite_float

__all__ = ["correct_crosstalk", "correct_crosstalk_channels", "snr_db"]


def correct_crosstalk(rgb, *, b: float = 0.7, g: float = 0.3) -> np.ndarray:
    """Red channel corrected for reflectance and autofluorescence leaking in (eqs. 4.13-4.14).

    ``f_CF = f_R / (b f_B + g f_G)`` and ``f_R' = f_R * f_CF``, with the thesis' b = 0.7 and
    g = 0.3. Returns a float32 image scaled back to the input red channel's range.
    """
    img = np.asarray(rgb)
    if img.ndim != 3 or img.shape[2] != 3 or img.size == 0:
        raise ValueError(f"rgb must be an (H, W, 3) image, got shape {img.shape}")
    bw = as_finite_float(b, "b")
    gw = as_finite_float(g, "g")
    f = img if img.dtype == np.float32 else img.astype(np.float32)
    if not np.isfinite(float(f.sum(dtype=np.float64))):
        raise ValueError("rgb must be finite, got NaN or inf")
    red, green, blue = cv2.split(f)
    return correct_crosstalk_channels(red, green, blue, b=bw, g=gw)


def correct_crosstalk_channels(red, green, blue, *, b: float = 0.7, g: float = 0.3) -> np.ndarray:
    """:func:`correct_crosstalk` on channels already split: float32 (H, W) arrays, taken as they are.

    The step inside :func:`~toolkit.imaging.segment_fluorescence`, which has checked and split
    the frame already; the result is rescaled to the red channel's maximum.
    """
    denom = cv2.max(cv2.addWeighted(blue, b, green, g, 0.0), 1.0)
    out = cv2.divide(cv2.multiply(red, red), denom)  # f_R * f_CF with f_CF = f_R / (b f_B + g f_G)
    top = cv2.minMaxLoc(out)[1]
    return cv2.multiply(out, cv2.minMaxLoc(red)[1] / top) if top > 0 else out


def snr_db(image, mask) -> float:
    """Signal-to-noise by the 10-log rule: 10 log10(mean(signal) / std(background)).

    ``mask`` marks the signal (tumor) pixels; the rest of the non-zero field is background.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 3:
        img = img[..., 0]
    m = np.asarray(mask, bool)
    if m.shape != img.shape:
        raise ValueError(f"mask must have shape {img.shape}, got {m.shape}")
    background = img[~m & (img > 0)]
    if not m.any() or background.size < 2:
        raise ValueError("mask must mark some signal pixels and leave background pixels")
    return float(10.0 * np.log10(img[m].mean() / max(background.std(), 1e-9)))
