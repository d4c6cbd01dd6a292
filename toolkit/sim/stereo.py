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
from .webcam import WebcamSensor, render_objects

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

    def render(self, field: HeightField, world_from_camera, *, markers=(), shaft=None,
               sensor: WebcamSensor | None = None) -> np.ndarray:
        """One webcam image: the cavity, the tool shaft (p0, p1, radius) and the markers (N, 3).

        Noise-free unless a ``sensor`` is given. ``StereoCameras`` renders the same way, with the
        background kept between frames.
        """
        image, depth = self.render_background(field, world_from_camera)
        pts = np.atleast_2d(np.asarray(markers, float)) if len(markers) else np.zeros((0, 3))
        spheres = np.column_stack([pts, np.full(len(pts), self.marker_radius_mm)])
        if shaft is None:
            shaft = (np.zeros(3), np.zeros(3), 0.0)
        return render_objects(image, depth, camera_rays(self.intrinsics, *self.size), world_from_camera, self.intrinsics,
                              spheres=spheres, sphere_rgb=MARKER_RGB, shaft=shaft, shaft_rgb=SHAFT_RGB, light=LIGHT,
                              sensor=WebcamSensor.ideal() if sensor is None else sensor)
