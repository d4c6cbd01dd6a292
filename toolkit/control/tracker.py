"""Stereo tracking of the tool adapter's markers (thesis §5.3.1, Fig. 5.6; adapter of §6.1.2).

Each webcam image is segmented for the blue markers (:func:`detect_markers`). Blobs are
paired across the two images along the rectified rows, triangulated, and assigned to the
adapter's markers by the rigid fit that explains them best: the adapter's markers form a
scalene triangle, so exactly one assignment fits. Each marker's pixel track in each image is
smoothed by its own Kalman filter (eq. 5.1-5.2), as in Fig. 5.6; a jump beyond ``gate_px``
(the robot moved) restarts that track at the measurement. The filtered pixels are
triangulated, taken into the world with ``world_from_stereo``, and the adapter's marker
model is fitted to them: that rigid transform is ``world_from_tool``, and
``world_from_sfe`` follows from the adapter's design.

A frame in which any marker is not seen in both images (or with more than 8 blobs in an
image, where the assignment would be a guess) yields ``None``: the tracker never fills in a
marker it did not see.

:meth:`StereoTracker.measure` searches a region of interest, as real trackers do: a window
around where the markers were last seen, grown by how far they can have moved since, and the
whole frame when they are not all found there (or were never seen). With frames that render
on demand (the simulator's) only the windows are drawn; the poses are those of the whole
frame (``tests/test_control.py``).
"""

from __future__ import annotations

import itertools
import time as _time
from dataclasses import dataclass

import numpy as np

from .._validate import as_positive_float, as_transform
from ..geometry import fit_rigid
from ..robot.interface import ToolPose
from .calibration import StereoCalibration
from .kalman import KalmanFilter
from .markers import detect_markers

__all__ = ["StereoTracker", "TrackedPose"]


@dataclass(frozen=True, eq=False, kw_only=True)
class TrackedPose(ToolPose):
    """One tracked pose of the adapter: a :class:`~toolkit.robot.ToolPose` (``world_from_tool``,
    ``timestamp``, ``tool_from_sfe``; ``tip`` and ``world_from_sfe``) with the markers it was
    fitted to and how far to trust it.

    Attributes
    ----------
    markers : (N, 3) ndarray
        The markers in the world [mm], filtered, in the adapter's marker order.
    raw_markers : (N, 3) ndarray
        The same from this frame's centroids alone (no filtering).
    raw_world_from_tool : (4, 4) ndarray
        The fit to ``raw_markers``.
    residual_mm : float
        RMS distance of the markers from the fitted model [mm]: how much to trust the pose.
    frames_filtered : int
        Frames since the tracks last restarted (1: nothing averaged yet).
    """

    markers: np.ndarray
    raw_markers: np.ndarray
    raw_world_from_tool: np.ndarray
    residual_mm: float
    frames_filtered: int

    @property
    def raw_tip(self) -> np.ndarray:
        return self.raw_world_from_tool[:3, 3].copy()


class StereoTracker:
    """Tracks the adapter with the calibrated webcam pair.

    Parameters
    ----------
    calibration : StereoCalibration
    adapter : object
        With ``markers`` (N, 3): the marker centres in the tool frame [mm], and
        ``tool_from_sfe`` (4, 4). :class:`toolkit.adapter.ToolAdapter` is one.
    world_from_stereo : (4, 4) array_like
        The left camera's frame in the world (from :func:`register_to_world`).
    cameras : object, optional
        Anything with ``capture() -> (left, right)``, for :meth:`measure`.
    color : str
        The markers' colour.
    filtered : bool
        Smooth each marker's pixels with a Kalman filter (the thesis' design). False gives
        the raw centroid tracker.
    gate_px : float
        A measurement farther than this from a track's prediction restarts the track.
    epipolar_px : float
        Blobs pair up across the images when their rectified rows differ by at most this.
    max_residual_mm : float
        Reject an assignment whose rigid fit leaves more than this RMS [mm].
    kalman : dict, optional
        Keyword arguments for each :class:`KalmanFilter` (default the thesis' values).
    detector : dict, optional
        Keyword arguments for :func:`detect_markers`.
    roi : bool
        :meth:`measure` searches a window around the markers last seen first (default), and
        the whole frame when they are not all found there. False: always the whole frame.
    roi_margin_px : float
        Each marker's window reaches this far beyond the blob's own room (its radius and the
        6 px its edge fit reads) around where it was last seen [px] ...
    roi_speed_px_s : float
        ... plus this much per second since they were seen (how fast their images can move).
        The defaults hold the images' largest moves over the trials' frames with room to spare:
        measured over trial 1 (1,367 tracked pairs), at most 5.6 px between frames 0.13 s
        apart (the window allows 16) and 12 px at up to 0.5 s (38); after a long move
        the whole frame finds them.
    """

    def __init__(self, calibration, adapter, *, world_from_stereo, cameras=None, color: str = "blue",
                 filtered: bool = True, gate_px: float = 3.0, epipolar_px: float = 2.0,
                 max_residual_mm: float = 1.0, kalman: dict | None = None, detector: dict | None = None,
                 roi: bool = True, roi_margin_px: float = 8.0, roi_speed_px_s: float = 60.0):
        if not isinstance(calibration, StereoCalibration):
            raise TypeError(f"calibration must be a StereoCalibration, got {type(calibration).__name__}")
        model = np.asarray(getattr(adapter, "markers", None), dtype=float)
        if model.ndim != 2 or model.shape[1] != 3 or len(model) < 3:
            raise ValueError(f"adapter must have markers of shape (N >= 3, 3) in the tool frame, got {model.shape}")
        self.calibration = calibration
        self.adapter = adapter
        self.model = model
        self.tool_from_sfe = as_transform(getattr(adapter, "tool_from_sfe", np.eye(4)), "adapter.tool_from_sfe")
        self.world_from_stereo = as_transform(world_from_stereo, "world_from_stereo")
        if cameras is not None and not callable(getattr(cameras, "capture", None)):
            raise TypeError(f"cameras must have a capture() method, got {type(cameras).__name__}")
        self.cameras = cameras
        self.color = color
        self.filtered = bool(filtered)
        self.gate_px = as_positive_float(gate_px, "gate_px")
        self.epipolar_px = as_positive_float(epipolar_px, "epipolar_px")
        self.max_residual_mm = as_positive_float(max_residual_mm, "max_residual_mm")
        self.kalman = dict(kalman or {})
        self.detector = dict(detector or {})
        if not isinstance(roi, (bool, np.bool_)):
            raise TypeError(f"roi must be True or False, got {type(roi).__name__}")
        self.roi = bool(roi)
        self.roi_margin_px = as_positive_float(roi_margin_px, "roi_margin_px")
        self.roi_speed_px_s = as_positive_float(roi_speed_px_s, "roi_speed_px_s")
        # (left px, right px, timestamp, left radii, right radii) where the markers were last all seen
        self._seen = None
        self._radii: dict = {}  # (u, v) -> blob radius [px] of this frame pair's detections
        self.roi_stats = {"window": 0, "whole frame": 0}  # how measure() found the markers (or lost them)
        self._check_layout()
        self.reset()

    def _check_layout(self) -> None:
        """The marker layout must not fit itself under a swap of markers (the isosceles trap)."""
        n = len(self.model)
        for perm in itertools.permutations(range(n)):
            if perm == tuple(range(n)):
                continue
            _, rms = fit_rigid(self.model[list(perm)], self.model)
            if rms < 0.5:
                raise ValueError(f"adapter markers fit themselves with markers {perm} swapped (RMS {rms:.2f} mm): "
                                 "the pose would be ambiguous; use a layout without that symmetry")

    def reset(self, *, at_rest: bool = False) -> None:
        """Forget the tracks (the tool moved, or a camera was bumped).

        ``at_rest=True`` says the tool now stands still (the robot reported its move done):
        the new tracks start with zero velocity, known to the process noise, instead of an
        unknown one. Over the few frames of a check this makes each filter average its
        measurements; with an unknown velocity it extrapolates their noise. Measured on a
        still tool after 6 frames: tip std 0.059 / 0.142 / 0.024 mm with an unknown velocity,
        against 0.035 / 0.077 / 0.013 for the plain mean of the 6 raw tips.
        """
        n = len(self.model)
        options = dict(self.kalman)
        if at_rest:
            options["initial_velocity_var"] = options.get("sigma_p2", 1e-4)
        self._filters = [[KalmanFilter(**options) for _ in range(n)] for _ in range(2)]
        self._age = 0
        self.last: TrackedPose | None = None

    # ------------------------------------------------------------------ one frame pair

    def _assign(self, left_px: np.ndarray, right_px: np.ndarray, *, in_order: bool = False):
        """(left pixels, right pixels) per model marker, or None when no assignment fits.

        ``in_order``: row k of both is likely marker k (each found in its own window); that
        assignment is taken when it fits (the scalene layout leaves no other one that does),
        and all of them are tried otherwise.
        """
        n = len(self.model)
        if len(left_px) < n or len(right_px) < n or len(left_px) > 8 or len(right_px) > 8:
            return None
        rl = self.calibration.rectify(left_px, "left")
        rr = self.calibration.rectify(right_px, "right")
        if in_order and len(left_px) == n and len(right_px) == n and \
                np.all(np.abs(rl[:, 1] - rr[:, 1]) <= self.epipolar_px) and np.all(rl[:, 0] - rr[:, 0] > 0):
            _, rms = fit_rigid(self.model, self.calibration.triangulate(left_px, right_px))
            if rms < 0.5 * self.max_residual_mm:
                return left_px, right_px
        pairs = [(i, j) for i in range(len(rl)) for j in range(len(rr))
                 if abs(rl[i, 1] - rr[j, 1]) <= self.epipolar_px and rl[i, 0] - rr[j, 0] > 0]
        if len(pairs) < n:
            return None
        pts = self.calibration.triangulate(left_px[[p[0] for p in pairs]], right_px[[p[1] for p in pairs]])
        best, best_rms = None, self.max_residual_mm
        for combo in itertools.permutations(range(len(pairs)), n):
            ls = {pairs[c][0] for c in combo}
            rs = {pairs[c][1] for c in combo}
            if len(ls) < n or len(rs) < n:
                continue
            _, rms = fit_rigid(self.model, pts[list(combo)])
            if rms < best_rms:
                best, best_rms = combo, rms
        if best is None:
            return None
        return left_px[[pairs[c][0] for c in best]], right_px[[pairs[c][1] for c in best]]

    def update(self, left, right, *, timestamp: float | None = None) -> TrackedPose | None:
        """Track one image pair: a :class:`TrackedPose`, or None when the markers are not all seen.

        ``left`` and ``right`` are RGB images or objects with ``image`` (and ``timestamp``).
        The whole of each image is searched.
        """
        return self._track(lambda: [self._detect(img) for img in (left, right)], self._timestamp(left, timestamp))

    @staticmethod
    def _timestamp(frame, timestamp=None) -> float:
        if timestamp is None:
            timestamp = getattr(frame, "timestamp", None)
        return float(_time.monotonic() if timestamp is None else timestamp)

    def _detect(self, image) -> np.ndarray:
        pts, areas = detect_markers(image, color=self.color, return_areas=True, **self.detector)
        self._radii.update(zip(map(tuple, pts.tolist()), np.sqrt(areas / np.pi).tolist()))
        return pts

    def _track(self, detect, timestamp: float, window=None) -> TrackedPose | None:
        """Predict, assign the detections (``window()`` first when given, then ``detect()``), update."""
        for cam in range(2):
            for f in self._filters[cam]:
                f.predict()
        assigned = None
        self._radii = {}
        if window is not None:
            found = window()
            assigned = None if found is None else self._assign(found[0], found[1], in_order=found[2])
            if assigned is not None:
                self.roi_stats["window"] += 1
        if assigned is None:
            found = detect()
            assigned = self._assign(found[0], found[1])
            if window is not None:
                self.roi_stats["whole frame"] += 1
        if assigned is None:
            self.last = None
            return None
        radii = [np.array([self._radii.get(tuple(p), 10.0) for p in px.tolist()]) for px in assigned]
        self._seen = (assigned[0], assigned[1], timestamp, radii[0], radii[1])
        restarted = False
        for cam in range(2):
            for f, y in zip(self._filters[cam], assigned[cam]):
                if not f.initialized or not self.filtered or np.hypot(*(f.position - y)) > self.gate_px:
                    f.reset(y)
                    restarted = True
                else:
                    f.update(y)
        self._age = 1 if restarted else self._age + 1
        filt = [np.array([f.position for f in self._filters[cam]]) for cam in range(2)]
        W = self.world_from_stereo
        raw = self.calibration.triangulate(*assigned) @ W[:3, :3].T + W[:3, 3]
        markers = self.calibration.triangulate(*filt) @ W[:3, :3].T + W[:3, 3]
        T, rms = fit_rigid(self.model, markers)
        T_raw, _ = fit_rigid(self.model, raw)
        self.last = TrackedPose(T, timestamp, self.tool_from_sfe, markers=markers, raw_markers=raw, raw_world_from_tool=T_raw,
                                residual_mm=rms, frames_filtered=self._age)
        return self.last

    def _windows(self, frames, timestamp: float):
        """Per camera, the windows (r0, r1, c0, c1, h, w) around the markers last seen, each with
        the markers it holds ([k, ...]: one each, merged where they overlap), or None: search
        the whole frames."""
        if not self.roi or self._seen is None:
            return None
        dt = max(timestamp - self._seen[2], 0.0)
        allowance = self.roi_margin_px + self.roi_speed_px_s * dt
        out = []
        for frame, px, radii in zip(frames, self._seen[:2], self._seen[3:5]):
            shape = getattr(frame, "shape", None) or np.shape(getattr(frame, "image", frame))
            h, w = int(shape[0]), int(shape[1])
            boxes = []
            for k, ((u, v), r) in enumerate(zip(px, radii)):
                reach = r + 6.0 + allowance
                boxes.append([int(np.floor(v - reach)), int(np.ceil(v + reach)) + 1, int(np.floor(u - reach)),
                              int(np.ceil(u + reach)) + 1, [k]])
            merged = True
            while merged and len(boxes) > 1:  # a marker inside another's window is found in one merged window
                merged = False
                for a, b in itertools.combinations(range(len(boxes)), 2):
                    A, B = boxes[a], boxes[b]
                    if A[0] < B[1] and B[0] < A[1] and A[2] < B[3] and B[2] < A[3]:
                        boxes[a] = [min(A[0], B[0]), max(A[1], B[1]), min(A[2], B[2]), max(A[3], B[3]), A[4] + B[4]]
                        del boxes[b]
                        merged = True
                        break
            clipped = []
            for r0, r1, c0, c1, members in boxes:
                r0, r1, c0, c1 = max(r0, 0), min(r1, h), max(c0, 0), min(c1, w)
                if r1 <= r0 or c1 <= c0:
                    return None  # gone from the frame
                clipped.append(((r0, r1, c0, c1, h, w), members))
            if sum((b[1] - b[0]) * (b[3] - b[2]) for b, _ in clipped) > 0.5 * h * w:
                return None  # the windows would be most of the frame
            out.append(clipped)
        return out

    def _detect_windows(self, frame, boxes, seen: np.ndarray) -> np.ndarray | None:
        """The markers found in their windows, in frame pixels and the model's order: for marker
        k, the blob nearest to where it was last seen (``seen[k]``) in its window. None when one
        is missing or may be cut by its window's edge, or when two markers found the same blob
        (one hidden beside the other): the whole frame decides then."""
        found = np.empty((len(seen), 2))
        many = getattr(frame, "windows", None)  # a frame that renders its windows at once (the simulator's)
        images = many([b[:4] for b, _ in boxes]) if callable(many) else [None] * len(boxes)
        for (box, members), img in zip(boxes, images):
            pts = self._detect_window(frame, box, seen[members], img)
            if pts is None:
                return None
            found[members] = pts
        if len(found) > 1:
            d = np.linalg.norm(found[:, None, :] - found[None, :, :], axis=2)
            if (d[np.triu_indices(len(found), 1)] < 1.0).any():
                return None
        return found

    def _detect_window(self, frame, box, near_px: np.ndarray, img=None) -> np.ndarray | None:
        """In one window (its pixels ``img`` when read already), the blob nearest to each of
        ``near_px`` (frame pixels), in frame pixels; None when there is none, or when one may be
        cut by the window's edge."""
        r0, r1, c0, c1, h, w = box
        if img is None:
            window = getattr(frame, "window", None)
            img = window(r0, r1, c0, c1) if callable(window) else \
                np.asarray(getattr(frame, "image", frame))[r0:r1, c0:c1]
        pts, areas = detect_markers(img, color=self.color, return_areas=True, **self.detector)
        if not len(pts):
            return None
        offset = np.array([c0, r0], float)
        nearest = np.argmin(np.linalg.norm(pts[None, :, :] + offset - near_px[:, None, :], axis=2), axis=1)
        u, v = pts[nearest].T
        room = np.sqrt(areas[nearest] / np.pi) + 6.0
        # the edge fit reads up to 4 px beyond a blob: nearer the window's edge than the frame's,
        # it would read pixels the frame has and the window has not
        near = ((u - room < 0) & (c0 > 0)) | ((u + room > c1 - c0 - 1) & (c1 < w)) | \
               ((v - room < 0) & (r0 > 0)) | ((v + room > r1 - r0 - 1) & (r1 < h))
        if near.any():
            return None
        self._radii.update(zip(map(tuple, (pts[nearest] + offset).tolist()), (room - 6.0).tolist()))
        return pts[nearest] + offset

    def measure(self) -> TrackedPose | None:
        """Grab a fresh pair from ``cameras`` and track it: in the windows around the markers
        last seen first (``roi``), in the whole frames when they are not all found there."""
        if self.cameras is None:
            raise RuntimeError("this tracker has no cameras: pass cameras=... or call update(left, right)")
        left, right = self.cameras.capture()
        timestamp = self._timestamp(left)
        boxes = self._windows((left, right), timestamp)
        detect = lambda: [self._detect(img) for img in (left, right)]  # noqa: E731
        if boxes is None:
            return self._track(detect, timestamp)

        def window():
            found = [self._detect_windows(f, b, px) for f, b, px in zip((left, right), boxes, self._seen[:2])]
            if any(f is None for f in found):
                return None
            return found[0], found[1], True
        return self._track(detect, timestamp, window)
