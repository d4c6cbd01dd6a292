"""The test rigs of the hardware cell: what a lab has around a real RAVEN II, stood in.

The cell (:mod:`toolkit.cell`) and its driver (:class:`toolkit.robot.RavenItpRobot`) are the
product; what they are proven against lives here, beside the simulator, and nothing in the
product imports it:

- :class:`ItpServer` (:mod:`toolkit.bench.server`) listens on loopback the way a RAVEN II does,
  written from upstream's ``network_layer.cpp`` and ITP mapping, not from the client's code;
- :class:`StandIn` (:mod:`toolkit.bench.standin`) puts a server, the simulated arm of a
  ``toolkit.sim.World``, its webcams and the cell pointed at them together, and
  :class:`PointBench` (:mod:`toolkit.bench.point`) does the same around a point arm, with no
  rendering, for fuzzing and long streams;
- :mod:`toolkit.bench.faults` damages the link (:class:`UdpFaultProxy`), forges and replays
  datagrams, silences the robot and freezes the tracker;
- :mod:`toolkit.bench.fuzz` draws hostile plans and judges, from the server's own log, what
  reached the arm.

The simulated arm's base stands at :data:`BENCH_WORLD_FROM_BASE`, turned and tilted as a lab's.
"""

from .faults import FrozenTracker, Spoofer, UdpFaultProxy, replay, silence
from .point import FUZZ_BOX, PointArm, PointBench, PointTracker, fuzz_trial
from .server import ItpServer, ServerStats
from .standin import BENCH_MAX_SPEED_MM_S, BENCH_WORLD_FROM_BASE, StandIn

__all__ = ["BENCH_MAX_SPEED_MM_S", "BENCH_WORLD_FROM_BASE", "FUZZ_BOX", "FrozenTracker", "ItpServer", "PointArm",
           "PointBench", "PointTracker", "ServerStats", "Spoofer", "StandIn", "UdpFaultProxy", "fuzz_trial", "replay",
           "silence"]
