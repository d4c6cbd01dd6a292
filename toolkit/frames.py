"""The ``Frame`` type (one camera image with its pose) and scans on disk.

A scan saves as one PNG per frame plus ``frames.json``, which holds each frame's file,
timestamp, believed pose, true pose (simulation only) and intrinsics. It reloads without the
simulator, so reconstruction and its tests run on stored scans exactly as on fresh ones.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ._validate import as_transform
from .geometry import Intrinsics

__all__ = ["Frame", "WebcamFrame", "save_frames", "load_frames"]

_INDEX = "frames.json"


@dataclass(frozen=True, eq=False)
class Frame:
    """One camera frame.

    Attributes
    ----------
    image : (H, W, 3) uint8 ndarray
        RGB image (or (H, W) grey).
    world_from_camera : (4, 4) ndarray
        The camera pose as the robot believes it (OpenCV camera frame, mm).
    intrinsics : Intrinsics
    timestamp : float
        Seconds (simulation time for simulated frames).
    true_world_from_camera : (4, 4) ndarray or None
        The real pose; simulation only, for tests and evaluation.
    """

    image: np.ndarray
    world_from_camera: np.ndarray
    intrinsics: Intrinsics
    timestamp: float = 0.0
    true_world_from_camera: np.ndarray | None = None

    def __post_init__(self):
        img = np.asarray(self.image)
        if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
            raise ValueError(f"image must be a uint8 (H, W, 3) or (H, W) array, got {img.dtype} {img.shape}")
        object.__setattr__(self, "world_from_camera", as_transform(self.world_from_camera, "world_from_camera"))
        if self.true_world_from_camera is not None:
            object.__setattr__(self, "true_world_from_camera",
                               as_transform(self.true_world_from_camera, "true_world_from_camera"))
        if not isinstance(self.intrinsics, Intrinsics):
            raise TypeError(f"intrinsics must be an Intrinsics, got {type(self.intrinsics).__name__}")
        object.__setattr__(self, "timestamp", float(self.timestamp))

    @property
    def pose_error_mm(self) -> float | None:
        """Distance between the believed and the true camera centre (simulation only)."""
        if self.true_world_from_camera is None:
            return None
        return float(np.linalg.norm(self.world_from_camera[:3, 3] - self.true_world_from_camera[:3, 3]))


@dataclass(frozen=True, eq=False)
class WebcamFrame:
    """One image of the stereo webcam pair: the pixels and when they were taken.

    Unlike :class:`Frame` it carries no pose: where the webcams are is what calibration finds.

    Attributes
    ----------
    image : (H, W, 3) uint8 ndarray
        RGB image.
    timestamp : float
        Seconds (simulation time for simulated frames).
    index : int
        Frame number since the camera started.
    """

    image: np.ndarray
    timestamp: float = 0.0
    index: int = 0

    def __post_init__(self):
        img = np.asarray(self.image)
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            raise ValueError(f"image must be a uint8 (H, W, 3) array, got {img.dtype} {img.shape}")
        object.__setattr__(self, "timestamp", float(self.timestamp))

    @property
    def shape(self) -> tuple:
        return self.image.shape

    def window(self, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
        """Rows ``r0:r1`` and columns ``c0:c1`` of the image (clipped to it): what a
        region-of-interest tracker reads."""
        return self.image[max(int(r0), 0):int(r1), max(int(c0), 0):int(c1)]


def save_frames(frames, directory) -> Path:
    """Write frames as ``frame_000.png``, ... plus ``frames.json``; returns the directory."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    index = []
    for i, frame in enumerate(frames):
        if not isinstance(frame, Frame):
            raise TypeError(f"frames must hold Frame objects, got {type(frame).__name__} at {i}")
        name = f"frame_{i:03d}.png"
        img = frame.image if frame.image.ndim == 2 else cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR)
        if not cv2.imwrite(str(out / name), img):
            raise OSError(f"could not write {out / name}")
        index.append({
            "file": name,
            "timestamp": frame.timestamp,
            "world_from_camera": frame.world_from_camera.tolist(),
            "true_world_from_camera": None if frame.true_world_from_camera is None
            else frame.true_world_from_camera.tolist(),
            "intrinsics": frame.intrinsics.to_dict(),
        })
    (out / _INDEX).write_text(json.dumps({"frames": index}, indent=1) + "\n")
    return out


def load_frames(directory) -> list[Frame]:
    """Read frames written by :func:`save_frames`."""
    src = Path(directory)
    path = src / _INDEX
    if not path.is_file():
        raise ValueError(f"directory must hold a scan ({_INDEX} and its frames), found no {path}")
    frames = []
    for entry in json.loads(path.read_text())["frames"]:
        img_path = src / entry["file"]
        img = cv2.imread(str(img_path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ValueError(f"{img_path} is listed in {_INDEX} but cannot be read")
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        true = entry.get("true_world_from_camera")
        frames.append(Frame(img, np.array(entry["world_from_camera"]), Intrinsics.from_dict(entry["intrinsics"]),
                            entry["timestamp"], None if true is None else np.array(true)))
    return frames
