"""The small interfaces the real and the simulated devices share, as ``typing.Protocol`` classes.

Anything with these methods plugs into the tracker, the executor, the procedure and the cell;
``isinstance(x, Cameras)`` checks the methods are there (not their signatures).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

__all__ = ["Cameras", "Tracker", "Sfe"]


@runtime_checkable
class Cameras(Protocol):
    """A stereo webcam pair: ``capture()`` returns ``(left, right)``, RGB ``uint8`` images or
    objects with ``.image`` and ``.timestamp`` (:class:`toolkit.sensors.VideoStereo`, the
    simulated ``StereoCameras``). Frames that also have ``window(r0, r1, c0, c1)`` let the
    tracker read only the windows it searches (:class:`toolkit.frames.WebcamFrame` slices its
    image; the simulator's ``RenderedFrame`` renders only those pixels)."""

    def capture(self): ...


@runtime_checkable
class Tracker(Protocol):
    """The tool's tracker: ``measure()`` takes a fresh pair and returns a pose (with
    ``world_from_tool``, ``world_from_sfe`` and ``timestamp``) or None when the markers are not
    all seen; ``reset(at_rest=False)`` restarts its filters; ``last`` is the last pose
    (:class:`toolkit.control.StereoTracker`)."""

    def measure(self): ...

    def reset(self, *, at_rest: bool = False) -> None: ...


@runtime_checkable
class Sfe(Protocol):
    """The SFE: ``capture(fluorescence=False)`` returns a preprocessed
    :class:`toolkit.frames.Frame` (:class:`toolkit.sensors.VideoSfe`,
    :class:`toolkit.sensors.SfeSource`, the simulated ``World``)."""

    def capture(self, *, fluorescence: bool = False): ...
