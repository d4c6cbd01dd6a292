"""The tool adapter: the real hardware's marker geometry, in one hardware-neutral home.

The 3D-printed adapter (thesis section 6.1.2, Fig. 6.2) holds the 7 French suction tool (about
Ø2.3 mm) and the Ø1.6 mm SFE side by side, in the parallel setup or the angled one, with three
blue markers on its flat face for stereo tracking. The tracker, the simulator and a lab's file
(:class:`toolkit.sensors.Lab`) all read it from here; ``toolkit.sim.ToolAdapter`` is the same
class.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validate import as_finite_float, as_positive_float
from .geometry import rigid_transform, rotation_about

__all__ = ["ToolAdapter"]


@dataclass(frozen=True)
class ToolAdapter:
    """Geometry of the 3D-printed adapter (thesis Fig. 6.2), in the tool frame (z along the tool).

    Attributes
    ----------
    setup : str
        "parallel": the SFE beside the suction tube, looking along it. "angled": the SFE tilted
        towards the tube's tip, so it sees where the tool ablates.
    suction_diameter_mm, sfe_diameter_mm : float
    sfe_offset_mm : float
        Centre-to-centre distance of the SFE from the suction tube (beside it, along tool -y).
    sfe_setback_mm : float
        How far the SFE's lens sits behind the suction tip, along the tool.
    angle_rad : float
        Tilt of the SFE in the angled setup.
    markers_mm : tuple
        Three blue marker centres on the adapter, in the tool frame.
    """

    setup: str = "parallel"
    suction_diameter_mm: float = 2.3
    sfe_diameter_mm: float = 1.6
    sfe_offset_mm: float = 2.2
    sfe_setback_mm: float = 1.0
    angle_rad: float = np.radians(12.0)
    markers_mm: tuple = ((-8.0, 4.0, -36.0), (8.0, 4.0, -36.0), (-9.4, 4.0, -58.0))

    def __post_init__(self):
        if self.setup not in ("parallel", "angled"):
            raise ValueError(f"setup must be 'parallel' or 'angled', got {self.setup!r}")
        for name in ("suction_diameter_mm", "sfe_diameter_mm"):
            object.__setattr__(self, name, as_positive_float(getattr(self, name), name))
        for name in ("sfe_offset_mm", "sfe_setback_mm", "angle_rad"):
            object.__setattr__(self, name, as_finite_float(getattr(self, name), name))
        m = np.asarray(self.markers_mm, float)
        if m.ndim != 2 or m.shape[1] != 3 or len(m) < 3 or not np.all(np.isfinite(m)):
            raise ValueError(f"markers_mm must be at least 3 finite (x, y, z) marker centres, got {self.markers_mm!r}")
        object.__setattr__(self, "markers_mm", tuple(tuple(float(v) for v in row) for row in m))

    @property
    def tool_from_sfe(self) -> np.ndarray:
        """Pose of the SFE's (OpenCV) camera frame in the tool frame; the camera looks along +z."""
        R = np.eye(3) if self.setup == "parallel" else rotation_about([1.0, 0.0, 0.0], -self.angle_rad)
        return rigid_transform(R, [0.0, -self.sfe_offset_mm, -self.sfe_setback_mm])

    @property
    def markers(self) -> np.ndarray:
        return np.asarray(self.markers_mm, float)

    def to_dict(self) -> dict:
        """Plain dict for JSON."""
        return {"setup": self.setup, "suction_diameter_mm": self.suction_diameter_mm,
                "sfe_diameter_mm": self.sfe_diameter_mm, "sfe_offset_mm": self.sfe_offset_mm,
                "sfe_setback_mm": self.sfe_setback_mm, "angle_rad": float(self.angle_rad),
                "markers_mm": [list(map(float, m)) for m in self.markers_mm]}

    @classmethod
    def from_dict(cls, data: dict) -> "ToolAdapter":
        """Inverse of :meth:`to_dict` (missing fields take the thesis adapter's values).

        >>> ToolAdapter.from_dict(ToolAdapter("angled").to_dict()) == ToolAdapter("angled")
        True
        """
        if not isinstance(data, dict):
            raise TypeError(f"data must be a dict of the adapter's fields, got {type(data).__name__}")
        known = set(cls.__dataclass_fields__)
        extra = sorted(set(data) - known)
        if extra:
            raise ValueError(f"data has unknown adapter fields {extra}; known: {sorted(known)}")
        kw = dict(data)
        if "markers_mm" in kw:
            kw["markers_mm"] = tuple(tuple(float(v) for v in m) for m in kw["markers_mm"])
        return cls(**kw)
