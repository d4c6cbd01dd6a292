"""The hardware cell's time: the wall clock on a real robot, the simulator's clock on the bench.

The cell, the fault proxy and the stand-in server ask a clock for ``now()`` and wait with
``sleep_until(t)``. :class:`RealClock` is ``time.monotonic``; :class:`SimClock` is the time of a
simulated robot (``toolkit.sim.SimRaven``): waiting advances it (``robot.wait``, which runs the
simulator's listeners: ablation, contact checks), so a plan that takes the robot two minutes
runs in seconds, and the stereo tracker's frame times, the gate's feedback ages and the
server's 5 s disengagement all count the same seconds.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol, runtime_checkable

__all__ = ["Clock", "RealClock", "SimClock"]


@runtime_checkable
class Clock(Protocol):
    """What the cell, the fault proxy and the stand-in server wait on: ``now()`` [s] and
    ``sleep_until(t)``. A robot's own clock is its ``time`` (:attr:`toolkit.robot.Robot.time`);
    a clock for its links counts the same seconds."""

    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


class RealClock:
    """``time.monotonic``; ``sleep_until`` sleeps to a deadline (no drift over a stream)."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        d = t - time.monotonic()
        if d > 0:
            time.sleep(d)

    def sleep(self, seconds: float) -> None:
        self.sleep_until(self.now() + seconds)

    def __repr__(self) -> str:
        return "RealClock()"


class SimClock:
    """A simulated robot's time (``robot.time``, advanced by ``robot.wait(seconds)``).

    Waits shorter than the robot's time step are pooled, so streaming at 1 kHz does not run
    the simulator's listeners a thousand times a second. Each wait also yields the processor
    for ``yield_s`` of real time, so the server and proxy threads handle what was sent.

    Simulated time runs faster than the threads around it, so the links attach themselves
    (:meth:`attach`) and are drained, in attachment order, every time the clock moves: a link that
    delays datagrams (:class:`toolkit.bench.faults.UdpFaultProxy`) sends on what is due by then,
    and the stand-in server (:class:`toolkit.bench.ItpServer`, attached last) takes in what has
    arrived. So they are whenever the robot's own time steps (its ``listeners``): a camera that
    waits for its next frame moves the same time, and a datagram delayed to a moment in it lands
    then, not when the cell next sends. :meth:`flush` (called before each tracker frame) also gives
    them ``settle_real_s`` of real time and drains them again. A datagram due before a frame therefore lands before it, as
    on a real link, however busy the processor is.
    """

    def __init__(self, robot, *, yield_s: float = 0.0, settle_real_s: float = 0.002):
        if not callable(getattr(robot, "wait", None)) or not hasattr(robot, "time"):
            raise TypeError(f"robot must have time and wait(seconds) (a SimRaven), got {type(robot).__name__}")
        self.robot = robot
        self.yield_s = float(yield_s)
        self.settle_real_s = float(settle_real_s)
        self._pending = 0.0
        self._lock = threading.Lock()
        self._links: list = []
        listeners = getattr(robot, "listeners", None)
        if isinstance(listeners, list):  # time moved by anyone (a camera waiting for its frame): the links run
            listeners.append(self._on_step)

    def close(self) -> None:
        """Stop listening to the robot's time steps (the bench around it is gone; the robot lives on)."""
        listeners = getattr(self.robot, "listeners", None)
        if isinstance(listeners, list) and self._on_step in listeners:
            listeners.remove(self._on_step)
        self._links.clear()

    def _on_step(self, robot) -> None:
        if self._links:
            self._drain()

    def attach(self, link) -> None:
        """``link.drain()`` is called whenever the clock moves (a delaying link's due datagrams)."""
        if not callable(getattr(link, "drain", None)):
            raise TypeError(f"link must have drain(), got {type(link).__name__}")
        self._links.append(link)

    def detach(self, link) -> None:
        if link in self._links:
            self._links.remove(link)

    def _drain(self) -> None:
        for link in list(self._links):
            link.drain()

    def now(self) -> float:
        return float(self.robot.time) + self._pending

    def sleep_until(self, t: float) -> None:
        with self._lock:
            d = t - self.now()
            if d > 0:
                self._pending += d
            step = float(getattr(self.robot, "dt", 0.0))
            if self._pending >= step:
                pending, self._pending = self._pending, 0.0
                self.robot.wait(pending)
        self._drain()
        time.sleep(self.yield_s)

    def sleep(self, seconds: float) -> None:
        self.sleep_until(self.now() + seconds)

    def flush(self) -> None:
        """Let the robot catch up with the pooled waits."""
        with self._lock:
            pending, self._pending = self._pending, 0.0
            if pending > 0:
                self.robot.wait(pending)
        self._drain()
        if self._links:
            time.sleep(self.settle_real_s)
            self._drain()

    def __repr__(self) -> str:
        return f"SimClock(t={self.now():.3f} s)"
