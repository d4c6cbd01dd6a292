"""One lab file: everything a cell needs to know about a lab's own hardware.

:class:`Lab` holds the stereo calibration (with ``world_from_stereo``), the tool adapter's
marker geometry, the cameras' sources, the SFE's calibration and source, the robot's address,
arm and build, its ITP registration when there is one, and the gate's workspace and limits.
It saves as JSON (``Lab.save`` / ``Lab.load``) and writes the camera part as OpenCV
``FileStorage`` YAML too (:meth:`Lab.write_opencv_yaml`), so other tools can read it.

From a lab file the cell's parts are built, not written by hand::

    lab = Lab.load("lab.json")
    tracker = lab.tracker()        # StereoTracker over VideoStereo(lab.cameras)
    sfe = lab.sfe_camera()         # VideoSfe (a device or a video) or SfeSource (a folder)
    gate = lab.gate()              # SafetyGate(lab.workspace, **lab.gate_options)

``python -m toolkit.cell --lab lab.json --plan ... --approval ...`` does the same.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..adapter import ToolAdapter
from ..control.calibration import StereoCalibration
from ..imaging.preprocess import SfeCalibration

__all__ = ["Lab", "LAB_VERSION"]

LAB_VERSION = 1


def _source(value, name: str):
    """A camera source as JSON keeps it: a device index (int) or a path / pattern (str)."""
    if isinstance(value, bool) or not isinstance(value, (int, str, os.PathLike)):
        raise TypeError(f"{name} must be a device index or a path, got {type(value).__name__}")
    return value if isinstance(value, int) else str(value)


@dataclass(frozen=True, eq=False)
class Lab:
    """A lab's hardware (see the module notes).

    Parameters
    ----------
    stereo : StereoCalibration
        The webcams' calibration, registered (``world_from_stereo`` set: see
        :meth:`StereoCalibration.registered`).
    adapter : ToolAdapter
        The markers' geometry on the tool (default the thesis adapter).
    cameras : (left, right)
        Each webcam's source for :class:`toolkit.sensors.VideoStereo`: a device index, a video
        file or an image-sequence pattern.
    camera_size, camera_fps : optional
        Asked of the webcams (``camera_size`` defaults to the calibration's image size).
    sfe : SfeCalibration, optional
    sfe_source : int or str, optional
        The SFE's frames: a frame grabber's device index, a video, or a folder of recorded frames.
    address : (host, port)
        The RAVEN's network command port.
    arm : int
        0 the gold arm, 1 the green arm.
    build : str
        The RAVEN's build ("default" or "orientation_v").
    registration : ItpRegistration, optional
        The arm's ITP registration (:func:`toolkit.robot.register_itp`).
    workspace : ((xmin, ymin, zmin), (xmax, ymax, zmax)), optional
        The gate's box [mm, world frame].
    gate_options : dict
        More :class:`toolkit.robot.SafetyGate` options (``max_speed_mm_s``, ...).
    """

    stereo: StereoCalibration
    adapter: ToolAdapter = field(default_factory=ToolAdapter)
    cameras: tuple = (0, 1)
    camera_size: tuple | None = None
    camera_fps: float | None = None
    sfe: SfeCalibration | None = None
    sfe_source: int | str | None = None
    address: tuple = ("127.0.0.1", 36000)
    arm: int = 0
    build: str = "default"
    registration: object | None = None
    workspace: tuple | None = None
    gate_options: dict = field(default_factory=dict)

    def __post_init__(self):
        from ..robot.mapping import BUILDS
        from ..robot.registration import ItpRegistration

        if not isinstance(self.stereo, StereoCalibration):
            raise TypeError(f"stereo must be a StereoCalibration, got {type(self.stereo).__name__}")
        if not isinstance(self.adapter, ToolAdapter):
            raise TypeError(f"adapter must be a ToolAdapter, got {type(self.adapter).__name__}")
        try:
            left, right = self.cameras
        except (TypeError, ValueError):
            raise ValueError(f"cameras must be (left, right) sources, got {self.cameras!r}") from None
        object.__setattr__(self, "cameras", (_source(left, "cameras[0]"), _source(right, "cameras[1]")))
        if self.camera_size is not None:
            object.__setattr__(self, "camera_size", tuple(int(v) for v in self.camera_size))
        if self.sfe is not None and not isinstance(self.sfe, SfeCalibration):
            raise TypeError(f"sfe must be an SfeCalibration, got {type(self.sfe).__name__}")
        if self.sfe_source is not None:
            object.__setattr__(self, "sfe_source", _source(self.sfe_source, "sfe_source"))
        try:
            host, port = self.address
            address = (str(host), int(port))
        except (TypeError, ValueError):
            raise ValueError(f"address must be (host, port), got {self.address!r}") from None
        object.__setattr__(self, "address", address)
        if self.arm not in (0, 1) or isinstance(self.arm, bool):
            raise ValueError(f"arm must be 0 (gold) or 1 (green), got {self.arm!r}")
        if self.build not in BUILDS:
            raise ValueError(f"build must be one of {BUILDS}, got {self.build!r}")
        if self.registration is not None and not isinstance(self.registration, ItpRegistration):
            raise TypeError(f"registration must be an ItpRegistration, got {type(self.registration).__name__}")
        if self.workspace is not None:
            lo, hi = (np.asarray(b, float).reshape(3) for b in self.workspace)
            if not np.all(lo < hi):
                raise ValueError(f"workspace must be ((xmin, ymin, zmin), (xmax, ymax, zmax)) with min < max, "
                                 f"got {self.workspace!r}")
            object.__setattr__(self, "workspace", (tuple(lo.tolist()), tuple(hi.tolist())))
        if not isinstance(self.gate_options, dict):
            raise TypeError(f"gate_options must be a dict, got {type(self.gate_options).__name__}")

    # ---------------------------------------------------------------- files

    def to_dict(self) -> dict:
        return {"version": LAB_VERSION, "stereo": self.stereo.to_dict(), "adapter": self.adapter.to_dict(),
                "cameras": list(self.cameras), "camera_size": None if self.camera_size is None else
                list(self.camera_size), "camera_fps": self.camera_fps,
                "sfe": None if self.sfe is None else self.sfe.to_dict(), "sfe_source": self.sfe_source,
                "address": list(self.address), "arm": self.arm, "build": self.build,
                "registration": None if self.registration is None else self.registration.to_dict(),
                "workspace": None if self.workspace is None else [list(b) for b in self.workspace],
                "gate_options": dict(self.gate_options)}

    @classmethod
    def from_dict(cls, data: dict) -> "Lab":
        from ..robot.registration import ItpRegistration

        if not isinstance(data, dict):
            raise ValueError(f"a lab file must hold a JSON object, got {type(data).__name__}")
        version = data.get("version")
        if version != LAB_VERSION:
            raise ValueError(f"a lab file of version {LAB_VERSION} was expected, got version {version!r}")
        known = {"version", "stereo", "adapter", "cameras", "camera_size", "camera_fps", "sfe", "sfe_source",
                 "address", "arm", "build", "registration", "workspace", "gate_options"}
        extra = sorted(set(data) - known)
        if extra:
            raise ValueError(f"unknown field(s) {extra}")
        if "stereo" not in data:
            raise ValueError("the field 'stereo' (the webcams' calibration) is missing")
        kw = {k: data[k] for k in ("cameras", "camera_size", "camera_fps", "sfe_source", "address", "arm", "build",
                                   "workspace", "gate_options") if data.get(k) is not None}
        return cls(StereoCalibration.from_dict(data["stereo"]),
                   ToolAdapter.from_dict(data["adapter"]) if data.get("adapter") else ToolAdapter(),
                   sfe=SfeCalibration.from_dict(data["sfe"]) if data.get("sfe") else None,
                   registration=ItpRegistration.from_dict(data["registration"]) if data.get("registration") else None,
                   **kw)

    def save(self, path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=1) + "\n")
        return path

    @classmethod
    def load(cls, path) -> "Lab":
        """A lab file saved with :meth:`save`; ``ValueError`` naming the file and what is wrong."""
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"no lab file {str(p)!r}")
        try:
            return cls.from_dict(json.loads(p.read_text()))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{p} is not a lab file: not valid JSON ({exc.msg}, line {exc.lineno})") from None
        except (TypeError, ValueError, KeyError) as exc:
            raise ValueError(f"{p} is not a lab file: {exc}") from None

    def with_registration(self, registration) -> "Lab":
        return replace(self, registration=registration)

    def write_opencv_yaml(self, path) -> Path:
        """The camera part as OpenCV ``FileStorage`` YAML: each camera's matrix and distortion,
        the pair's ``R``, ``T``, the rectification (``R1``, ``R2``, ``P1``, ``P2``, ``Q``), the
        image size, the RMS, and ``world_from_stereo`` when registered."""
        import cv2

        path = Path(path)
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
        try:
            s = self.stereo
            fs.write("image_width", int(s.left.width or 0))
            fs.write("image_height", int(s.left.height or 0))
            for name, K in (("left", s.left), ("right", s.right)):
                fs.write(f"{name}_camera_matrix", K.matrix)
                fs.write(f"{name}_distortion", np.asarray(K.dist_coeffs, float).reshape(1, -1))
            fs.write("R", s.right_from_left[:3, :3])
            fs.write("T", s.right_from_left[:3, 3].reshape(3, 1))
            for name in ("R1", "R2", "P1", "P2", "Q"):
                fs.write(name, np.asarray(getattr(s, name), float))
            fs.write("rms_px", float(s.rms_px))
            if s.world_from_stereo is not None:
                fs.write("world_from_stereo", s.world_from_stereo)
        finally:
            fs.release()
        return path

    # ---------------------------------------------------------------- the parts

    def video_stereo(self, **options):
        """The webcams, opened (:class:`toolkit.sensors.VideoStereo`)."""
        from .video import VideoStereo

        size = self.camera_size or (self.stereo.size if self.stereo.left.width else None)
        return VideoStereo(*self.cameras, size=size, fps=self.camera_fps, **options)

    def tracker(self, *, cameras=None, **options):
        """A :class:`toolkit.control.StereoTracker` over this lab's webcams (or ``cameras``)."""
        from ..control import StereoTracker

        if self.stereo.world_from_stereo is None:
            raise ValueError("the lab's stereo calibration is not registered to the world (world_from_stereo): "
                             "register it (toolkit.control.register_to_world) and save the lab again")
        return StereoTracker(self.stereo, self.adapter, world_from_stereo=self.stereo.world_from_stereo,
                             cameras=self.video_stereo() if cameras is None else cameras, **options)

    def sfe_camera(self):
        """The SFE: :class:`toolkit.sensors.VideoSfe` for a device or a video,
        :class:`toolkit.sensors.SfeSource` for a folder of recorded frames; None without one."""
        from .sfe import SfeSource, VideoSfe

        if self.sfe_source is None:
            return None
        if self.sfe is None:
            raise ValueError("the lab has an sfe_source but no sfe calibration to preprocess its frames with")
        if isinstance(self.sfe_source, str) and Path(self.sfe_source).is_dir():
            return SfeSource(self.sfe_source, calibration=self.sfe)
        return VideoSfe(self.sfe_source, calibration=self.sfe)

    def gate(self):
        """The :class:`toolkit.robot.SafetyGate` of this lab's workspace and limits."""
        from ..robot import SafetyGate

        if self.workspace is None:
            raise ValueError("the lab has no workspace: set Lab.workspace, the gate's box in the world frame [mm]")
        return SafetyGate(self.workspace, **self.gate_options)

    def __repr__(self) -> str:
        return (f"Lab(cameras={self.cameras}, stereo RMS {self.stereo.rms_px:.3f} px, "
                f"registered={self.stereo.world_from_stereo is not None}, sfe={'yes' if self.sfe else 'no'}, "
                f"robot={self.address[0]}:{self.address[1]} arm {self.arm} ({self.build}), "
                f"ITP registration={'yes' if self.registration else 'no'})")
