"""The stereo webcam pair on the robot base (thesis section 5.2.2), which sees the adapter's markers.

Two identical cameras, ``baseline_mm`` apart, look at the workspace from the side of the robot
base. The thesis' axes were about parallel; ours toe in (``converge=True``, about 8 degrees
each) so that both views hold the whole adapter wherever the tool works in the cavity. The full resolution is 1280x960 (``scale`` lowers it). Each
frame shows the cavity, the tool shaft and the adapter's three blue markers, ray-cast per
pixel: the cavity through the height field, the shaft as a cylinder, and the markers as
spheres. Whatever is nearest along the ray wins. Room light comes from two LEDs (section 6.1.3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import Intrinsics, look_at
from .render import HeightField, camera_rays, render_view

__all__ = ["StereoRig", "MARKER_RGB"]

MARKER_RGB = np.array([30.0, 70.0, 235.0])
SHAFT_RGB = np.array([170.0, 170.0, 175.0])
LIGHT = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])  # the room's LEDs (section 6.1.3)
TABLE_GREY = 90.0


@dataclass(frozen=True)
class StereoRig:
    """Geometry of the webcam pair.

    Attributes
    ----------
    centre_mm : tuple
        Midpoint between the two optical centres, in the world [mm].
    target_mm : tuple
        Point the optical axes aim at: both cross there (``converge``), or the parallel axes
        aim at it from the midpoint.
    baseline_mm : float
    fx_full : float
        Focal length at 1280x960 [px].
    scale : float
        Resolution factor (0.5: 640x480).
    marker_radius_mm : float
    converge : bool
        Toe the cameras in on the target (default) instead of keeping the axes parallel.
    """

    centre_mm: tuple = (0.0, -150.0, 130.0)
    target_mm: tuple = (0.0, 0.0, 40.0)
    baseline_mm: float = 60.0
    fx_full: float = 1800.0
    scale: float = 0.5
    marker_radius_mm: float = 1.5
    converge: bool = True

    @property
    def size(self) -> tuple[int, int]:
        return int(round(1280 * self.scale)), int(round(960 * self.scale))

    @property
    def intrinsics(self) -> Intrinsics:
        w, h = self.size
        f = self.fx_full * self.scale
        return Intrinsics(f, f, (w - 1) / 2.0, (h - 1) / 2.0, (), w, h)

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """(world_from_left, world_from_right): the two centres ``baseline_mm`` apart along the rig's x axis."""
        mid = look_at(self.centre_mm, self.target_mm, up=(0.0, 0.0, 1.0))
        left, right = mid.copy(), mid.copy()
        left[:3, 3] -= 0.5 * self.baseline_mm * mid[:3, 0]
        right[:3, 3] += 0.5 * self.baseline_mm * mid[:3, 0]
        if self.converge:
            left = look_at(left[:3, 3], self.target_mm, up=(0.0, 0.0, 1.0))
            right = look_at(right[:3, 3], self.target_mm, up=(0.0, 0.0, 1.0))
        return left, right

    def render_background(self, field: HeightField, world_from_camera) -> tuple[np.ndarray, np.ndarray]:
        """The static scene (cavity and table) as float32 RGB, with its depth along the axis (inf: table)."""
        base = render_view(field, world_from_camera, self.intrinsics, ambient=0.55, reference_mm=400.0)
        image = base.image.astype(np.float32)
        image[~base.hit] = TABLE_GREY
        return image, np.where(base.hit, base.depth, np.inf)

    def render(self, field: HeightField, world_from_camera, *, markers=(), shaft=None) -> np.ndarray:
        """One webcam image: the cavity, the tool shaft (p0, p1, radius) and the markers (N, 3)."""
        K = self.intrinsics
        w, h = self.size
        base = render_view(field, world_from_camera, K, ambient=0.55, reference_mm=400.0)
        image = base.image.astype(np.float32)
        image[~base.hit] = TABLE_GREY  # the bench's table beyond the phantom
        depth = np.where(base.hit, base.depth, np.inf)
        R = world_from_camera[:3, :3]
        o = world_from_camera[:3, 3]
        d = camera_rays(K, w, h).astype(np.float64) @ R.T
        light = LIGHT
        if shaft is not None:
            p0, p1, radius = np.asarray(shaft[0], float), np.asarray(shaft[1], float), float(shaft[2])
            t, normal = _ray_cylinder(o, d, p0, p1, radius)
            closer = t < depth
            shade = 0.45 + 0.55 * np.clip(np.einsum("hwk,k->hw", normal, light), 0, 1)
            image[closer] = SHAFT_RGB * shade[closer][:, None]
            depth = np.where(closer, t, depth)
        for c in np.atleast_2d(np.asarray(markers, float)) if len(markers) else []:
            t, normal = _ray_sphere(o, d, c, self.marker_radius_mm)
            closer = t < depth
            shade = 0.5 + 0.5 * np.clip(np.einsum("hwk,k->hw", normal, light), 0, 1)
            image[closer] = MARKER_RGB * shade[closer][:, None]
            depth = np.where(closer, t, depth)
        return np.clip(image, 0, 255).astype(np.uint8)


def _ray_sphere(o, d, c, r):
    """Nearest positive ray parameter (inf on a miss) and the unit normal there."""
    oc = o - c
    a = np.einsum("hwk,hwk->hw", d, d)
    b = 2.0 * np.einsum("hwk,k->hw", d, oc)
    cc = oc @ oc - r * r
    disc = b * b - 4 * a * cc
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
    t = np.where((disc >= 0) & (t > 0), t, np.inf)
    p = o + d * np.where(np.isfinite(t), t, 0.0)[..., None]
    return t, (p - c) / r


def _ray_cylinder(o, d, p0, p1, r):
    """Nearest positive hit on the side of a finite cylinder from p0 to p1 (inf on a miss)."""
    axis = p1 - p0
    length = np.linalg.norm(axis)
    a_hat = axis / length
    dp = d - np.einsum("hwk,k->hw", d, a_hat)[..., None] * a_hat
    op = (o - p0) - np.dot(o - p0, a_hat) * a_hat
    a = np.einsum("hwk,hwk->hw", dp, dp)
    b = 2.0 * np.einsum("hwk,k->hw", dp, op)
    c = op @ op - r * r
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
    p = o + d * np.where(np.isfinite(t), t, 0.0)[..., None]
    s = np.einsum("hwk,k->hw", p - p0, a_hat)
    ok = (disc >= 0) & (t > 0) & (s >= 0) & (s <= length)
    t = np.where(ok, t, np.inf)
    radial = (p - p0) - s[..., None] * a_hat
    return t, radial / r
