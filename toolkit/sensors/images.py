"""Images from disk: PNG, JPEG, TIFF (8 and 16 bit, multi-page) and the frames of a video.

OpenCV reads and writes colour images in BGR order; everything here returns RGB, as the
toolkit's algorithms take it. Bit depth is kept: a 16-bit TIFF comes back as ``uint16``.

>>> import tempfile, pathlib, cv2, numpy as np
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> rgb = np.zeros((4, 6, 3), np.uint8); rgb[..., 0] = 200  # red
>>> _ = cv2.imwrite(str(d / "a.png"), rgb[..., ::-1])       # OpenCV writes BGR
>>> img = load_image(d / "a.png")
>>> img.shape, img.dtype.name, int(img[0, 0, 0])
((4, 6, 3), 'uint8', 200)
"""

from __future__ import annotations

import glob
import os
from pathlib import Path

import cv2
import numpy as np

__all__ = ["load_image", "load_images", "VIDEO_SUFFIXES", "IMAGE_SUFFIXES"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm")


def _path(path, name: str = "path") -> Path:
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"{name} must be a file path (str or Path), got {type(path).__name__}")
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{name}: no such file {str(p)!r}")
    if p.is_dir():
        raise ValueError(f"{name} must be a file, got the folder {str(p)!r}")
    return p


def _rgb(img: np.ndarray) -> np.ndarray:
    """OpenCV's channel order (BGR, BGRA) to RGB (RGBA); gray stays gray."""
    if img.ndim == 3 and img.shape[2] == 3:
        return np.ascontiguousarray(img[..., ::-1])
    if img.ndim == 3 and img.shape[2] == 4:
        return np.ascontiguousarray(img[..., [2, 1, 0, 3]])
    if img.ndim == 3 and img.shape[2] == 1:
        return img[..., 0]
    return img


def _video_frames(p: Path, limit: int | None = None) -> list:
    cap = cv2.VideoCapture(str(p))
    try:
        if not cap.isOpened():
            raise ValueError(f"path: OpenCV cannot open the video {str(p)!r}")
        out = []
        while limit is None or len(out) < limit:
            ok, frame = cap.read()
            if not ok:
                break
            out.append(_rgb(frame))
    finally:
        cap.release()
    if not out:
        raise ValueError(f"path: the video {str(p)!r} has no frame OpenCV can decode")
    return out


def _pages(p: Path) -> list:
    ok, pages = cv2.imreadmulti(str(p), flags=cv2.IMREAD_UNCHANGED)
    if not ok or not pages:
        raise ValueError(f"path: OpenCV cannot decode {str(p)!r} as an image")
    return [_rgb(np.asarray(pg)) for pg in pages]


def _read(p: Path, *, limit: int | None = None) -> list:
    suffix = p.suffix.lower()
    if suffix in VIDEO_SUFFIXES:
        return _video_frames(p, limit)
    if suffix in (".tif", ".tiff"):
        return _pages(p)
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None:
        if suffix not in IMAGE_SUFFIXES:
            raise ValueError(f"path: {str(p)!r} is neither an image ({', '.join(IMAGE_SUFFIXES)}) nor a video "
                             f"({', '.join(VIDEO_SUFFIXES)}) that OpenCV can read")
        raise ValueError(f"path: OpenCV cannot decode {str(p)!r} as an image (a damaged or empty file?)")
    return [_rgb(img)]


def load_image(path, *, page: int = 0) -> np.ndarray:
    """One image from ``path``: (H, W, 3) RGB, (H, W, 4) RGBA or (H, W) gray, ``uint8`` or
    ``uint16`` as stored.

    ``page`` picks a page of a multi-page TIFF, or a frame of a video (0, the first).
    What an algorithm accepts it says itself: :func:`toolkit.imaging.segment_fluorescence`
    takes RGB, 8 or 16 bit, and refuses RGBA by name.
    """
    p = _path(path)
    if isinstance(page, bool) or not isinstance(page, (int, np.integer)) or page < 0:
        raise ValueError(f"page must be an integer >= 0, got {page!r}")
    frames = _read(p, limit=page + 1)
    if page >= len(frames):
        raise ValueError(f"page must be below {len(frames)} ({str(p)!r} has {len(frames)}), got {page}")
    return frames[page]


def load_images(pattern) -> list:
    """Every image matching ``pattern`` (a glob, a folder, or one file), in name order, with
    every page of a multi-page TIFF and every frame of a video, as :func:`load_image` gives
    them."""
    if isinstance(pattern, (list, tuple)):
        files = [_path(p, "pattern") for p in pattern]
    else:
        if not isinstance(pattern, (str, os.PathLike)):
            raise TypeError(f"pattern must be a glob, a folder or a file path, got {type(pattern).__name__}")
        text = str(pattern)
        if os.path.isdir(text):
            files = sorted(p for p in Path(text).iterdir()
                           if p.suffix.lower() in IMAGE_SUFFIXES + VIDEO_SUFFIXES)
        else:
            files = [Path(f) for f in sorted(glob.glob(text))]
        if not files:
            raise FileNotFoundError(f"pattern: no image or video matches {text!r}")
    out = []
    for p in files:
        out += _read(p)
    return out
