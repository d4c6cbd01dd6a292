"""Recorded SFE frames, with their poses, as :func:`toolkit.reconstruction.reconstruct` takes them.

A lab's recording is a folder (or a video) of raw SFE frames, a CSV of the camera's pose at each
frame, and the SFE's calibration. :class:`SfeSource` reads them, preprocesses each frame
(crop, rotate back, undistort: :func:`toolkit.imaging.preprocess_frame`) when it has an
:class:`~toolkit.imaging.SfeCalibration`, and gives :class:`toolkit.frames.Frame` objects;
its :meth:`~SfeSource.capture` replays them one by one, as the simulated SFE's does.
:func:`load_scan` reads a scan folder in either layout:

- ``frames.json`` and its PNGs, as :func:`toolkit.frames.save_frames` writes them;
- the images (or one video), ``poses.csv``, and ``sfe_calibration.json`` (raw frames, to be
  preprocessed) or ``intrinsics.json`` (frames already preprocessed).

**The poses CSV.** One row per frame, with ``frame`` (its number, from 0, in name order) or
``file`` (its file name), an optional ``timestamp`` [s], and the pose ``world_from_camera``
(OpenCV camera frame, mm) as either ``x, y, z, qx, qy, qz, qw`` (position and unit quaternion)
or the 16 entries ``T00`` ... ``T33`` row by row. 16-bit frames are scaled to 8 bits by one
factor for the whole recording (its 99.9th percentile to 255), so intensity ratios (T/B) hold.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..frames import Frame, load_frames
from ..geometry import Intrinsics
from ..imaging.preprocess import SfeCalibration, preprocess_frame
from .images import IMAGE_SUFFIXES, VIDEO_SUFFIXES, load_images
from .video import CameraError

__all__ = ["SfeSource", "load_scan", "read_poses_csv"]

_QUAT = ("x", "y", "z", "qx", "qy", "qz", "qw")
_MATRIX = tuple(f"T{i}{j}" for i in range(4) for j in range(4))


def read_poses_csv(path) -> list[dict]:
    """The rows of a poses CSV (see the module notes): dicts with ``frame`` or ``file``,
    ``timestamp`` (NaN when absent) and ``pose`` (4, 4)."""
    import pandas as pd
    from scipy.spatial.transform import Rotation

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"poses: no such file {str(p)!r}")
    try:
        df = pd.read_csv(p, skipinitialspace=True)
    except Exception as exc:  # pandas' parser errors have many types
        raise ValueError(f"poses: {str(p)!r} is not a CSV pandas can read ({exc})") from None
    cols = set(df.columns)
    key = "frame" if "frame" in cols else "file" if "file" in cols else None
    if key is None:
        raise ValueError(f"poses: {str(p)!r} needs a 'frame' or a 'file' column, has {sorted(cols)}")
    if set(_QUAT) <= cols:
        values = df[list(_QUAT)].to_numpy(float)
        if not np.all(np.isfinite(values)):
            raise ValueError(f"poses: {str(p)!r} has empty or non-numeric pose entries")
        norms = np.linalg.norm(values[:, 3:], axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-3):
            k = int(np.argmax(np.abs(norms - 1.0)))
            raise ValueError(f"poses: row {k} of {str(p)!r} has a quaternion of norm {norms[k]:.4f}, expected 1")
        T = np.tile(np.eye(4), (len(df), 1, 1))
        T[:, :3, :3] = Rotation.from_quat(values[:, 3:]).as_matrix()
        T[:, :3, 3] = values[:, :3]
    elif set(_MATRIX) <= cols:
        T = df[list(_MATRIX)].to_numpy(float).reshape(-1, 4, 4)
        if not np.all(np.isfinite(T)):
            raise ValueError(f"poses: {str(p)!r} has empty or non-numeric pose entries")
    else:
        raise ValueError(f"poses: {str(p)!r} needs the columns {', '.join(_QUAT)} or T00 ... T33, has {sorted(cols)}")
    stamps = df["timestamp"].to_numpy(float) if "timestamp" in cols else np.full(len(df), np.nan)
    return [{key: (int(k) if key == "frame" else str(k)), "timestamp": float(t), "pose": M}
            for k, t, M in zip(df[key], stamps, T)]


def _sources(frames) -> list[Path]:
    if isinstance(frames, (list, tuple)):
        if not frames:
            raise ValueError("frames must name at least one image or video, got none")
        return [Path(f) for f in frames]
    if not isinstance(frames, (str, os.PathLike)):
        raise TypeError(f"frames must be a folder, a glob pattern, a video or a list of paths, "
                        f"got {type(frames).__name__}")
    p = Path(frames)
    if p.is_dir():
        files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES + VIDEO_SUFFIXES)
        if not files:
            raise FileNotFoundError(f"frames: the folder {str(p)!r} holds no image or video")
        return files
    import glob

    files = sorted(Path(f) for f in glob.glob(str(p)))
    if not files:
        raise FileNotFoundError(f"frames: no image or video matches {str(p)!r}")
    return files


def _to8(images: list) -> list:
    deep = [img for img in images if img.dtype == np.uint16]
    if not deep:
        return images
    scale = 255.0 / max(float(np.percentile(np.concatenate([d.ravel() for d in deep]), 99.9)), 1.0)
    return [np.clip(img.astype(np.float32) * scale, 0, 255).astype(np.uint8) if img.dtype == np.uint16 else img
            for img in images]


class SfeSource:
    """Recorded SFE frames (see the module notes).

    Parameters
    ----------
    frames : folder, glob pattern, video file or list of paths
        The frames in name order (every frame of a video, every page of a TIFF).
    poses : path, optional
        The poses CSV; without one every frame's pose is the identity (``posed`` is False)
        and the frames serve segmentation, not reconstruction.
    calibration : SfeCalibration or path, optional
        Raw frames are preprocessed with it (a path: its JSON, ``SfeCalibration.to_dict``).
    intrinsics : Intrinsics or path, optional
        For frames already preprocessed (exactly one of ``calibration`` and ``intrinsics``).
    """

    def __init__(self, frames, *, poses=None, calibration=None, intrinsics=None):
        if (calibration is None) == (intrinsics is None):
            raise ValueError("give exactly one of calibration (raw frames, to preprocess) and intrinsics "
                             "(frames already preprocessed)")
        if isinstance(calibration, (str, os.PathLike)):
            calibration = SfeCalibration.from_dict(_json(calibration, "calibration"))
        if isinstance(intrinsics, (str, os.PathLike)):
            intrinsics = Intrinsics.from_dict(_json(intrinsics, "intrinsics"))
        if calibration is not None and not isinstance(calibration, SfeCalibration):
            raise TypeError(f"calibration must be an SfeCalibration or a JSON path, got {type(calibration).__name__}")
        if intrinsics is not None and not isinstance(intrinsics, Intrinsics):
            raise TypeError(f"intrinsics must be an Intrinsics or a JSON path, got {type(intrinsics).__name__}")
        self.calibration = calibration
        self.intrinsics = calibration.ideal_intrinsics if calibration is not None else intrinsics
        self.files = _sources(frames)
        images = []
        self._names = []
        for f in self.files:
            got = load_images([f])
            images += got
            self._names += [f.name] * len(got)
        for k, img in enumerate(images):
            if img.ndim == 3 and img.shape[2] == 4:
                raise ValueError(f"frames: {self._names[k]} is RGBA; an SFE frame is RGB or grey")
        images = _to8(images)
        if calibration is not None:
            images = [preprocess_frame(img, calibration=calibration) for img in images]
        self._images = images
        self.posed = poses is not None
        self._poses = [np.eye(4)] * len(images)
        self._stamps = [float(k) for k in range(len(images))]
        if poses is not None:
            self._match(read_poses_csv(poses), poses)
        self._next = 0

    def _match(self, rows: list, path) -> None:
        n = len(self._images)
        if rows and "file" in rows[0]:
            by = {r["file"]: r for r in rows}
            single = len(set(self._names)) == n  # one image per file: the file names the frame
            if not single:
                raise ValueError(f"poses: {str(path)!r} names frames by file, but the recording has several frames "
                                 "per file (a video or a multi-page TIFF): use a 'frame' column")
            missing = [nm for nm in self._names if nm not in by]
            if missing:
                raise ValueError(f"poses: {str(path)!r} has no row for {len(missing)} frame(s), first {missing[0]!r}")
            ordered = [by[nm] for nm in self._names]
        else:
            by = {r["frame"]: r for r in rows}
            missing = [k for k in range(n) if k not in by]
            if missing:
                raise ValueError(f"poses: {str(path)!r} has no row for frame(s) {missing[:5]} (of {n} frames, from 0)")
            ordered = [by[k] for k in range(n)]
        self._poses = [r["pose"] for r in ordered]
        self._stamps = [r["timestamp"] if np.isfinite(r["timestamp"]) else float(k) for k, r in enumerate(ordered)]

    def __len__(self) -> int:
        return len(self._images)

    def frame(self, k: int) -> Frame:
        img = self._images[k]
        if img.ndim == 3 and img.shape[2] == 1:
            img = img[..., 0]
        return Frame(img, self._poses[k], self.intrinsics, self._stamps[k])

    def frames(self) -> list[Frame]:
        """Every frame, preprocessed, with its pose: what ``reconstruct`` takes."""
        return [self.frame(k) for k in range(len(self))]

    def __iter__(self):
        return iter(self.frames())

    def capture(self, *, fluorescence: bool = False) -> Frame:
        """The next recorded frame (a replay of the SFE); :class:`CameraError` after the last."""
        if self._next >= len(self):
            raise CameraError(f"the SFE recording ({len(self)} frames from {str(self.files[0].parent)!r}) has ended")
        self._next += 1
        return self.frame(self._next - 1)

    def __repr__(self) -> str:
        return (f"SfeSource({len(self)} frames from {str(self.files[0].parent)!r}, posed={self.posed}, "
                f"{'preprocessed from raw' if self.calibration is not None else 'preprocessed already'})")


def _json(path, name: str) -> dict:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{name}: no such file {str(p)!r}")
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{name}: {str(p)!r} is not valid JSON ({exc.msg}, line {exc.lineno})") from None


def load_scan(folder) -> list[Frame]:
    """A scan folder's frames with their poses, as :func:`toolkit.reconstruction.reconstruct`
    takes them (see the module notes for the two layouts)."""
    d = Path(folder)
    if not d.is_dir():
        raise FileNotFoundError(f"folder: no such folder {str(d)!r}")
    if (d / "frames.json").is_file():
        return load_frames(d)
    if not (d / "poses.csv").is_file():
        raise ValueError(f"folder: {str(d)!r} holds neither frames.json (save_frames) nor poses.csv")
    cal, intr = d / "sfe_calibration.json", d / "intrinsics.json"
    if cal.is_file() == intr.is_file():
        raise ValueError(f"folder: {str(d)!r} must hold exactly one of sfe_calibration.json (raw frames) and "
                         "intrinsics.json (frames already preprocessed)")
    files = sorted(f for f in d.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES + VIDEO_SUFFIXES)
    source = SfeSource(files, poses=d / "poses.csv", **({"calibration": cal} if cal.is_file() else {"intrinsics": intr}))
    return source.frames()
