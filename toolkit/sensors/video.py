"""A stereo webcam pair over OpenCV's ``cv2.VideoCapture``: the real cameras behind the same
small interface as the simulated ones (``capture() -> (left, right)``).

Each side is a **source** OpenCV opens:

- a device index (``0``, ``1``): a webcam, through the camera back-ends (V4L2 on Linux);
- a video file (``left.mp4``): the FFMPEG back-end;
- an image-sequence pattern in printf style (``left/frame_%04d.png``): OpenCV's own
  image-sequence back-end (``CAP_IMAGES``), the form a lab's recorder usually writes.

A grab thread grabs both cameras back to back and keeps the latest pair with its
``time.monotonic()`` stamps, so a slow consumer never reads a stale, buffered frame. :meth:`VideoStereo.capture` waits for a pair
that is newer than the last one on both sides and returns it as a :class:`StereoPair`: RGB
(OpenCV delivers BGR), the pair's time stamp and its **skew**, how far apart the two images
were grabbed. A recording is replayed at its own frame rate (or ``fps``), as it was recorded;
a camera that is missing raises :class:`CameraError` at once, and one that stops (unplugged,
or the end of a recording) raises it from the next :meth:`~VideoStereo.capture`, naming the
side and the source.

>>> import tempfile, pathlib, cv2, numpy as np
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> for side in ("left", "right"):
...     (d / side).mkdir()
...     for k in range(3):
...         _ = cv2.imwrite(str(d / side / f"{k:03d}.png"), np.full((8, 10, 3), (0, 0, 50 * k), np.uint8))
>>> with VideoStereo(str(d / "left" / "%03d.png"), str(d / "right" / "%03d.png"), fps=100) as cams:
...     pair = cams.capture()
...     left, right = pair                       # what a StereoTracker unpacks
>>> pair.left.shape, int(pair.left[0, 0, 0]) in (0, 50, 100), left.timestamp == pair.timestamp
((8, 10, 3), True, True)
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..frames import WebcamFrame

__all__ = ["VideoStereo", "StereoPair", "CameraError"]

SIDES = ("left", "right")


class CameraError(RuntimeError):
    """A camera that cannot be opened, delivers the wrong frames, or stopped."""


@dataclass(frozen=True, eq=False)
class StereoPair:
    """One pair from :class:`VideoStereo`.

    Attributes
    ----------
    left, right : (H, W, 3) uint8 ndarray
        RGB images.
    timestamp : float
        ``time.monotonic()`` seconds: the mean of the two grab times.
    skew_s : float
        How far apart the two images were grabbed [s].
    index : int
        Pairs returned so far by this :class:`VideoStereo`, this one included, less one.

    Unpacking it (``left, right = pair``) gives two :class:`toolkit.frames.WebcamFrame` with the
    pair's time stamp, which is what :class:`toolkit.control.StereoTracker` takes.
    """

    left: np.ndarray
    right: np.ndarray
    timestamp: float
    skew_s: float
    index: int

    def __iter__(self):
        yield WebcamFrame(self.left, self.timestamp, self.index)
        yield WebcamFrame(self.right, self.timestamp, self.index)


def _describe(source) -> str:
    return f"device {source}" if isinstance(source, int) else repr(str(source))


def _open(source, side: str, size, fps):
    if isinstance(source, bool) or not isinstance(source, (int, str, os.PathLike)):
        raise TypeError(f"{side} must be a device index, a video file or an image-sequence pattern, "
                        f"got {type(source).__name__}")
    if isinstance(source, int):
        if source < 0:
            raise ValueError(f"{side} must be a device index >= 0, got {source}")
        cap = cv2.VideoCapture(source)
        if cap.isOpened():
            if size is not None:
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, size[0])
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, size[1])
            if fps is not None:
                cap.set(cv2.CAP_PROP_FPS, fps)
        live = True
    else:
        text = str(source)
        if "%" in text:
            first = Path(text % 0).exists() or Path(text % 1).exists()
            if not Path(text).parent.is_dir() or not first:
                raise CameraError(f"{side} camera: no image sequence at {text!r} (its frame 0 or 1 does not exist)")
            cap = cv2.VideoCapture(text, cv2.CAP_IMAGES)
        else:
            if not Path(text).is_file():
                raise CameraError(f"{side} camera: no such video file {text!r}")
            cap = cv2.VideoCapture(text)
        live = False
    if not cap.isOpened():
        cap.release()
        raise CameraError(f"{side} camera: OpenCV cannot open {_describe(source)}"
                          + (" (is it plugged in, and not in use by another program?)" if live else ""))
    return cap, live


class _PairGrabber:
    """The grab thread: both cameras grabbed back to back (``grab()`` on each, then
    ``retrieve()``, as OpenCV advises for cameras that must be in step), the latest pair kept."""

    def __init__(self, caps, live, sources, period_s: float, size):
        self.caps, self.live, self.sources = caps, live, sources
        # an image sequence ends where its next file is missing: looked up first, so that OpenCV's
        # reader is not asked for it (it would log a warning for the missing file)
        self.sequences = [str(src) if not is_live and "%" in str(src) else None for src, is_live in zip(sources, live)]
        self.first = [0 if seq is None or Path(seq % 0).exists() else 1 for seq in self.sequences]
        self.period_s, self.size = period_s, size
        self.cond = threading.Condition()
        self.pair = None  # (left RGB, right RGB, timestamp, skew)
        self.count = 0
        self.error: str | None = None
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="VideoStereo grab", daemon=True)

    def _run(self) -> None:
        t0 = time.monotonic()
        k = 0
        while not self._stop.is_set():
            if not any(self.live):  # a recording plays at its own rate
                delay = t0 + k * self.period_s - time.monotonic()
                if delay > 0 and self._stop.wait(delay):
                    break
            stamps = []
            for n, (side, cap, live) in enumerate(zip(SIDES, self.caps, self.live)):
                seq = self.sequences[n]
                if seq is not None and not Path(seq % (self.first[n] + k)).exists():
                    return self._fail(side, f"the recording ended after {k} frames")
                if not cap.grab():
                    return self._fail(side, "the device stopped delivering frames" if live
                                      else f"the recording ended after {k} frames")
                stamps.append(time.monotonic())
            images = []
            for side, cap in zip(SIDES, self.caps):
                ok, img = cap.retrieve()
                if not ok or img is None:
                    return self._fail(side, "a grabbed frame could not be decoded")
                if img.ndim == 2:
                    img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
                if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
                    return self._fail(side, f"it delivers {img.dtype} frames of shape {img.shape}, not 8-bit colour")
                h, w = img.shape[:2]
                if self.size is not None and (w, h) != tuple(self.size):
                    return self._fail(side, f"it delivers {w}x{h} frames, size asks {self.size[0]}x{self.size[1]}")
                images.append(np.ascontiguousarray(img[..., ::-1]))  # BGR to RGB
            if images[0].shape != images[1].shape:
                return self._fail("right", f"its frames are {images[1].shape[1]}x{images[1].shape[0]}, the left "
                                  f"camera's {images[0].shape[1]}x{images[0].shape[0]}")
            with self.cond:
                self.pair = (images[0], images[1], 0.5 * (stamps[0] + stamps[1]), stamps[1] - stamps[0])
                self.count += 1
                self.cond.notify_all()
            k += 1

    def _fail(self, side: str, why: str) -> None:
        source = self.sources[SIDES.index(side)]
        with self.cond:
            self.error = f"{side} camera ({_describe(source)}) stopped: {why}"
            self.cond.notify_all()

    def stop(self) -> None:
        self._stop.set()
        if self.thread.is_alive() and self.thread is not threading.current_thread():
            self.thread.join(timeout=2.0)
        for cap in self.caps:
            cap.release()


class VideoStereo:
    """The stereo webcam pair over ``cv2.VideoCapture`` (see the module notes).

    Parameters
    ----------
    left, right : int, str or path
        Each camera's source: a device index, a video file, or an image-sequence pattern in
        printf style (``"rec/left_%04d.png"``).
    size : (width, height), optional
        Asked of a device; for every source, frames of another size are refused
        (:class:`CameraError`), since a calibration holds for one resolution only.
    fps : float, optional
        Asked of a device; a recording plays at this rate (default its own, or 30 when it does
        not say, as an image sequence does not).
    timeout_s : float
        :meth:`capture` raises :class:`CameraError` when no new pair comes within this time.
    """

    def __init__(self, left, right, *, size=None, fps=None, timeout_s: float = 2.0):
        if size is not None:
            try:
                size = (int(size[0]), int(size[1]))
            except (TypeError, ValueError, IndexError):
                raise TypeError(f"size must be (width, height) in pixels, got {size!r}") from None
            if min(size) <= 0:
                raise ValueError(f"size must be positive (width, height), got {size!r}")
        if fps is not None:
            fps = float(fps)
            if not (np.isfinite(fps) and fps > 0):
                raise ValueError(f"fps must be a positive frame rate, got {fps!r}")
        self.timeout_s = float(timeout_s)
        if not self.timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s!r}")
        self.size, self.sources = size, (left, right)
        caps, live = [], []
        try:
            for side, source in zip(SIDES, self.sources):
                cap, is_live = _open(source, side, size, fps)
                caps.append(cap)
                live.append(is_live)
        except BaseException:
            for cap in caps:
                cap.release()
            raise
        rate = fps or (0.0 if any(live) else caps[0].get(cv2.CAP_PROP_FPS)) or 30.0
        if not (np.isfinite(rate) and 0 < rate < 1000):
            rate = 30.0
        self.fps = float(rate)
        self._grabber = _PairGrabber(caps, live, self.sources, 1.0 / self.fps, size)
        self._seen = 0
        self.index = -1
        self._grabber.thread.start()

    def capture(self) -> StereoPair:
        """The next pair, newer than the last one returned (waits up to ``timeout_s``)."""
        g = self._grabber
        deadline = time.monotonic() + self.timeout_s
        with g.cond:
            while g.count <= self._seen and g.error is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise CameraError(f"the cameras ({_describe(self.sources[0])}, {_describe(self.sources[1])}) "
                                      f"sent no new pair for {self.timeout_s:.1f} s")
                g.cond.wait(left)
            if g.count <= self._seen:
                raise CameraError(g.error)
            a, b, t, skew = g.pair
            self._seen = g.count
        self.index += 1
        return StereoPair(a, b, t, abs(skew), self.index)

    def close(self) -> None:
        grabber = getattr(self, "_grabber", None)
        if grabber is not None:
            grabber.stop()

    def __enter__(self) -> "VideoStereo":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        return (f"VideoStereo({_describe(self.sources[0])}, {_describe(self.sources[1])}, fps={self.fps:g}"
                + (f", size={self.size}" if self.size else "") + ")")
