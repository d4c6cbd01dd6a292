"""The SFE's raster scan of the cavity (thesis Table 6.1: 7x7 stops 4 mm apart), on any robot.

With a stereo tracker, each frame carries the SFE pose the webcams measure, so the map is
built in the frame the execution is tracked in.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from .._validate import as_int
from .motion import settle

__all__ = ["scan_positions", "raster_scan"]


def scan_positions(*, n: int = 7, spacing_mm: float = 4.0, height_mm: float = 5.0, centre=(0.0, 0.0)) -> np.ndarray:
    """The raster's tool-tip positions, (n*n, 3), row by row in boustrophedon order (no long jumps)."""
    n = as_int(n, "n", min=1)
    offsets = (np.arange(n) - (n - 1) / 2.0) * spacing_mm
    pts = []
    for i, y in enumerate(offsets):
        xs = offsets if i % 2 == 0 else offsets[::-1]
        pts.extend((centre[0] + x, centre[1] + y, height_mm) for x in xs)
    return np.array(pts)


def raster_scan(robot, camera, *, n: int = 7, spacing_mm: float = 4.0, height_mm: float = 5.0,
                raw: bool = False, settle_s: float = 0.5, tracker=None, frames_per_pose: int = 6,
                should_stop=None, progress=None) -> list:
    """Raster the SFE over the cavity (thesis Table 6.1: 7x7 at 4 mm) and capture a frame at each stop.

    ``height_mm`` is the tool tip's height above the rim plane: 5 mm keeps the SFE 12 mm above
    the floor and under 15 mm above the wall everywhere in the default raster.

    With a ``tracker`` (a :class:`toolkit.control.StereoTracker`), each frame's pose is the SFE
    pose the tracker measures at the stop (``world_from_sfe``, ``frames_per_pose`` webcam pairs
    with fresh filters) instead of the robot's belief, so the map is built in the frame the
    execution is tracked in. A stop where the tracker cannot see the markers raises
    ``RuntimeError``: the scan never falls back to the belief without saying so.

    ``camera`` is anything with ``capture()`` (and ``capture_raw()`` for ``raw``), such as the
    simulator's SFE. The robot waits ``settle_s`` with its ``wait`` when it has one (the
    simulator's clock), else in real time. ``should_stop()``, when given, is asked before each
    stop; True ends the scan early with the frames so far. ``progress(done, total)``, when
    given, is called after each frame.
    """
    frames = []
    stops = scan_positions(n=n, spacing_mm=spacing_mm, height_mm=height_mm)
    for k, p in enumerate(stops):
        if should_stop is not None and should_stop():
            break
        robot.move_to(p)
        wait = getattr(robot, "wait", None)
        (wait if wait is not None else time.sleep)(settle_s)  # out-wait the motion blur (section 6.2.3)
        pose = None
        if tracker is not None:
            tracked = settle(tracker, int(frames_per_pose))
            if tracked is None:
                raise RuntimeError(f"the stereo tracker lost the markers at scan stop {k} ({p.tolist()} mm)")
            pose = tracked.world_from_sfe
        f = camera.capture_raw() if raw else camera.capture()
        frames.append(f if pose is None else replace(f, world_from_camera=pose))
        if progress is not None:
            progress(len(frames), len(stops))
    return frames
