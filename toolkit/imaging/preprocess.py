"""SFE frame preprocessing, thesis section 5.2.1 steps 1-4: crop, rotate back, undistort.

The Epiphan digitiser delivers 800x600 VGA frames whose SFE image is a central circle. The
circle is rotated by an angle fixed at power-up (the spiral scan's random starting point), and
the optics distort it. Preprocessing crops the 600x600 square around the circle, undoes the
rotation about its centre, and undistorts with the calibrated intrinsics. The result is the
ideal pinhole frame, with a circular field of view.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from .._validate import as_finite_float
from ..geometry import Intrinsics

__all__ = ["SfeCalibration", "preprocess_frame"]


@dataclass(frozen=True)
class SfeCalibration:
    """What preprocessing needs to know about one SFE after power-up.

    Attributes
    ----------
    intrinsics : Intrinsics
        Calibrated on cropped, de-rotated frames (section 5.2.1, step 4), with distortion.
    rotation_rad : float
        The power-up rotation, determined after power-up with a reference board.
    crop_offset : tuple of int
        (column, row) where the square around the SFE circle starts in the VGA frame.
    size : int
        Side of the cropped square [px].
    fov_radius_px : float
        Radius of the circular field [px]; pixels outside are set to black.
    """

    intrinsics: Intrinsics
    rotation_rad: float = 0.0
    crop_offset: tuple = (100, 0)
    size: int = 600
    fov_radius_px: float = 299.0

    def __post_init__(self):
        if not isinstance(self.intrinsics, Intrinsics):
            raise TypeError(f"intrinsics must be an Intrinsics, got {type(self.intrinsics).__name__}")
        object.__setattr__(self, "rotation_rad", as_finite_float(self.rotation_rad, "rotation_rad"))
        try:
            col, row = (int(v) for v in self.crop_offset)
        except (TypeError, ValueError):
            raise ValueError(f"crop_offset must be (column, row), got {self.crop_offset!r}") from None
        object.__setattr__(self, "crop_offset", (col, row))  # hashable: preprocessing caches its maps per calibration

    @property
    def ideal_intrinsics(self) -> Intrinsics:
        """The camera after preprocessing: the same pinhole, without distortion."""
        return self.intrinsics.without_distortion()

    def to_dict(self) -> dict:
        """Plain dict for JSON."""
        return {"intrinsics": self.intrinsics.to_dict(), "rotation_rad": self.rotation_rad,
                "crop_offset": list(self.crop_offset), "size": self.size, "fov_radius_px": self.fov_radius_px}

    @classmethod
    def from_dict(cls, data: dict) -> "SfeCalibration":
        """Inverse of :meth:`to_dict`.

        Examples
        --------
        >>> cal = SfeCalibration(Intrinsics(520.0, 520.0, 299.5, 299.5, (-0.2, 0.05, 0.0, 0.0)), rotation_rad=0.4)
        >>> SfeCalibration.from_dict(cal.to_dict()) == cal
        True
        """
        try:
            return cls(Intrinsics.from_dict(data["intrinsics"]), data.get("rotation_rad", 0.0),
                       tuple(data.get("crop_offset", (100, 0))), int(data.get("size", 600)),
                       float(data.get("fov_radius_px", 299.0)))
        except KeyError as exc:
            raise ValueError(f"data must hold intrinsics, missing {exc}") from None


@lru_cache(maxsize=8)
def _pp_maps(calibration: SfeCalibration):
    """Resampling maps and field-of-view mask of one calibration (computed once, not per frame).

    One resampling does both steps: for each ideal pixel q the undistortion map gives the
    distorted, de-rotated position p, and the crop holds that point at rot^-1 p.
    """
    K = calibration.intrinsics
    n = calibration.size
    rot = cv2.getRotationMatrix2D((K.cx, K.cy), float(np.degrees(calibration.rotation_rad)), 1.0)
    mx, my = cv2.initUndistortRectifyMap(K.matrix, K.dist_coeffs, None, K.matrix, (n, n), cv2.CV_32FC1)
    inv = cv2.invertAffineTransform(rot)
    rx = (inv[0, 0] * mx + inv[0, 1] * my + inv[0, 2]).astype(np.float32)
    ry = (inv[1, 0] * mx + inv[1, 1] * my + inv[1, 2]).astype(np.float32)
    u, v = np.meshgrid(np.arange(n), np.arange(n))
    outside = (u - K.cx) ** 2 + (v - K.cy) ** 2 > calibration.fov_radius_px**2
    for a in (rx, ry, outside):
        a.setflags(write=False)
    return rx, ry, outside


def preprocess_frame(raw, *, calibration: SfeCalibration) -> np.ndarray:
    """Crop, rotate back and undistort one raw SFE frame (section 5.2.1, steps 1-4).

    Parameters
    ----------
    raw : (H, W[, 3]) ndarray
        The VGA frame (uint8, uint16 or float; grey or RGB).
    calibration : SfeCalibration

    Returns
    -------
    ndarray
        The ideal ``size`` x ``size`` frame, same dtype and channels, black outside the field.
    """
    if not isinstance(calibration, SfeCalibration):
        raise TypeError(f"calibration must be an SfeCalibration, got {type(calibration).__name__}")
    img = np.asarray(raw)
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (1, 3)) or img.size == 0:
        raise ValueError(f"raw must be an (H, W) or (H, W, 3) image, got shape {img.shape}")
    if np.issubdtype(img.dtype, np.floating) and not np.all(np.isfinite(img)):
        raise ValueError("raw must be finite, got NaN or inf")
    c0, r0 = (int(v) for v in calibration.crop_offset)
    n = calibration.size
    if r0 < 0 or c0 < 0 or r0 + n > img.shape[0] or c0 + n > img.shape[1]:
        raise ValueError(f"raw of shape {img.shape[:2]} is too small for a {n}x{n} crop at {calibration.crop_offset}")
    crop = np.ascontiguousarray(img[r0:r0 + n, c0:c0 + n])
    work = crop.astype(np.float32) if crop.dtype not in (np.uint8, np.float32) else crop
    rx, ry, outside = _pp_maps(calibration)
    out = cv2.remap(work, rx, ry, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    out[outside] = 0
    return out.astype(img.dtype) if out.dtype != img.dtype else out
