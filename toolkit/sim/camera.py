"""The SFE camera on the simulated arm (the raster scan of thesis Table 6.1 is :mod:`toolkit.control.scan`)."""

from __future__ import annotations

from ..frames import Frame
from ..imaging.synthetic import FluorescenceModel
from .render import HeightField, render_view
from .sfe import SfeOptics

__all__ = ["SfeCamera"]


class SfeCamera:
    """Renders what the SFE on ``robot`` sees, from its true pose; frames carry the believed pose.

    ``capture()`` gives the ideal 600x600 pinhole frame (what preprocessing produces);
    ``capture_raw()`` the 800x600 VGA frame with distortion and the power-up rotation.
    """

    def __init__(self, field: HeightField, robot, *, optics: SfeOptics | None = None, wet: bool = False,
                 fluorescence: FluorescenceModel | None = None):
        self.field = field
        self.robot = robot
        self.optics = optics or SfeOptics()
        self.wet = wet
        self.fluorescence = fluorescence
        self.tissue_offset = None  # callable -> (3,) mm: tissue drift (the view moves the other way)

    def _render(self, raw: bool, fluorescence: bool):
        rays = self.optics.raw_rays if raw else None
        fov = None if raw else self.optics.fov_radius_px
        fl = (self.fluorescence or FluorescenceModel()) if fluorescence else None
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
