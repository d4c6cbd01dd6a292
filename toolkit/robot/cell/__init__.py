"""The hardware cell: surgeon-approved plans to a RAVEN II over ITP, behind the safety gate.

:class:`RavenItpRobot` is a :class:`toolkit.robot.Robot` that drives one arm of a RAVEN II
over its network command path (:mod:`toolkit.robot.itp`). The RAVEN sends nothing back
unless it was built with ``NET_SEND``, and every lost packet costs two packets of motion
(see :mod:`toolkit.robot.server`), so the cell never counts its own increments to know where
the tool is: **its believed pose is the stereo tracker's**. A move is a loop:

1. take a fresh tracker frame (its time stamp tells the gate how old the feedback is);
2. within ``approach_mm`` of the target, the tracker settles over ``settle_frames`` frames
   at rest (a frame taken in motion is off by a few tenths: about the tolerance); if the
   settled tip is within ``tol_mm``, the move is done;
3. else stream increments along the straight line towards the target, at ``rate_hz``, each
   at most the gate's speed times the packet period, for at most half the feedback timeout;
   then back to 1. Lost packets only mean more rounds.

Every increment passes ``gate.check(current, next, now)`` before it is encoded; a refusal
stops the motion (:class:`MotionRefused`, logged with the gate's reason). So does a tracker
that loses the markers, freezes (no fresh frame within the feedback timeout) or sees no
progress for ``stall_s`` while packets go out (a robot that does not respond).

The cell starts in **dry run**: packets are encoded, checked and logged, and nothing is sent;
the tool's motion is then that of a perfect robot (:meth:`RavenItpRobot.virtual_tracker`), so
a dry run goes through a whole plan. :meth:`~RavenItpRobot.arm` opens the socket;
:meth:`~RavenItpRobot.disarm` and :meth:`~RavenItpRobot.estop` stop at once (within one
packet period) and release the pedal (``surgeon_mode`` 0).

:func:`send_plan` is the cell's one call: it executes a plan only with a matching
:class:`toolkit.robot.Approval`, with move-check-correct (:func:`toolkit.control.execute_plan`).
"""

from __future__ import annotations

import math
import os
import socket
import threading

import numpy as np

from ..._validate import as_positive_float
from ..approval import Approval
from ..clock import RealClock
from ..commandlog import CommandLog
from ..gate import SafetyGate, Verdict
from ..interface import MotionRefused, Robot, ToolPose
from ..itp import E_STOP, INIT, PEDAL_DN, PEDAL_UP, NONCE_SIZE, datagram_digest, encode, packet_from_increment, sign

__all__ = ["NotApproved", "RavenItpRobot", "send_plan", "cavity_workspace", "cell_executor"]

RUNLEVEL_NAMES = {E_STOP: "E_STOP", INIT: "INIT", PEDAL_UP: "PEDAL_UP", PEDAL_DN: "PEDAL_DN"}


class NotApproved(PermissionError):
    """The plan has no approval that matches it (it was changed after approval, or never approved)."""


def cavity_workspace(phantom, *, margin_mm: float = 3.0, above_mm: float = 20.0):
    """The gate's box for a cavity: its rim radius and depth plus ``margin_mm``, up to
    ``above_mm`` over the rim (room for the scan and the look positions)."""
    r = float(phantom.rim_radius_mm) + margin_mm
    return ((-r, -r, -float(phantom.depth_mm) - margin_mm), (r, r, float(above_mm)))


class _VirtualTracker:
    """What a dry run tracks: the cell's command point (``measure``, ``reset``, ``last``)."""

    def __init__(self, cell: "RavenItpRobot"):
        self.cell = cell
        self.tool_from_sfe = getattr(cell.tracker, "tool_from_sfe", np.eye(4))
        self.last = None

    def reset(self, *, at_rest: bool = False) -> None:
        self.last = None

    def measure(self):
        self.last = self.cell._virtual_pose()
        return self.last


class RavenItpRobot(Robot):
    """One RAVEN II arm driven over ITP, closed on the stereo tracker (see the module notes).

    Parameters
    ----------
    address : (host, port)
        The RAVEN's network command port (36000 on the robot).
    tracker : StereoTracker or object
        With ``measure() -> pose or None`` (a pose has ``world_from_tool`` and ``timestamp``,
        on the cell's clock) and ``reset(at_rest=...)``.
    arm : int
        0 the gold arm, 1 the green arm.
    rate_hz : float
        Packets per second while moving.
    gate : SafetyGate
        Every increment passes it first.
    log_path : path
        The append-only command log (:mod:`toolkit.robot.commandlog`).
    hmac_key : bytes or str, optional
        Authenticated datagrams (:func:`toolkit.robot.itp.sign`): only for a RAVEN built to
        check them; a stock RAVEN rejects them as the wrong size.
    clock : RealClock or SimClock, optional
        Default the wall clock; :class:`toolkit.robot.clock.SimClock` on the simulated bench.
    tol_mm : float
        A move ends when the tracked tip is this near the target.
    approach_mm : float
        Within this distance, the tracker settles at rest before judging; after ``near_tries``
        corrections there the move ends, and the caller's check (move-check-correct) judges.
    settle_frames : int
        Frames averaged when settling.
    stall_s : float
        No progress for this long while sending ends the move ("robot not responding").
    max_move_s : float
        The longest a single move may take.
    max_misses : int
        Frames in a row without the markers that end a move.
    link_latency_s : float
        The longest a datagram may take to reach the robot. Before each tracker frame the cell
        waits this long after its last packet, so the frame sees every increment that will
        ever land; and each burst starts with a **fence**, a zero increment that skips one
        sequence number, so a packet still later than that is ignored by the robot's own rule
        (older than the last taken). Without the wait, a delayed increment could land after the
        frame the next burst is planned from, and carry the tip past a gate boundary.
    """

    def __init__(self, address, tracker, *, arm: int = 0, rate_hz: float = 100.0, gate, log_path,
                 hmac_key=None, clock=None, tol_mm: float = 0.15, approach_mm: float = 1.0, settle_frames: int = 6,
                 stall_s: float = 2.0, max_move_s: float = 120.0, max_misses: int = 3, near_tries: int = 3,
                 link_latency_s: float = 0.05):
        try:
            host, port = address
            address = (str(host), int(port))
        except (TypeError, ValueError):
            raise TypeError(f"address must be (host, port), got {address!r}") from None
        if not 0 < address[1] < 65536:
            raise ValueError(f"address port must be in 1..65535, got {address[1]}")
        for name in ("measure", "reset"):
            if not callable(getattr(tracker, name, None)):
                raise TypeError(f"tracker must have a callable {name}(), got {type(tracker).__name__}")
        if arm not in (0, 1) or isinstance(arm, bool):
            raise ValueError(f"arm must be 0 (gold) or 1 (green), got {arm!r}")
        if not isinstance(gate, SafetyGate):
            raise TypeError(f"gate must be a SafetyGate, got {type(gate).__name__}")
        self.rate_hz = as_positive_float(rate_hz, "rate_hz")
        if self.rate_hz > 5000:
            raise ValueError(f"rate_hz must be at most 5000 (RAVEN's loop runs at 1 kHz), got {rate_hz!r}")
        self.address, self.tracker, self.arm_index, self.gate = address, tracker, arm, gate
        self.hmac_key = hmac_key
        if hmac_key is not None:
            sign(bytes(124), hmac_key, bytes(NONCE_SIZE))  # ValueError for a key too short
        self.clock = RealClock() if clock is None else clock
        self.tol_mm = as_positive_float(tol_mm, "tol_mm")
        self.approach_mm = as_positive_float(approach_mm, "approach_mm")
        self.settle_frames = int(settle_frames)
        self.stall_s = as_positive_float(stall_s, "stall_s")
        self.max_move_s = as_positive_float(max_move_s, "max_move_s")
        self.max_misses = int(max_misses)
        self.near_tries = int(near_tries)
        self.link_latency_s = float(link_latency_s)
        if not 0.0 <= self.link_latency_s < 0.5 * gate.feedback_timeout_s:
            raise ValueError(f"link_latency_s must be in [0, feedback_timeout_s / 2), got {link_latency_s!r}")
        self._last_send_t = -math.inf
        self.log = CommandLog(log_path)
        self.sequence = 0
        self.counts = {"sent": 0, "dry_run": 0, "refused": 0, "clamped": 0, "faults": 0}
        self.last_reason = ""
        self.target: np.ndarray | None = None
        self._armed = False
        self._ever_armed = False
        self._estopped = False
        self._moving = False
        self._sock: socket.socket | None = None
        self._nonce = None
        self._stop = threading.Event()
        self._send_lock = threading.Lock()
        self._pose = None  # last tracked pose
        self._last_stamp = -math.inf
        self._cmd: np.ndarray | None = None  # the command point: where the increments sent so far aim
        self._virtual_t = None
        self._virtual_R = np.eye(4)
        self.log.write(self._now(), "configure", address=f"{address[0]}:{address[1]}", arm=arm, rate_hz=self.rate_hz,
                       authenticated=hmac_key is not None, dry_run=True,
                       gate={"lo": gate.lo, "hi": gate.hi, "max_step_mm": gate.max_step_mm,
                             "max_speed_mm_s": gate.max_speed_mm_s, "reject_jump_mm": gate.reject_jump_mm,
                             "feedback_timeout_s": gate.feedback_timeout_s, "zones": len(gate.zones)})

    # ---------------------------------------------------------------- state

    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def dry_run(self) -> bool:
        return not self._armed

    @property
    def runlevel(self) -> int:
        """What the cell commands: E_STOP after :meth:`estop`, INIT in a dry run, PEDAL_DN while
        streaming (``surgeon_mode`` 1), PEDAL_UP otherwise. (Without ``NET_SEND`` the robot's
        own runlevel is not heard.)"""
        if self._estopped:
            return E_STOP
        if not self._armed:
            return INIT
        return PEDAL_DN if self._moving else PEDAL_UP

    @property
    def time(self) -> float:
        return self._now()

    def status(self) -> dict:
        """For a status panel: runlevel, sequence, packets sent / refused, tracked error."""
        tip = None if self._pose is None else self._pose.world_from_tool[:3, 3]
        error = float("nan") if tip is None or self.target is None else float(np.linalg.norm(self.target - tip))
        return {"runlevel": RUNLEVEL_NAMES[self.runlevel], "armed": self._armed, "sequence": self.sequence,
                **self.counts, "tracked_error_mm": error, "last_reason": self.last_reason,
                "tracked_tip": None if tip is None else [round(float(x), 3) for x in tip]}

    def _now(self) -> float:
        if not self._armed and self._virtual_t is not None:
            return self._virtual_t
        return float(self.clock.now())

    def _sleep_until(self, t: float) -> None:
        if not self._armed:
            self._virtual_t = max(self._virtual_t if self._virtual_t is not None else t, t)
            return
        self.clock.sleep_until(t)

    # ---------------------------------------------------------------- arming

    def arm(self) -> None:
        """Go live: open the socket; from now on packets are sent. Clears an E-stop."""
        if self._estopped:
            self.log.write(self._now(), "estop cleared", by="arm()")
            self._estopped = False
        if self._armed:
            return
        self._virtual_t = None
        if not self._ever_armed:  # a dry run's numbers were never sent: the robot's first packet is 1
            self.sequence = 0
            self._ever_armed = True
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._nonce = os.urandom(NONCE_SIZE) if self.hmac_key is not None else None
        self._armed = True
        self._pose, self._cmd = None, None
        self.log.write(self._now(), "arm", session=None if self._nonce is None else self._nonce.hex()[:8])

    def _release(self, event: str, why: str) -> None:
        self._stop.set()
        with self._send_lock:
            if self._armed:  # pedal up: surgeon_mode 0, no motion
                self.sequence += 1
                data = self._datagram(packet_from_increment(self.sequence, (0.0, 0.0, 0.0), arm=self.arm_index,
                                                            surgeon_mode=0))
                try:
                    self._sock.sendto(data, self.address)
                    self.counts["sent"] += 1
                    self.log.write(self._now(), "sent", seq=self.sequence, digest=datagram_digest(data),
                                   delta_um=[0, 0, 0], surgeon_mode=0)
                except OSError as exc:
                    self._fault(f"pedal-up packet not sent: {exc}")
                self._sock.close()
                self._sock = None
                self._armed = False
                self._cmd = None
            self._moving = False
            self.log.write(self._now(), event, reason=why)
            self.last_reason = why

    def disarm(self, reason: str = "disarmed") -> None:
        """Stop now, release the pedal and go back to dry run."""
        self._virtual_t = None
        self._release("disarm", reason)

    def estop(self, reason: str = "E-stop") -> None:
        """Stop now (within one packet period), release the pedal, refuse motion until :meth:`arm`."""
        self._estopped = True
        self._release("estop", reason)

    def close(self) -> None:
        if self._armed:
            self.disarm("closed")
        self.log.close()

    def __enter__(self) -> "RavenItpRobot":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---------------------------------------------------------------- tracking

    def virtual_tracker(self) -> _VirtualTracker:
        """A tracker of the dry run's perfect robot (the command point)."""
        return _VirtualTracker(self)

    def _virtual_pose(self) -> ToolPose:
        if self._cmd is None:
            self._start_virtual()
        T = self._virtual_R.copy()
        T[:3, 3] = self._cmd
        return ToolPose(T, self._now(), getattr(self.tracker, "tool_from_sfe", np.eye(4)))

    def _start_virtual(self) -> None:
        """The dry run starts where the tracker sees the tool now (or at the last tracked pose)."""
        if self._virtual_t is None:
            self._virtual_t = float(self.clock.now())
        pose = self._pose or self._measure_real()
        if pose is None:
            raise MotionRefused(self._fault("dry run: the tracker does not see the markers"))
        self._virtual_R = np.array(pose.world_from_tool, float)
        self._cmd = np.array(pose.world_from_tool, float)[:3, 3].copy()

    def _measure_real(self):
        flush = getattr(self.clock, "flush", None)
        if flush is not None:
            flush()
        return self.tracker.measure()

    def _observe(self, *, settle: bool = False) -> np.ndarray:
        """A fresh tracked tip (the gate is told its time); MotionRefused when there is none."""
        if not self._armed:
            if self._cmd is None:
                self._start_virtual()
            self.gate.note_feedback(self._now())
            self._pose = self._virtual_pose()
            return self._cmd.copy()
        fresh_after = self._last_send_t + self.link_latency_s  # every increment not lost has landed by then
        if self._now() < fresh_after:
            self._sleep_until(fresh_after)
        if settle:
            self.tracker.reset(at_rest=True)
        misses, got, pose = 0, 0, None
        deadline = self._now() + self.gate.feedback_timeout_s
        while got < (self.settle_frames if settle else 1):
            p = self._measure_real()
            if p is None:
                misses += 1
                if misses >= self.max_misses:
                    raise MotionRefused(self._fault("the tracker lost the markers"))
                continue
            stamp = float(p.timestamp)
            if stamp <= self._last_stamp or stamp < fresh_after:  # the same frame again (frozen), or too old
                if self._now() > deadline:
                    raise MotionRefused(self._fault(
                        f"tracker frozen: no fresh frame for {self.gate.feedback_timeout_s:.2f} s"))
                self.clock.sleep(min(0.01, self.gate.feedback_timeout_s / 10))
                continue
            misses, got, pose = 0, got + 1, p
            self._last_stamp = stamp
        self.gate.note_feedback(self._last_stamp)
        self._pose = pose
        return np.array(pose.world_from_tool, float)[:3, 3].copy()

    def tip_pose(self) -> np.ndarray:
        """The tracked ``world_from_tool`` pose (tracked now if not yet)."""
        if self._pose is None:
            self._observe()
        return np.array(self._pose.world_from_tool, float)

    # ---------------------------------------------------------------- sending

    def _fault(self, what: str) -> str:
        self.counts["faults"] += 1
        self.last_reason = what
        self.log.write(self._now(), "fault", what=what)
        return what

    def _datagram(self, packet) -> bytes:
        data = encode(packet)
        return data if self.hmac_key is None else sign(data, self.hmac_key, self._nonce)

    def _send_toward(self, nxt, *, fence: bool = False) -> bool:
        """Gate, encode, log and (armed) send one increment from the command point towards
        ``nxt``. False after a stop; MotionRefused when the gate refuses. A ``fence`` is a zero
        increment one sequence number ahead (see ``link_latency_s``)."""
        with self._send_lock:
            if self._stop.is_set():
                return False
            if self._estopped:
                raise MotionRefused("E-stop: motion refused until arm()")
            now = self._now()
            v = self.gate.check(self._cmd, nxt, now)
            if not v.ok:
                self.counts["refused"] += 1
                self.last_reason = v.reason
                self.log.write(now, "refused", reason=v.reason, **{"from": self._cmd, "to": nxt})
                self._moving = False
                raise MotionRefused(f"safety gate: {v.reason}")
            step_um = np.rint((v.target - self._cmd) * 1000.0).astype(int)
            if fence:
                step_um[:] = 0
                v = Verdict(True, self._cmd.copy(), "", False, now)
                self.sequence += 1  # the number skipped: anything older that lands late is ignored
            self.sequence += 1
            packet = packet_from_increment(self.sequence, step_um / 1000.0, arm=self.arm_index, surgeon_mode=1)
            data = self._datagram(packet)
            event = "sent" if self._armed else "dry-run"
            if self._armed:
                try:
                    self._sock.sendto(data, self.address)
                except OSError as exc:
                    raise MotionRefused(self._fault(f"send failed: {exc}")) from None
                self.counts["sent"] += 1
                self._last_send_t = now
            else:
                self.counts["dry_run"] += 1
            if v.clamped:
                self.counts["clamped"] += 1
            self.log.write(now, event, seq=self.sequence, digest=datagram_digest(data), delta_um=step_um,
                           to=v.target, **({"clamped": v.reason} if v.clamped else {}), **({"fence": True} if fence else {}))
            self._cmd = np.asarray(v.target, float)
            self._moving = True
            return True

    # ---------------------------------------------------------------- motion

    def _move(self, target, speed_mm_s: float) -> None:
        if self._estopped:
            raise MotionRefused("E-stop: motion refused until arm()")
        self._stop.clear()
        try:
            p = np.asarray(target, float).reshape(-1)
        except (TypeError, ValueError):
            p = np.full(3, np.nan)
        self.target = p
        speed = min(float(speed_mm_s), self.gate.max_speed_mm_s)
        period = 1.0 / self.rate_hz
        burst_s = 0.5 * self.gate.feedback_timeout_s
        t0 = self._now()
        best, best_t, near, first = math.inf, t0, 0, True
        try:
            while not self._stop.is_set():
                tip = self._observe()
                err = p - tip if p.shape == tip.shape else np.full(3, np.nan)
                e = float(np.linalg.norm(err))
                if e <= self.tol_mm and not self._armed:
                    return
                now = self._now()
                if first:  # the move's target itself must pass the gate's rules, before any motion
                    first = False
                    v = self.gate.check_target(tip, p, now)
                    if not v.ok:
                        self.counts["refused"] += 1
                        self.last_reason = v.reason
                        self.log.write(now, "refused", reason=v.reason, **{"from": tip, "to": p})
                        raise MotionRefused(f"safety gate: {v.reason}")
                if self._armed and e <= self.approach_mm:
                    # near: one frame's noise is about the tolerance, so judge on settled frames, and
                    # after near_tries corrections leave the last word to the caller's check
                    tip = self._observe(settle=True)
                    err = p - tip
                    e = float(np.linalg.norm(err))
                    near += 1
                    if e <= self.tol_mm or near > self.near_tries:
                        return
                    best_t = now
                elif e < best - 0.02:
                    best, best_t = e, now
                elif now - best_t > self.stall_s:
                    raise MotionRefused(self._fault(f"robot not responding: no progress for {self.stall_s:.1f} s "
                                                    f"({e:.2f} mm to go)"))
                if now - t0 > self.max_move_s:
                    raise MotionRefused(self._fault(f"move took over {self.max_move_s:.0f} s ({e:.2f} mm to go)"))
                self._cmd = tip
                step = speed * period
                if step < 2 * self.gate.quantum_mm:  # slower than two microns a packet: send less often
                    step = 2 * self.gate.quantum_mm
                    period = step / speed
                if math.isfinite(e):  # this burst's end: along the line to the target, half a timeout away
                    goal = tip + err * (min(e, speed * burst_s) / e)
                    n = int(math.ceil(min(e, speed * burst_s) / step)) + 2
                else:
                    goal, n = p, 1  # the gate refuses it, and says why
                t_next = self._now()
                if self._armed:
                    if not self._send_toward(tip, fence=True):
                        return
                    t_next += period
                    self._sleep_until(t_next)
                for _ in range(n):
                    cmd = self._cmd
                    if self._stop.is_set() or cmd is None:
                        return
                    d = goal - cmd
                    length = float(np.linalg.norm(d))
                    if math.isfinite(length) and length < 1e-3:
                        break  # there, to the micron
                    nxt = goal if not length > step else cmd + d * (step / length)
                    if not self._send_toward(nxt):
                        return
                    t_next += period
                    self._sleep_until(t_next)
        finally:
            self._moving = False

    def move_to(self, point, **options) -> None:
        """Bring the tracked tip to ``point`` [mm] at the gate's speed limit."""
        self._move(point, self.gate.max_speed_mm_s)

    def follow_path(self, points, *, speed_mm_s: float = 1.0, **options) -> None:
        """Through ``points`` (N, 3) [mm] in straight lines at ``speed_mm_s`` (at most the gate's)."""
        v = as_positive_float(speed_mm_s, "speed_mm_s")
        pts = np.asarray(points, float)
        for p in pts.reshape(-1, 3) if pts.size % 3 == 0 and pts.size else [pts]:
            self._move(p, v)
            if self._stop.is_set():
                return

    def stop(self) -> None:
        """End the current motion within one packet period (the cell stays armed)."""
        self._stop.set()

    def increment(self, arm: int, delta_mm) -> None:
        """One gated increment of the command point (``arm`` must be the cell's arm)."""
        if arm != self.arm_index:
            raise ValueError(f"arm must be this cell's arm {self.arm_index}, got {arm!r}")
        if self._cmd is None:
            self._cmd = self._observe()
        self._stop.clear()
        self._send_toward(self._cmd + np.asarray(delta_mm, float).reshape(-1))
        self._moving = False

    def hold(self) -> None:
        """Forget the command point: the next increment starts from the tracked tip."""
        self._cmd = None

    def __repr__(self) -> str:
        mode = "armed" if self._armed else "dry run"
        return (f"RavenItpRobot({self.address[0]}:{self.address[1]}, arm={self.arm_index}, {mode}, "
                f"{RUNLEVEL_NAMES[self.runlevel]}, seq={self.sequence})")


def send_plan(robot: RavenItpRobot, plan, approval, *, tracker, sfe=None, **options):
    """Execute ``plan`` through the cell, if ``approval`` is its approval: the cell's one call.

    Checks the approval (:class:`NotApproved` when the plan is not, to the last bit, the one
    approved) and the via-points (ValueError for one that is not finite), moves to the start through the gate and runs the plan with move-check-correct
    (:func:`toolkit.control.execute_plan`, given ``sfe`` and ``**options``). In a dry run the
    tracker is the cell's virtual one and no SFE correction is made. Returns the
    :class:`toolkit.control.Execution`; its ``reason`` starts with "refused:" when the gate,
    the tracker or an E-stop stopped it.
    """
    from ...control import execute_plan

    if not isinstance(robot, RavenItpRobot):
        raise TypeError(f"robot must be a RavenItpRobot (the cell), got {type(robot).__name__}")
    if not isinstance(approval, Approval):
        raise TypeError(f"approval must be a toolkit.robot.Approval, got {type(approval).__name__}")
    now = robot.time
    if not approval.matches(plan):
        robot.log.write(now, "refused", reason="plan does not match its approval", approval=approval.digest)
        robot.counts["refused"] += 1
        raise NotApproved(f"the plan does not match the approval by {approval.approved_by} at {approval.approved_at} "
                          f"(digest {approval.digest[:12]}...): it was changed after approval, or is another plan")
    for k, seg in enumerate(plan.segments):
        seg = np.asarray(seg, float).reshape(-1, 3) if np.size(seg) % 3 == 0 else np.full((1, 3), np.nan)
        bad = np.flatnonzero(~np.isfinite(seg).all(axis=1))
        if len(bad) or not len(seg):
            why = f"via-point {int(bad[0]) if len(bad) else 0} of segment {k} is not a finite 3-vector"
            robot.log.write(now, "refused", reason=why, approval=approval.digest)
            robot.counts["refused"] += 1
            raise ValueError(f"send_plan refuses the plan before any motion: {why}")
    robot.log.write(now, "plan", digest=approval.digest, approved_by=approval.approved_by,
                    approved_at=approval.approved_at, pattern=approval.pattern,
                    via_points=int(sum(len(np.asarray(s).reshape(-1, 3)) for s in plan.segments)),
                    dry_run=robot.dry_run)
    if robot.dry_run:
        tracker, sfe = robot.virtual_tracker(), None
    ex = execute_plan(robot, tracker, plan, sfe=sfe, correct_with_sfe=sfe is not None, **options)
    robot.log.write(robot.time, "plan end", reason=ex.reason, via_points=len(ex.via_points),
                    path_rms_mm=ex.path_rms_mm)
    return ex


def cell_executor(cell: RavenItpRobot):
    """An executor for :func:`toolkit.procedure.run_procedure`: each approved plan goes through
    :func:`send_plan` on ``cell``, with the decision's approval. A halt of the procedure
    (``cancel``) stops the cell's motion at once."""
    if not isinstance(cell, RavenItpRobot):
        raise TypeError(f"cell must be a RavenItpRobot, got {type(cell).__name__}")

    def execute(plan, approval, *, tracker, sfe=None, cancel=None, **options):
        if approval is None:
            cell.log.write(cell.time, "refused", reason="no approval")
            raise NotApproved("the plan has no approval: the cell executes only approved plans")
        done = threading.Event()
        if cancel is not None:
            def watch():
                while not done.is_set():
                    if cancel.wait(0.02):
                        cell.stop()
                        return
            threading.Thread(target=watch, name="cell-cancel", daemon=True).start()
        try:
            return send_plan(cell, plan, approval, tracker=tracker, sfe=sfe, cancel=cancel, **options)
        finally:
            done.set()

    return execute
