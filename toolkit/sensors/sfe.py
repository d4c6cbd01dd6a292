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

__all__ = ["SfeSource", "VideoSfe", "load_scan", "read_poses_csv", "estimate_sfe_field", "estimate_sfe_rotation",
           "sfe_calibration_from_images"]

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


# ---------------------------------------------------------------- the SFE's crop and rotation, measured

def estimate_sfe_field(raw, *, size: int = 600, threshold: float = 0.04) -> tuple[tuple[int, int], float]:
    """Where the SFE's circular field lies in a raw frame: ((column, row) of the ``size`` square
    around it, as ``SfeCalibration.crop_offset``; its radius [px], as ``fov_radius_px``).

    Any raw frame with something in view will do. The field is the largest region brighter
    than ``threshold`` of the frame's 99th percentile; its circle is the enclosing circle of
    that region (``cv2.minEnclosingCircle``), which dark patches inside the field do not move.
    """
    import cv2

    img = np.asarray(raw)
    grey = img.astype(np.float32) if img.ndim == 2 else img.astype(np.float32).max(axis=2)
    if grey.ndim != 2 or grey.size == 0:
        raise ValueError(f"raw must be an (H, W) or (H, W, 3) image, got shape {img.shape}")
    top = float(np.percentile(grey, 99))
    if top <= 0:
        raise ValueError("raw is black: the SFE's field needs something in view")
    mask = (grey > threshold * top).astype(np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((9, 9), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask)
    if n < 2:
        raise ValueError("raw: no bright field found")
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    pts = cv2.findNonZero((labels == k).astype(np.uint8))
    (cx, cy), r = cv2.minEnclosingCircle(pts)
    h, w = grey.shape
    if 2 * r < 0.5 * size or 2 * r > 1.1 * size:
        raise ValueError(f"raw: the bright field is {2 * r:.0f} px across, not a field of about {size} px "
                         "(is size right, and is the field in view?)")
    col, row = int(round(cx - (size - 1) / 2)), int(round(cy - (size - 1) / 2))
    col, row = min(max(col, 0), w - size), min(max(row, 0), h - size)
    return (col, row), float(min(r - 0.5, (size - 1) / 2))


def estimate_sfe_rotation(raw, board, *, crop_offset, size: int = 600) -> float:
    """The SFE's power-up rotation [rad] from a raw frame of a reference chessboard held with
    its rows along the image's x axis (the reference direction of thesis §5.2.1, step 3), as
    ``SfeCalibration.rotation_rad``: the angle of the board's rows in the cropped raw frame
    (image axes, y down). ``board`` is a :class:`toolkit.sensors.Chessboard` with an even number
    of squares along exactly one side, so that its 180-degree turn is told apart."""
    from ..imaging.calibration import grey8

    nx, ny = board.inner_corners
    if (nx + ny) % 2 == 0:
        raise ValueError(f"board must have an even number of squares along exactly one side (inner corners "
                         f"{nx}x{ny} give {nx + 1}x{ny + 1} squares, which look the same turned by 180 degrees)")
    img = grey8(raw, "raw")
    c0, r0 = (int(v) for v in crop_offset)
    crop = img[r0:r0 + size, c0:c0 + size]
    found = board.detect(crop)
    if isinstance(found, str):
        raise ValueError(f"raw: {found} in the cropped frame")
    _, px, _ = found
    rows = px.reshape(ny, nx, 2)
    d = rows[:, -1] - rows[:, 0]  # each row's span, first to last corner: the board's x axis
    v = d.sum(axis=0)
    return float(np.arctan2(v[1], v[0]))


def sfe_calibration_from_images(field_image, board_image, board, intrinsics, *, size: int = 600) -> SfeCalibration:
    """The SFE's :class:`~toolkit.imaging.SfeCalibration` measured, not typed in: the crop and
    field from ``field_image`` (any raw frame, :func:`estimate_sfe_field`), the rotation from
    ``board_image`` (a raw frame of the reference board, :func:`estimate_sfe_rotation`), and the
    ``intrinsics`` calibrated on cropped, de-rotated frames (step 4)."""
    crop, radius = estimate_sfe_field(field_image, size=size)
    rotation = estimate_sfe_rotation(board_image, board, crop_offset=crop, size=size)
    return SfeCalibration(intrinsics, rotation, crop, size, radius)


class VideoSfe:
    """A live SFE (its frame grabber as a ``cv2.VideoCapture`` device, as the Epiphan grabber of
    thesis §5.2.1 is on Linux) or an SFE video, behind the simulated SFE's interface:
    :meth:`capture` gives the next frame preprocessed with ``calibration``, as a
    :class:`toolkit.frames.Frame` stamped with ``time.monotonic()`` whose pose is the identity
    (the executor puts the tracker's SFE pose on it)."""

    def __init__(self, source, *, calibration: SfeCalibration):
        import cv2

        if not isinstance(calibration, SfeCalibration):
            raise TypeError(f"calibration must be an SfeCalibration, got {type(calibration).__name__}")
        if isinstance(source, bool) or not isinstance(source, (int, str, os.PathLike)):
            raise TypeError(f"source must be a device index or a video file, got {type(source).__name__}")
        if not isinstance(source, int) and not Path(source).is_file():
            raise CameraError(f"SFE: no such video file {str(source)!r}")
        self.source, self.calibration = source, calibration
        self._cap = cv2.VideoCapture(source if isinstance(source, int) else str(source))
        if not self._cap.isOpened():
            self._cap.release()
            raise CameraError(f"SFE: OpenCV cannot open {source!r}")
        if isinstance(source, int):
            self._cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # the latest frame, not a buffered one

    def capture(self, *, fluorescence: bool = False) -> Frame:
        import time

        ok, img = self._cap.read()
        if not ok:
            raise CameraError(f"SFE ({self.source!r}) stopped: no frame (unplugged, or the end of the video)")
        rgb = np.ascontiguousarray(img[..., ::-1]) if img.ndim == 3 else img
        return Frame(preprocess_frame(rgb, calibration=self.calibration), np.eye(4),
                     self.calibration.ideal_intrinsics, time.monotonic())

    def close(self) -> None:
        self._cap.release()

    def __enter__(self) -> "VideoSfe":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
