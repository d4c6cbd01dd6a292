"""A point arm and its tracker: the lightest bench for the hardware cell.

The stand-in server moves a :class:`PointArm` by every increment it applies (optionally with a
gain error, as cables stretch), and :class:`PointTracker` sees it at a frame rate with noise.
There is no rendering, so hundreds of fuzzed plans and minute-long streams run in seconds;
``arm.path`` records every position the arm was commanded to, the judge of what reached it.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

__all__ = ["PointArm", "PointTracker", "PointPose"]


class PointArm:
    """A tool tip that moves by the increments it is given.

    Parameters
    ----------
    start : (3,) array_like
        Where the tip is [mm].
    gain : float or (3,) array_like
        Real motion per commanded millimetre (1: exact).
    dt : float
        Time step of ``wait`` [s] (for :class:`toolkit.robot.SimClock`).
    """

    def __init__(self, start=(0.0, 0.0, 8.0), *, gain=1.0, dt: float = 0.02):
        self.position = np.asarray(start, float).reshape(3).copy()
        self.gain = np.broadcast_to(np.asarray(gain, float), (3,)).copy()
        self.dt = float(dt)
        self.time = 0.0
        self.path = [self.position.copy()]  # every position an increment put it at
        self.applied = 0
        self.listeners = []
        self._lock = threading.Lock()

    def increment(self, arm: int, delta_mm) -> None:
        if arm != 0:
            return
        with self._lock:
            self.position = self.position + self.gain * np.asarray(delta_mm, float)
            self.path.append(self.position.copy())
            self.applied += 1

    def hold(self) -> None:
        pass

    def wait(self, seconds: float) -> None:
        if seconds > 0:
            self.time += float(seconds)
            for listener in self.listeners:
                listener(self)

    def true_tip(self) -> np.ndarray:
        with self._lock:
            return self.position.copy()


@dataclass(frozen=True, eq=False)
class PointPose:
    world_from_tool: np.ndarray
    timestamp: float

    @property
    def tip(self) -> np.ndarray:
        return self.world_from_tool[:3, 3].copy()

    @property
    def world_from_sfe(self) -> np.ndarray:
        return self.world_from_tool


class PointTracker:
    """Sees a :class:`PointArm` at ``fps`` with Gaussian noise ``noise_mm`` (per axis).

    ``measure()`` waits for the next frame, as a webcam does, on ``clock`` (default the arm's
    simulated time, :class:`toolkit.robot.SimClock`; a :class:`toolkit.robot.RealClock`
    streams in real time). Time stamps are on that clock.
    """

    def __init__(self, arm: PointArm, *, fps: float = 30.0, noise_mm=0.0, seed: int = 0, clock=None):
        from ..robot.clock import SimClock

        self.arm = arm
        self.clock = SimClock(arm) if clock is None else clock
        self.fps = float(fps)
        self.noise = np.broadcast_to(np.asarray(noise_mm, float), (3,)).copy()
        self.rng = np.random.default_rng(seed)
        self.tool_from_sfe = np.eye(4)
        self.last = None
        self.index = -1

    def reset(self, *, at_rest: bool = False) -> None:
        self.last = None

    def measure(self) -> PointPose:
        index = max(self.index + 1, int(np.ceil(self.clock.now() * self.fps - 1e-9)))
        self.clock.sleep_until(index / self.fps)
        if hasattr(self.clock, "flush"):
            self.clock.flush()
        self.index = index
        T = np.eye(4)
        T[:3, 3] = self.arm.true_tip() + self.rng.normal(0.0, 1.0, 3) * self.noise
        self.last = PointPose(T, index / self.fps)
        return self.last
