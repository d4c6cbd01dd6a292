"""The hardware cell on the simulated bench: a stand-in RAVEN II, and the cell pointed at it.

:class:`StandIn` starts, around a simulated ``World`` (``toolkit.sim.World``), what a lab
has around a real robot: an :class:`~toolkit.bench.ItpServer` on loopback moving the
simulated arm by what it receives (exactly as RAVEN's network layer would), optionally a
:class:`~toolkit.bench.faults.UdpFaultProxy` on the link, the calibrated webcam tracker, and
a :class:`~toolkit.robot.RavenItpRobot` with its :class:`~toolkit.robot.SafetyGate`. All of
them count the simulator's seconds (:class:`~toolkit.robot.SimClock`), so the cell's 5 s
disengagement, its feedback timeout and the tracker's frame times agree.

The stand-in applies upstream's ITP mapping (:mod:`toolkit.robot.mapping`) for its ``build``,
and its arm's base frame stands at ``world_from_base``, by default :data:`BENCH_WORLD_FROM_BASE`
(turned and tilted, as a lab's arm is), so every path through the cell exercises the mapping.
As on a fresh real cell, the cell has no registration until :meth:`StandIn.register` measures
one (or one is given), and it cannot be armed before.

Examples
--------
>>> from toolkit.sim import World                            # doctest: +SKIP
>>> with World() as world, StandIn(world, log_path="cell.jsonl") as bench:  # doctest: +SKIP
...     bench.register()                                     # probes through the gate, then disarmed
...     bench.cell.arm()
...     bench.cell.move_to((0.0, 0.0, 6.0))
"""

from __future__ import annotations

import numpy as np

from ..geometry import rigid_transform, rotation_about
from ..robot.bringup import register_itp
from ..robot.clock import SimClock
from ..robot.gate import SafetyGate
from ..robot.itp_robot import RavenItpRobot, cavity_workspace
from .rig import Rig

__all__ = ["StandIn", "BENCH_WORLD_FROM_BASE", "BENCH_MAX_SPEED_MM_S"]

#: The simulated bench's gate speed [mm/s]: the free-space moves (to a look position, above a
#: segment, back after it) go at it. The arm driven directly moves in joint space at up to
#: 0.6 rad/s and 20 mm/s of insertion, so the cell's gate allows the same 20 mm/s at the tip,
#: to compare like with like; the tool-down moves go at the executor's 2 mm/s either way.
#: ``SafetyGate``'s own default, for a real RAVEN, is 5 mm/s.
BENCH_MAX_SPEED_MM_S = 20.0

#: The simulated benches' arm base: turned 30 degrees about the world's vertical and tilted 20
#: degrees about its own x axis, a placement a lab's arm might have. Through upstream's gold
#: mapping an ITP x increment then moves the tool along (0.47, -0.81, -0.34) in the world.
BENCH_WORLD_FROM_BASE = rigid_transform(rotation_about([0.0, 0.0, 1.0], np.radians(30.0))
                                        @ rotation_about([1.0, 0.0, 0.0], np.radians(20.0)), [0.0, 0.0, 0.0])


class StandIn(Rig):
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
        More :class:`SafetyGate` options (``max_speed_mm_s``, default :data:`BENCH_MAX_SPEED_MM_S`;
        ``feedback_timeout_s``, ...).
    tracker : object, optional
        Default ``world.stereo_tracker()``.
    build : str
        The stand-in RAVEN's build ("default" or "orientation_v").
    world_from_base : (4, 4) array_like, optional
        Its arm's base frame in the world (default :data:`BENCH_WORLD_FROM_BASE`).
    registration : ItpRegistration, optional
        Give the cell one (loaded from a file, say); default none until :meth:`register`.
    **cell
        More :class:`RavenItpRobot` options (``rate_hz``, ``tol_mm``, ...).

    Attributes
    ----------
    server, proxy, cell, gate, tracker, clock
    """

    def __init__(self, world, *, log_path, hmac_key=None, proxy: dict | None = None, forbidden_zones=(),
                 gate: dict | None = None, tracker=None, port: int = 0, build: str = "default",
                 world_from_base=BENCH_WORLD_FROM_BASE, registration=None, **cell):
        self.world = world
        self.clock = SimClock(world.robot)
        address = self._start_link(world.robot, proxy=proxy, port=port, hmac_key=hmac_key, build=build,
                                   world_from_base=world_from_base)
        self.tracker = world.stereo_tracker() if tracker is None else tracker
        self.gate = SafetyGate(cavity_workspace(world.phantom), forbidden_zones=forbidden_zones,
                               **{"max_speed_mm_s": BENCH_MAX_SPEED_MM_S, **(gate or {})})
        self.cell = RavenItpRobot(address, self.tracker, gate=self.gate, log_path=log_path, hmac_key=hmac_key,
                                  clock=self.clock, build=build, registration=registration, **cell)

    def register(self, **options):
        """:func:`toolkit.robot.register_itp` on this bench's cell and tracker (the cell is left
        disarmed); returns the :class:`~toolkit.robot.ItpRegistration`."""
        return register_itp(self.cell, self.tracker, **options)
