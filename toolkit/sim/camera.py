"""The SFE camera on the simulated arm, and the raster scan of thesis Table 6.1."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..frames import Frame
from .render import Fluorescence, HeightField, render_view
from .sfe import SfeOptics

__all__ = ["SfeCamera", "raster_scan", "scan_positions"]


class SfeCamera:
    """Renders what the SFE on ``robot`` sees, from its true pose; frames carry the believed pose.

    ``capture()`` gives the ideal 600x600 pinhole frame (what preprocessing produces);
    ``capture_raw()`` the 800x600 VGA frame with distortion and the power-up rotation.
    """

    def __init__(self, field: HeightField, robot, *, optics: SfeOptics | None = None, wet: bool = False,
                 fluorescence: Fluorescence | None = None):
        self.field = field
        self.robot = robot
        self.optics = optics or SfeOptics()
        self.wet = wet
        self.fluorescence = fluorescence
        self.tissue_offset = None  # callable -> (3,) mm: tissue drift (the view moves the other way)

    def _render(self, raw: bool, fluorescence: bool):
        rays = self.optics.raw_rays if raw else None
        fov = None if raw else self.optics.fov_radius_px
        fl = (self.fluorescence or Fluorescence()) if fluorescence else None
        if fl is not None:  # fresh impulse noise in every frame
            from dataclasses import replace

            fl = replace(fl, seed=hash((fl.seed, round(self.robot.time * 1e3))) % 2**31)
        pose = self.robot.true_sfe_pose()
        if self.tissue_offset is not None:
            pose = pose.copy()
            pose[:3, 3] -= self.tissue_offset()
        return render_view(self.field, pose, self.optics.intrinsics, rays=rays,
                           fov_radius_px=fov, wet=self.wet, fluorescence=fl)

    def capture(self, *, fluorescence: bool = False) -> Frame:
        """The ideal (preprocessed) frame, with the believed and the true pose.

        ``fluorescence=True`` gives the mmSFE's fluorescence image (red: tumor fluorescence).
        """
        r = self._render(raw=False, fluorescence=fluorescence)
        return Frame(r.image, self.robot.sfe_pose(), self.optics.intrinsics, self.robot.time, self.robot.true_sfe_pose())

    def capture_raw(self, *, fluorescence: bool = False) -> Frame:
        """The raw VGA frame; its intrinsics are the raw optics' (distortion, in the cropped frame)."""
        r = self._render(raw=True, fluorescence=fluorescence)
        return Frame(r.image, self.robot.sfe_pose(), self.optics.raw_intrinsics, self.robot.time,
                     self.robot.true_sfe_pose())


def scan_positions(*, n: int = 7, spacing_mm: float = 4.0, height_mm: float = 5.0, centre=(0.0, 0.0)) -> np.ndarray:
    """The raster's tool-tip positions, (n*n, 3), row by row in boustrophedon order (no long jumps)."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be an int >= 1, got {n!r}")
    offsets = (np.arange(n) - (n - 1) / 2.0) * spacing_mm
    pts = []
    for i, y in enumerate(offsets):
        xs = offsets if i % 2 == 0 else offsets[::-1]
        pts.extend((centre[0] + x, centre[1] + y, height_mm) for x in xs)
    return np.array(pts)


def raster_scan(robot, camera: SfeCamera, *, n: int = 7, spacing_mm: float = 4.0, height_mm: float = 5.0,
                raw: bool = False, settle_s: float = 0.5, tracker=None, frames_per_pose: int = 6) -> list[Frame]:
    """Raster the SFE over the cavity (thesis Table 6.1: 7x7 at 4 mm) and capture a frame at each stop.

    ``height_mm`` is the tool tip's height above the rim plane: 5 mm keeps the SFE 12 mm above
    the floor and under 15 mm above the wall everywhere in the default raster.

    With a ``tracker`` (a :class:`toolkit.control.StereoTracker`), each frame's pose is the SFE
    pose the tracker measures at the stop (``world_from_sfe``, ``frames_per_pose`` webcam pairs
    with fresh filters) instead of the robot's belief, so the map is built in the frame the
    execution is tracked in. A stop where the tracker cannot see the markers raises
    ``RuntimeError``: the scan never falls back to the belief without saying so.
    """
    from ..control.motion import settle

    frames = []
    for k, p in enumerate(scan_positions(n=n, spacing_mm=spacing_mm, height_mm=height_mm)):
        robot.move_to(p)
        robot.wait(settle_s)  # wait out the motion blur before saving a frame (section 6.2.3)
        pose = None
        if tracker is not None:
            tracked = settle(tracker, int(frames_per_pose))
            if tracked is None:
                raise RuntimeError(f"the stereo tracker lost the markers at scan stop {k} ({p.tolist()} mm)")
            pose = tracked.world_from_sfe
        f = camera.capture_raw() if raw else camera.capture()
        frames.append(f if pose is None else replace(f, world_from_camera=pose))
    return frames
