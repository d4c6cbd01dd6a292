"""The SFE's circular field of view in a frame: pixels outside it are never segmented and never
count as background."""

from __future__ import annotations

import functools

import cv2
import numpy as np

from .._validate import as_finite_float
from ._image import as_image

__all__ = ["field_of_view", "find_field", "resolve_field"]


def field_of_view(image, *, threshold: float = 4.0) -> np.ndarray:
    """The SFE's circular field of view in a frame, or every pixel when there is none.

    A frame has a circular field when its four corners are black (mean below ``threshold``
    grey levels). The field is then the disc with the centre and area of the largest bright
    component, shrunk by two pixels so its rim is never mistaken for an edge; dark tissue inside
    stays in the field.

    Examples
    --------
    >>> img = np.zeros((64, 64), np.uint8)
    >>> yy, xx = np.mgrid[:64, :64]
    >>> img[(xx - 31.5) ** 2 + (yy - 31.5) ** 2 < 30 ** 2] = 100
    >>> fov = field_of_view(img)
    >>> bool(fov[32, 32]), bool(fov[0, 0]), bool(fov[32, 1])
    (True, False, False)
    """
    return find_field(as_image(image), as_finite_float(threshold, "threshold")).copy()


def find_field(img: np.ndarray, threshold: float = 4.0) -> np.ndarray:
    """:func:`field_of_view` on a checked float image; found on a 4x smaller copy, discs cached."""
    v = np.maximum(np.maximum(img[..., 0], img[..., 1]), img[..., 2]) if img.ndim == 3 else img
    h, w = v.shape
    c = max(2, min(h, w) // 20)
    corners = [v[:c, :c], v[:c, -c:], v[-c:, :c], v[-c:, -c:]]
    if max(float(k.mean()) for k in corners) >= threshold:
        key = (h, w)
    else:
        f = 4 if min(h, w) >= 64 else 1
        small = cv2.resize(v, (max(w // f, 1), max(h // f, 1)), interpolation=cv2.INTER_AREA)
        bright = (cv2.medianBlur(np.clip(small, 0, 255).astype(np.uint8), 3) >= threshold).astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(bright, connectivity=8)
        if n <= 1:
            return np.zeros((h, w), bool)
        k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        # fill holes (dark tissue) by taking the component's outer contour
        cs, _ = cv2.findContours((labels == k).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        m = cv2.moments(max(cs, key=cv2.contourArea))
        if m["m00"] <= 0:
            return np.zeros((h, w), bool)
        sx, sy = w / small.shape[1], h / small.shape[0]
        cx = (m["m10"] / m["m00"] + 0.5) * sx - 0.5
        cy = (m["m01"] / m["m00"] + 0.5) * sy - 0.5
        radius = np.sqrt(m["m00"] * sx * sy / np.pi) - 2.0
        key = (h, w, round(cx * 2) / 2, round(cy * 2) / 2, round(radius * 2) / 2)
    return _disc_mask(*key)


@functools.lru_cache(maxsize=16)
def _disc_mask(h: int, w: int, cx: float | None = None, cy: float | None = None, r: float | None = None):
    """The field's disc (every pixel without a centre), read-only: frames of one SFE share it."""
    if cx is None:
        disc = np.ones((h, w), bool)
    else:
        yy, xx = np.ogrid[0:h, 0:w]
        disc = (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
    disc.setflags(write=False)
    return disc


def resolve_field(fov, shape) -> np.ndarray:
    """The field-of-view argument resolved to a mask."""
    if isinstance(fov, str):
        if fov != "auto":
            raise ValueError(f"fov must be 'auto', None or a bool mask, got {fov!r}")
        return None
    if fov is None:
        return np.ones(shape, bool)
    m = np.asarray(fov)
    if m.shape != shape:
        raise ValueError(f"fov must have shape {shape}, got {m.shape}")
    return m.astype(bool)
