"""The SFE's optics: the ideal pinhole frame and the raw VGA frame the digitiser delivers (section 5.2.1).

The SFE's spiral scan fills a circle. After the thesis' preprocessing (crop, rotate, undistort),
that is an ideal 600x600 pinhole image with a circular field, which ``capture()`` gives. The
Epiphan digitiser delivers what comes before: an 800x600 VGA frame with the circle in its
middle, rotated by the power-up angle (the scan's random starting point), and with the lens's
radial and tangential distortion. ``capture_raw()`` gives that, and issue 6's
``preprocess_frame`` undoes it. Raw frames are rendered ray by ray through the distorted,
rotated optics, not warped from ideal images.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..geometry import Intrinsics, undistort_normalized

__all__ = ["SfeOptics"]


@dataclass(frozen=True, eq=False)
class SfeOptics:
    """Intrinsics, distortion, field of view and power-up rotation of one SFE.

    Attributes
    ----------
    fx, cx : float
        Focal length and principal point [px] of the 600x600 frame (fy = fx, cy = cx): about a
        60 degree field.
    size : int
        Side of the ideal square frame [px].
    fov_radius_px : float
        Radius of the circular field [px].
    distortion : tuple
        OpenCV (k1, k2, p1, p2) of the raw optics.
    rotation_rad : float
        Power-up rotation of the raw frame about the optical axis (about the frame centre).
        In image coordinates (y down) OpenCV undoes it with
        ``cv2.getRotationMatrix2D(centre, np.degrees(rotation_rad), 1)``.
    raw_size : tuple
        (width, height) of the VGA frame.
    """

    fx: float = 520.0
    cx: float = 299.5
    size: int = 600
    fov_radius_px: float = 299.0
    distortion: tuple = (-0.18, 0.035, 0.0006, -0.0004)
    rotation_rad: float = 0.0
    raw_size: tuple = (800, 600)

    @classmethod
    def powered_up(cls, seed: int, **kwargs) -> "SfeOptics":
        """Optics after a power-up: the scan's starting angle, hence the frame's rotation, is random."""
        return cls(rotation_rad=float(np.random.default_rng([seed, 21]).uniform(-np.pi, np.pi)), **kwargs)

    @property
    def intrinsics(self) -> Intrinsics:
        """The ideal (preprocessed) camera: undistorted, 600x600."""
        return Intrinsics(self.fx, self.fx, self.cx, self.cx, (), self.size, self.size)

    @property
    def raw_intrinsics(self) -> Intrinsics:
        """The raw optics as a calibration would find them in the cropped, de-rotated frame."""
        return Intrinsics(self.fx, self.fx, self.cx, self.cx, self.distortion, self.size, self.size)

    @property
    def raw_offset(self) -> tuple[float, float]:
        """Where the cropped 600x600 square starts in the VGA frame (column, row)."""
        return ((self.raw_size[0] - self.size) / 2.0, (self.raw_size[1] - self.size) / 2.0)

    @cached_property
    def raw_rays(self) -> np.ndarray:
        """Camera-frame ray (z = 1) of every raw VGA pixel, (600, 800, 3); NaN outside the optics."""
        w, h = self.raw_size
        ox, oy = self.raw_offset
        u, v = np.meshgrid(np.arange(w, dtype=np.float64) - ox, np.arange(h, dtype=np.float64) - oy)
        # undo the power-up rotation about the frame centre, then the lens distortion
        c, s = np.cos(-self.rotation_rad), np.sin(-self.rotation_rad)
        du, dv = u - self.cx, v - self.cx
        ur, vr = c * du - s * dv, s * du + c * dv
        inside = ur**2 + vr**2 <= self.fov_radius_px**2
        xy = np.column_stack([ur.ravel() / self.fx, vr.ravel() / self.fx])
        und = np.full_like(xy, np.nan)
        und[inside.ravel()] = undistort_normalized(xy[inside.ravel()], self.distortion)
        rays = np.dstack([und[:, 0].reshape(h, w), und[:, 1].reshape(h, w), np.ones((h, w))])
        rays[~inside] = np.nan
        return rays.astype(np.float32)

    @cached_property
    def distorted_rays(self) -> np.ndarray:
        """Camera-frame rays (z = 1) of the cropped, de-rotated but still distorted 600x600 frame.

        That is the image the calibration of section 5.2.1, step 4, works on.
        """
        u, v = np.meshgrid(np.arange(self.size, dtype=np.float64), np.arange(self.size, dtype=np.float64))
        xy = np.column_stack([(u.ravel() - self.cx) / self.fx, (v.ravel() - self.cx) / self.fx])
        und = undistort_normalized(xy, self.distortion)
        return np.dstack([und[:, 0].reshape(u.shape), und[:, 1].reshape(u.shape), np.ones(u.shape)]).astype(np.float32)

    def raw_pixel(self, ideal_px) -> np.ndarray:
        """Where an ideal-frame pixel (u, v) appears in the raw VGA frame (distort, rotate, offset)."""
        from ..geometry import distort_normalized

        p = np.atleast_2d(np.asarray(ideal_px, float))
        xy = distort_normalized((p - self.cx) / self.fx, self.distortion) * self.fx
        c, s = np.cos(self.rotation_rad), np.sin(self.rotation_rad)
        rot = np.column_stack([c * xy[:, 0] - s * xy[:, 1], s * xy[:, 0] + c * xy[:, 1]])
        ox, oy = self.raw_offset
        return rot + [self.cx + ox, self.cx + oy]
