"""Input checks for images: every imaging function accepts the same kinds of image."""

from __future__ import annotations

import numpy as np

__all__ = ["as_image", "as_uint8"]


def as_image(image, name: str = "image", *, min_size: int = 8) -> np.ndarray:
    """``image`` as float32 on the 8-bit scale 0-255, (H, W) grey or (H, W, 3) RGB.

    uint8 is taken as is, uint16 is divided by 257, and float images are taken as 0-1 when
    their maximum is at most 1 and as 0-255 otherwise. Anything else is a ``TypeError``; an
    empty or too small image, a wrong shape, or NaN and inf are a ``ValueError``.
    """
    if image is None:
        raise TypeError(f"{name} must be an image array, got None")
    img = np.asarray(image)
    if img.dtype == bool or not (img.dtype in (np.uint8, np.uint16) or np.issubdtype(img.dtype, np.floating)):
        raise TypeError(f"{name} must be uint8, uint16 or float, got {img.dtype}")
    if img.size == 0:
        raise ValueError(f"{name} must not be empty, got shape {img.shape}")
    if img.ndim == 3 and img.shape[2] == 4:
        raise ValueError(f"{name} must be an (H, W) grey or (H, W, 3) RGB image, got an RGBA image {img.shape}: "
                         f"drop its alpha channel ({name}[..., :3])")
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise ValueError(f"{name} must be an (H, W) grey or (H, W, 3) RGB image, got shape {img.shape}")
    if min(img.shape[:2]) < min_size:
        raise ValueError(f"{name} must be at least {min_size} x {min_size} pixels, got shape {img.shape}")
    if img.dtype == np.uint8:
        return img.astype(np.float32)
    if img.dtype == np.uint16:
        return img.astype(np.float32) * np.float32(1.0 / 257.0)
    out = img.astype(np.float32)
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name} must be finite, got NaN or inf")
    if out.min() < 0:
        raise ValueError(f"{name} must not be negative, got minimum {float(out.min()):g}")
    return out * np.float32(255.0) if out.max() <= 1.0 else out


def as_uint8(image, name: str = "image", *, rgb: bool = False) -> np.ndarray:
    """``image`` as uint8 on the 8-bit scale (see :func:`as_image`); ``rgb``: grey is repeated."""
    img = np.asarray(image)
    if img.dtype == np.uint8 and img.ndim in (2, 3) and img.size and (img.ndim == 2 or img.shape[2] == 3):
        out = img
    else:
        out = np.clip(as_image(img, name, min_size=1) + 0.5, 0, 255).astype(np.uint8)
    if out.ndim == 3 and out.shape[2] != 3:
        raise ValueError(f"{name} must be an (H, W) grey or (H, W, 3) RGB image, got shape {out.shape}")
    if rgb and out.ndim == 2:
        out = np.dstack([out] * 3)
    return out
