"""The hardware cell on the simulated bench: a stand-in RAVEN II, and the cell pointed at it.

:class:`StandIn` starts, around a simulated ``World`` (``toolkit.sim.World``), what a lab
has around a real robot: an :class:`~toolkit.robot.ItpServer` on loopback moving the
simulated arm by what it receives (exactly as RAVEN's network layer would), optionally a
:class:`~toolkit.robot.faults.UdpFaultProxy` on the link, the calibrated webcam tracker, and
a :class:`~toolkit.robot.RavenItpRobot` with its :class:`~toolkit.robot.SafetyGate`. All of
them count the simulator's seconds (:class:`~toolkit.robot.SimClock`), so the cell's 5 s
disengagement, its feedback timeout and the tracker's frame times agree.

Examples
--------
>>> from toolkit.sim import World                            # doctest: +SKIP
>>> with World() as world, StandIn(world, log_path="cell.jsonl") as bench:  # doctest: +SKIP
...     bench.cell.arm()
...     bench.cell.move_to((0.0, 0.0, 6.0))
"""

from __future__ import annotations

from .cell import RavenItpRobot, cavity_workspace
from .clock import SimClock
from .faults import UdpFaultProxy
from .gate import SafetyGate
from .server import ItpServer

__all__ = ["StandIn"]


class StandIn:
    """A stand-in RAVEN II for ``world`` and the hardware cell pointed at it.

    Parameters
    ----------
    world : toolkit.sim.World
    log_path : path
        The cell's command log.
    hmac_key : bytes or str, optional
        Authenticated datagrams, on both ends.
    proxy : dict, optional
        :class:`UdpFaultProxy` options (``loss``, ``delay_s``, ``jitter_s``, ``duplicate``,
        ``reorder``, ``seed``): the link is damaged so.
    forbidden_zones : sequence of ForbiddenZone
        For the gate.
    gate : dict, optional
        More :class:`SafetyGate` options (``max_speed_mm_s``, ``feedback_timeout_s``, ...).
    tracker : object, optional
        Default ``world.stereo_tracker()``.
    **cell
        More :class:`RavenItpRobot` options (``rate_hz``, ``tol_mm``, ...).

    Attributes
    ----------
    server, proxy, cell, gate, tracker, clock
    """

    def __init__(self, world, *, log_path, hmac_key=None, proxy: dict | None = None, forbidden_zones=(),
                 gate: dict | None = None, tracker=None, port: int = 0, **cell):
        self.world = world
        self.clock = SimClock(world.robot)
        self.server = ItpServer(world.robot, port=port, clock=self.clock.now, hmac_key=hmac_key).start()
        self.proxy = None
        address = self.server.address
        if proxy is not None:
            self.proxy = UdpFaultProxy(self.server.address, clock=self.clock, **proxy).start()
            address = self.proxy.address
        self.tracker = world.stereo_tracker() if tracker is None else tracker
        self.gate = SafetyGate(cavity_workspace(world.phantom), forbidden_zones=forbidden_zones, **(gate or {}))
        self.cell = RavenItpRobot(address, self.tracker, gate=self.gate, log_path=log_path, hmac_key=hmac_key,
                                  clock=self.clock, **cell)

    def close(self) -> None:
        self.cell.close()
        if self.proxy is not None:
            self.proxy.stop()
        self.server.stop()

    def __enter__(self) -> "StandIn":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
