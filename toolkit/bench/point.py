"""A point arm and its tracker: the lightest bench for the hardware cell.

The stand-in server moves a :class:`PointArm` by every increment it applies (optionally with a
gain error, as cables stretch), and :class:`PointTracker` sees it at a frame rate with noise.
There is no rendering, so hundreds of fuzzed plans and minute-long streams run in seconds;
``arm.path`` records every position the arm was commanded to, the judge of what reached it.
"""

from __future__ import annotations

import threading

import numpy as np

from ..robot.interface import ToolPose
from .rig import Rig
from .standin import BENCH_WORLD_FROM_BASE

__all__ = ["PointArm", "PointTracker", "PointBench", "fuzz_trial", "FUZZ_BOX"]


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
    arm : int
        Which of the RAVEN's arms it is (0 gold, 1 green): increments for the other are ignored.
    """

    def __init__(self, start=(0.0, 0.0, 8.0), *, gain=1.0, dt: float = 0.02, arm: int = 0):
        self.arm = int(arm)
        self.position = np.asarray(start, float).reshape(3).copy()
        self.gain = np.broadcast_to(np.asarray(gain, float), (3,)).copy()
        self.dt = float(dt)
        self.time = 0.0
        self.path = [self.position.copy()]  # every position an increment put it at
        self.applied = 0
        self.listeners = []
        self._lock = threading.Lock()

    def increment(self, arm: int, delta_mm) -> None:
        if arm != self.arm:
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


class PointTracker:
    """Sees a :class:`PointArm` at ``fps`` with Gaussian noise ``noise_mm`` (per axis).

    ``measure()`` waits for the next frame, as a webcam does, on ``clock`` (default the arm's
    simulated time, :class:`toolkit.robot.SimClock`; a :class:`toolkit.robot.RealClock`
    streams in real time). Time stamps are on that clock. ``fps=None`` returns the pose at
    once, stamped now: a tracker that runs in its own thread and is read for its latest pose.
    """

    def __init__(self, arm: PointArm, *, fps: float = 30.0, noise_mm=0.0, seed: int = 0, clock=None):
        from ..robot.clock import SimClock

        self.arm = arm
        self.clock = SimClock(arm) if clock is None else clock
        self.fps = None if fps is None else float(fps)
        self.noise = np.broadcast_to(np.asarray(noise_mm, float), (3,)).copy()
        self.rng = np.random.default_rng(seed)
        self.tool_from_sfe = np.eye(4)
        self.last = None
        self.index = -1

    def reset(self, *, at_rest: bool = False) -> None:
        self.last = None

    def measure(self) -> ToolPose:
        if self.fps is None:
            T = np.eye(4)
            T[:3, 3] = self.arm.true_tip() + self.rng.normal(0.0, 1.0, 3) * self.noise
            self.last = ToolPose(T, float(self.clock.now()))
            return self.last
        index = max(self.index + 1, int(np.ceil(self.clock.now() * self.fps - 1e-9)))
        self.clock.sleep_until(index / self.fps)
        if hasattr(self.clock, "flush"):
            self.clock.flush()
        self.index = index
        T = np.eye(4)
        T[:3, 3] = self.arm.true_tip() + self.rng.normal(0.0, 1.0, 3) * self.noise
        self.last = ToolPose(T, index / self.fps)
        return self.last


FUZZ_BOX = ((-20.0, -20.0, -10.0), (20.0, 20.0, 20.0))
FUZZ_BASE = BENCH_WORLD_FROM_BASE  # the fuzzed arm stands as the simulated bench's: the ITP mapping is no permutation


class PointBench(Rig):
    """A point arm behind a stand-in server (and, with ``proxy``, a fault proxy), its tracker,
    a gate over ``box`` and the hardware cell pointed at it all: the cell's lightest test bench.

    Parameters
    ----------
    log_path : path
        The cell's command log.
    proxy : dict, optional
        :class:`toolkit.bench.faults.UdpFaultProxy` options.
    hmac_key : bytes, optional
        For the cell; the server gets ``server_key`` ("same": the cell's; None: a stock server).
    zones : sequence of ForbiddenZone
        For the gate.
    noise_mm, gain, fps
        The tracker's noise and frame rate (None: read for its latest pose), the arm's gain.
    real_time : bool
        Stream on the wall clock (default: the arm's simulated time).
    tracker : callable, optional
        ``tracker(point_tracker, clock) -> tracker`` wraps the tracker (a
        :class:`~toolkit.bench.faults.FrozenTracker`, say).
    gate : dict, optional
        :class:`~toolkit.robot.SafetyGate` options (default 5 mm/s, 0.5 s feedback timeout).
    build : str
        The stand-in RAVEN's build ("default" or "orientation_v"): its ITP mapping.
    world_from_base : (4, 4) array_like or pair, optional
        Where the arm's base frame stands in the world (default: aligned with it). The ITP
        mapping applies either way.
    registration : ItpRegistration, optional
        The cell's registration. As on a fresh real cell, a bench built without one has none,
        and ``cell.arm()`` refuses until it has one (:func:`toolkit.robot.register_itp`, or
        :meth:`exact_registration` for a test that is not about registration).
    arm : int
        The arm the point arm is and the cell drives (0 gold, 1 green); ``driven_arm`` makes the
        cell drive another (a swapped arm).
    **cell
        :class:`~toolkit.robot.RavenItpRobot` options.
    """

    def __init__(self, log_path, *, proxy=None, hmac_key=None, server_key="same", zones=(), noise_mm=0.0,
                 gain=1.0, fps=30.0, real_time=False, start=(0.0, 0.0, 8.0), box=FUZZ_BOX, tracker=None,
                 gate=None, build: str = "default", world_from_base=None, registration=None, arm: int = 0,
                 driven_arm: int | None = None, **cell):
        from ..robot import RavenItpRobot, RealClock, SafetyGate, SimClock

        self.build, self.world_from_base = build, world_from_base
        self.arm = PointArm(start, gain=gain, arm=arm)
        self.clock = RealClock() if real_time else SimClock(self.arm)
        self.point_tracker = PointTracker(self.arm, clock=self.clock, noise_mm=noise_mm, fps=fps)
        self.tracker = self.point_tracker if tracker is None else tracker(self.point_tracker, self.clock)
        key = hmac_key if server_key == "same" else server_key
        address = self._start_link(self.arm, proxy=proxy, hmac_key=key, build=build, world_from_base=world_from_base)
        self.box = box
        self.gate = SafetyGate(box, forbidden_zones=zones, **{"max_speed_mm_s": 5.0, "feedback_timeout_s": 0.5,
                                                              **(gate or {})})
        self.cell = RavenItpRobot(address, self.tracker, gate=self.gate, log_path=log_path, clock=self.clock,
                                  hmac_key=hmac_key, registration=registration, build=build,
                                  arm=arm if driven_arm is None else driven_arm, **cell)

    def exact_registration(self, arm: int | None = None):
        """The registration of this bench's own placement and build (what :func:`register_itp`
        should find): for tests that are not about registration."""
        from ..robot import ItpRegistration

        base = self.server.world_from_base[self.arm.arm if arm is None else arm]
        return ItpRegistration.of_base(base, arm=self.cell.arm_index if arm is None else arm, build=self.build)

    def records(self, event=None) -> list:
        """The cell's command log (records of ``event`` only, when given)."""
        from ..robot.commandlog import read_log

        return [r for r in read_log(self.cell.log.path) if event is None or r["event"] == event]

    def settle_network(self) -> None:
        """Let what is in flight arrive (held-back and delayed datagrams included)."""
        import time

        if self.proxy is not None:
            self.proxy.flush_held()
            if hasattr(self.clock, "flush"):  # simulated time stands still unless something waits
                self.clock.sleep(self.proxy.delay_s + self.proxy.jitter_s + 0.05)
                self.clock.flush()
            self.proxy.wait_idle()
        time.sleep(0.02)



def fuzz_trial(seed: int, log_dir, *, start=(0.0, 0.0, 8.0)) -> dict:
    """One fuzzed plan (:func:`toolkit.bench.fuzz.fuzzed_plan`) sent through an armed cell to a
    point arm, over a proxy with a random fault mix (:func:`toolkit.bench.fuzz.fault_mix`).

    Returns the :func:`toolkit.bench.fuzz.judge` verdict on the server's receive log, with
    ``kind``, ``outcome`` (how ``send_plan`` ended) and the fault mix. The arm is exact (gain 1,
    no tracker noise), so the positions the judge integrates from the server's log are the
    arm's own path.
    """
    from pathlib import Path

    from ..cell import NotApproved, send_plan
    from ..robot import MotionRefused
    from .fuzz import fault_mix, fuzzed_plan, judge
    from ..zones import ForbiddenZone

    case = fuzzed_plan(seed, FUZZ_BOX)
    zone = ForbiddenZone.from_disc((0.0, 6.0), 1.5, label="vessel")
    faults = fault_mix(seed)
    bench = PointBench(Path(log_dir) / f"fuzz_{seed}.jsonl", proxy=faults, zones=[zone], start=start, max_move_s=30.0,
                       world_from_base=FUZZ_BASE)
    try:
        bench.cell.arm(bench.exact_registration())
        try:
            outcome = send_plan(bench.cell, case.plan, case.approval, tracker=bench.tracker, lift_mm=0.0,
                                retract_mm=1.0).why
        except NotApproved:
            outcome = "not approved"
        except (ValueError, MotionRefused) as exc:
            outcome = f"refused before motion: {exc}"
        bench.cell.disarm()
        bench.settle_network()
        records = bench.records()
    finally:
        bench.close()
    verdict = judge(bench.server.receive_log, records, start, FUZZ_BOX, [zone])
    return {"seed": seed, "kind": case.kind, "outcome": outcome, **verdict,
            **{f"fault_{k}": v for k, v in faults.items() if k != "seed"}}
