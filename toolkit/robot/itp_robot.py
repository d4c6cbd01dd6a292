"""The RAVEN II's ITP driver, the robot side of the hardware cell, behind the safety gate.

:class:`RavenItpRobot` is a :class:`toolkit.robot.Robot` that drives one arm of a RAVEN II
over its network command path (:mod:`toolkit.robot.itp`). The RAVEN sends nothing back
unless it was built with ``NET_SEND``, and every lost packet costs two packets of motion
(see :mod:`toolkit.bench.server`), so the cell never counts its own increments to know where
the tool is: **its believed pose is the stereo tracker's**.

**Frames.** A RAVEN applies each increment in the arm's base frame, after a fixed rotation
(:mod:`toolkit.robot.mapping`). The cell moves in the world frame, the tracker's frame, so it
converts every world step into the arm's ITP frame with its :class:`ItpRegistration` (measured
by :func:`toolkit.robot.register_itp`, or loaded from a file). It also predicts upstream's
truncation of the rotated increment, so that the point the gate checks is the one the arm will
reach. :meth:`~RavenItpRobot.arm` refuses while the cell has no registration.

**A streaming servo.** A move streams increments at ``rate_hz`` along the straight line to
the target, each at most the gate's speed times the packet period. On a lossy link the stream
goes faster than asked, by the inverse of the share of the commanded motion that the tool was
seen to make (:attr:`~RavenItpRobot.link_gain`, at most ``max_speedup`` and never faster than
the gate allows), so that the tool keeps the speed asked: an ablation's dwell is the plan's.
It takes a tracker frame whenever one is due, without stopping the stream. Each frame re-aims
the stream: the command point becomes the tracked tip plus what was sent too recently to show
in that frame (after its time stamp less ``link_latency_s``). A packet still on its way after
a newer one landed is ignored by the robot's own rule (older than the last taken), so the
stream needs no fence of its own. The move ends when a frame that saw every
increment land shows the tip within ``tol_mm``, or after ``near_tries`` re-aims at the end of
the line, when the caller's own check (move-check-correct) has the last word. The cell does
not settle its own frames: the executor's check is the one settle per via-point.

**It watches that the arm follows.** At every frame the tracked displacement since a reference
frame is compared with the world displacement commanded over the same time. Once
``follow_check_mm`` has been commanded, a misfit larger than ``follow_share`` of it, plus
``follow_noise_mm`` and what the link's latency leaves uncertain, stops the motion with a
fault. At rest a misfit must hold: the check is made again on the same reference once half as
much motion again was commanded, and only a misfit then stops the motion. One noisy pose (the
webcams' 0.2 mm in depth) or the cables' dead band taken up on a turn misfits once over half a
millimetre, and no more; a wrong frame misfits in proportion to the travel. A wrong
registration, a swapped arm or a reversed axis is caught within about a millimetre of travel.
After 5 s without a packet the RAVEN disengages, and its arm may be moved from its console: a
move after such a pause takes its reference afresh. This check goes beyond upstream.

Every increment passes ``gate.check(current, next, now)`` before it is encoded; a refusal
stops the motion (:class:`MotionRefused`, logged with the gate's reason). So does a tracker
that loses the markers, freezes (no fresh frame within the feedback timeout) or sees no
progress for ``stall_s`` while packets go out (a robot that does not respond).

The cell starts in **dry run**: packets are encoded, checked and logged, and nothing is sent;
the tool's motion is then that of a perfect robot (:meth:`RavenItpRobot.virtual_tracker`), so
a dry run goes through a whole plan (in the world frame when there is no registration yet).
:meth:`~RavenItpRobot.arm` opens the socket; :meth:`~RavenItpRobot.disarm` and
:meth:`~RavenItpRobot.estop` stop at once (within one packet period) and release the pedal
(``surgeon_mode`` 0).

:func:`toolkit.cell.send_plan` is the cell's one call: it executes a plan on this robot only with
a matching :class:`toolkit.robot.Approval`, with move-check-correct
(:func:`toolkit.control.execute_plan`). It lives in :mod:`toolkit.cell`, above the control room:
the driver does not import the executor.
"""

from __future__ import annotations

import bisect
import contextlib
import math
import os
import socket
import threading

import numpy as np

from .._validate import as_positive_float
from .clock import RealClock
from .commandlog import CommandLog
from .gate import SafetyGate
from .interface import MotionRefused, Robot, ToolPose
from .itp import E_STOP, INIT, PEDAL_DN, PEDAL_UP, NONCE_SIZE, datagram_digest, encode, packet_from_increment, sign
from .mapping import BUILDS
from .registration import ItpRegistration, NotRegistered, RegistrationFailed

__all__ = ["RavenItpRobot", "cavity_workspace"]

GAIN_MIN_MM = 2.0  # commanded motion at rest checks before the cell trusts its link gain
GAIN_DECAY = 0.7  # per leg: the gain follows a link that changes within a few legs
CONFIRM_SHARE = 1.5  # a misfit at rest stops the motion when it holds over this many times its motion
IDLE_S = 5.0  # RAVEN drops to "surgeon disengaged" after 5 s without a packet: the arm may be moved then

RUNLEVEL_NAMES = {E_STOP: "E_STOP", INIT: "INIT", PEDAL_UP: "PEDAL_UP", PEDAL_DN: "PEDAL_DN"}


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


class _Commanded:
    """The world motion commanded so far, against time: ``at(t)`` is the sum of the steps sent
    at or before ``t`` (what can have landed by ``t``)."""

    def __init__(self):
        self.t: list = []
        self.total: list = []
        self.sum = np.zeros(3)
        self.base = np.zeros(3)  # the sum before the oldest step kept

    def add(self, t: float, step) -> None:
        self.sum = self.sum + np.asarray(step, float)
        self.t.append(float(t))
        self.total.append(self.sum.copy())

    def at(self, t: float) -> np.ndarray:
        k = bisect.bisect_right(self.t, t)
        return (self.total[k - 1] if k else self.base).copy()

    def prune(self, before: float) -> None:
        """Forget the steps sent before ``before`` (their sum stays in ``base``)."""
        k = bisect.bisect_left(self.t, before)
        if k:
            self.base = self.total[k - 1]
            del self.t[:k], self.total[:k]


class _Offset:
    """The stream's estimate of tracked minus commanded (the robot's error, lost packets), one
    scalar Kalman filter per axis: it drifts by ``drift_mm`` per frame plus ``share`` of the
    motion between frames, and each frame measures it with ``noise_mm``."""

    def __init__(self, noise_mm: float, drift_mm: float, share: float):
        self.r2, self.q2, self.share = noise_mm ** 2, drift_mm ** 2, share
        self.e = np.zeros(3)
        self.P = np.full(3, noise_mm ** 2)

    def start(self, e, sigma_mm: float) -> None:
        self.e = np.asarray(e, float).copy()
        self.P = np.full(3, sigma_mm ** 2)

    def predict(self, moved_mm: float) -> None:
        self.P = self.P + self.q2 + (self.share * moved_mm) ** 2

    def update(self, z) -> None:
        K = self.P / (self.P + self.r2)
        self.e = self.e + K * (np.asarray(z, float) - self.e)
        self.P = (1.0 - K) * self.P


class _ProbeLink:
    """The link :func:`toolkit.robot.register_itp` probes through: raw ITP increments, every
    one gated, the tracker watching that the tip stays inside the probes' ball."""

    def __init__(self, cell: "RavenItpRobot", tracker, radius_mm: float):
        self.cell, self.tracker, self.radius = cell, tracker, float(radius_mm)
        self.centre = None

    def settled(self, frames: int) -> np.ndarray:
        """The tracked tip at rest, after ``frames`` fresh frames (the last increment landed)."""
        cell = self.cell
        cell._sleep_until(cell._last_send_t + cell.link_latency_s)
        self.tracker.reset(at_rest=True)
        tips = []
        for _ in range(max(1, int(frames))):
            cell._frame()
            tips.append(cell._measured())
        tip = np.mean(tips, axis=0)  # each frame alone, averaged: a tracker's own filter may not average
        cell._cmd = tip.copy()
        if self.centre is None:
            self.centre = tip.copy()
            self._check_ball()
        return tip

    def _check_ball(self) -> None:
        """Every point of the probes' reach must pass the gate's rules (box, zones) before the first probe."""
        cell, c, r = self.cell, self.centre, self.radius
        g = np.linspace(-r, r, 5)
        grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
        for q in c + grid[np.linalg.norm(grid, axis=1) <= r + 1e-9]:
            v = cell.gate.check_target(c, q, cell._now())
            if not v.ok:
                raise RegistrationFailed(
                    f"the probes may reach {r:.2f} mm from the tip at {np.round(c, 2).tolist()} mm, and "
                    f"{np.round(q, 2).tolist()} there is refused by the gate ({v.reason}): bring the tool at least "
                    f"{r:.1f} mm inside the workspace and away from the zones first")

    def stream(self, itp_mm, speed_mm_s: float) -> np.ndarray:
        """Send ``itp_mm`` (ITP frame) in packets of at most ``speed * period``; the ITP
        increment actually sent [mm] (whole microns)."""
        cell = self.cell
        total_um = np.rint(np.asarray(itp_mm, float) * 1000.0).astype(np.int64)
        length_um = float(np.linalg.norm(total_um))
        # packets at least the link's latency apart: none can overtake another, so a jittery link
        # loses only what it drops (a stock RAVEN drops both of two packets that swap places)
        period = max(1.0 / cell.rate_hz, cell.link_latency_s)
        n = max(1, int(math.ceil(length_um / max(speed_mm_s * period * 1000.0, 2.0))))
        sent = np.zeros(3, np.int64)
        t_next = cell._now() + period
        for k in range(1, n + 1):
            if cell._now() + period > cell._frame_due():
                cell._frame()
                tip = cell._measured()
                if np.linalg.norm(tip - self.centre) > self.radius:
                    cell._release("disarm", "registration probe left its ball")
                    raise RegistrationFailed(cell._fault(
                        f"the tip left the probes' ball: {np.linalg.norm(tip - self.centre):.2f} mm from where it "
                        f"started (limit {self.radius:.2f} mm); probing stopped"))
                cell._cmd = tip
            cell._sleep_until(t_next)  # the packet's slot
            step_um = np.rint(total_um * k / n).astype(np.int64) - sent
            cell._send_probe(step_um)
            sent += step_um
            t_next = max(t_next, cell._now()) + period
        return sent / 1000.0


class _Stroke:
    """One move's state between its packets and frames (:meth:`RavenItpRobot._move`)."""

    __slots__ = ("target", "full_speed", "period", "step", "t0", "last_seen", "error", "best", "best_t", "near", "lead",
                 "seen_sum", "t_next")


class RavenItpRobot(Robot):
    """One RAVEN II arm driven over ITP, closed on the stereo tracker (see the module notes).

    Parameters
    ----------
    address : (host, port)
        The RAVEN's network command port (36000 on the robot).
    tracker : StereoTracker or object
        With ``measure() -> pose or None`` (a pose has ``world_from_tool`` and ``timestamp``,
        on the cell's clock) and ``reset(at_rest=...)``; its ``last`` pose, when it has one, is
        read too (the executor's checks take frames the cell can use).
    arm : int
        0 the gold arm, 1 the green arm.
    rate_hz : float
        Packets per second while moving. The default, 50, leaves 20 ms between packets, more
        than a loaded network's usual jitter: upstream takes a packet only when its sequence
        number is the next one, so two packets that swap on the way are both lost, and at
        100 Hz with 20 ms of jitter one packet in eight swaps (``benchmarks/cell.py``).
    gate : SafetyGate
        Every increment passes it first.
    log_path : path
        The append-only command log (:mod:`toolkit.robot.commandlog`).
    registration : ItpRegistration, optional
        The arm's world-from-ITP rotation (:func:`toolkit.robot.register_itp`, or
        :meth:`ItpRegistration.load`). Without one, :meth:`arm` refuses.
    build : str
        The RAVEN's build ("default" or "orientation_v"), for :func:`register_itp`.
    hmac_key : bytes or str, optional
        Authenticated datagrams (:func:`toolkit.robot.itp.sign`): only for a RAVEN built to
        check them; a stock RAVEN rejects them as the wrong size.
    clock : RealClock or SimClock, optional
        Default the wall clock; :class:`toolkit.robot.clock.SimClock` on the simulated bench.
    tol_mm : float
        A move ends when a frame that saw every increment land has the tip this near the target.
    confirm_mm : float
        When the stream reaches the end of its line, a frame that saw it land confirms it only
        if more than this went out after the last frame (less cannot go astray by more than the
        caller's check corrects).
    near_tries : int
        Re-aims at the end of the line before the move ends anyway (the caller's check judges).
    stall_s : float
        No progress for this long while sending ends the move ("robot not responding").
    max_move_s : float
        The longest a single move may take.
    max_misses : int
        Frames in a row without the markers that end a move.
    link_latency_s : float
        The longest a datagram may take to reach the robot. A frame stamped ``t`` is taken to
        show every increment sent before ``t - link_latency_s``; what was sent after is added to
        it for the gate's point (see the module notes).
    typical_latency_s : float
        What a datagram usually takes: the stream aims as if the frame showed what was sent
        before ``t - typical_latency_s``, so it does not stop short by the link's worst case
        (the gate's point stays the cautious one, ahead of the tool).
    follow_check_mm, follow_share, follow_noise_mm, moving_noise_mm, verify_frames : float
        The check that the arm follows the commands (see the module notes): checked at rest
        after every ``follow_check_mm`` commanded, against ``follow_share`` of it plus
        ``follow_noise_mm`` (a misfit stops the motion when it holds over 1.5 times its
        motion); on every moving frame against ``moving_noise_mm`` instead; the first
        motion after arming goes at most ``verify_speed_mm_s``, and is stopped and settled over
        ``verify_frames`` frames to check it.
    frame_noise_mm, offset_drift_mm : float
        The stream's offset filter (robot error and lost packets, tracked minus commanded): one
        moving frame's noise, and how much the offset may drift per frame besides the share
        ``follow_share`` of the motion between frames.
    max_speedup : float
        A lossy link loses motion (every lost packet costs two). The cell measures the share of
        the commanded motion that the tool makes (:attr:`link_gain`, from the poses at rest) and
        streams ``1 / link_gain`` times faster, at most this many times and never faster than
        the gate allows, so that the *tool* goes at the speed asked (see the module notes).
    """

    def __init__(self, address, tracker, *, arm: int = 0, rate_hz: float = 50.0, gate, log_path,
                 registration=None, build: str = "default", hmac_key=None, clock=None, tol_mm: float = 0.25,
                 near_tries: int = 3, stall_s: float = 2.0, max_move_s: float = 120.0, max_misses: int = 3,
                 link_latency_s: float = 0.05, typical_latency_s: float = 0.002, confirm_mm: float = 0.25,
                 follow_check_mm: float = 0.5, follow_share: float = 0.5, follow_noise_mm: float = 0.2,
                 moving_noise_mm: float = 1.0, verify_frames: int = 6, verify_speed_mm_s: float = 2.0,
                 frame_noise_mm: float = 0.25,
                 offset_drift_mm: float = 0.02, max_speedup: float = 2.5):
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
        if build not in BUILDS:
            raise ValueError(f"build must be one of {BUILDS}, got {build!r}")
        self.rate_hz = as_positive_float(rate_hz, "rate_hz")
        if self.rate_hz > 5000:
            raise ValueError(f"rate_hz must be at most 5000 (RAVEN's loop runs at 1 kHz), got {rate_hz!r}")
        self.address, self.tracker, self.arm_index, self.gate = address, tracker, arm, gate
        self.build = build
        self.hmac_key = hmac_key
        if hmac_key is not None:
            sign(bytes(124), hmac_key, bytes(NONCE_SIZE))  # ValueError for a key too short
        self.clock = RealClock() if clock is None else clock
        self.tol_mm = as_positive_float(tol_mm, "tol_mm")
        self.near_tries = int(near_tries)
        self.stall_s = as_positive_float(stall_s, "stall_s")
        self.max_move_s = as_positive_float(max_move_s, "max_move_s")
        self.max_misses = int(max_misses)
        self.link_latency_s = float(link_latency_s)
        if not 0.0 <= self.link_latency_s < 0.5 * gate.feedback_timeout_s:
            raise ValueError(f"link_latency_s must be in [0, feedback_timeout_s / 2), got {link_latency_s!r}")
        self.typical_latency_s = float(typical_latency_s)
        if not 0.0 <= self.typical_latency_s <= self.link_latency_s:
            raise ValueError(f"typical_latency_s must be in [0, link_latency_s], got {typical_latency_s!r}")
        self.confirm_mm = float(confirm_mm)
        if not self.confirm_mm >= 0.0:
            raise ValueError(f"confirm_mm must be a distance [mm] >= 0, got {confirm_mm!r}")
        self.follow_check_mm = as_positive_float(follow_check_mm, "follow_check_mm")
        self.follow_share = as_positive_float(follow_share, "follow_share")
        self.follow_noise_mm = as_positive_float(follow_noise_mm, "follow_noise_mm")
        self.moving_noise_mm = as_positive_float(moving_noise_mm, "moving_noise_mm")
        self.verify_frames = int(verify_frames)
        if self.verify_frames < 1:
            raise ValueError(f"verify_frames must be >= 1, got {verify_frames!r}")
        self.verify_speed_mm_s = as_positive_float(verify_speed_mm_s, "verify_speed_mm_s")
        self.frame_noise_mm = as_positive_float(frame_noise_mm, "frame_noise_mm")
        self.offset_drift_mm = as_positive_float(offset_drift_mm, "offset_drift_mm")
        self.max_speedup = float(max_speedup)
        if not 1.0 <= self.max_speedup <= 10.0:
            raise ValueError(f"max_speedup must be in [1, 10], got {max_speedup!r}")
        self._last_send_t = -math.inf
        self.log = CommandLog(log_path)
        self.sequence = 0
        self.counts = {"sent": 0, "dry_run": 0, "refused": 0, "clamped": 0, "faults": 0, "frames": 0}
        self.last_reason = ""
        self.target: np.ndarray | None = None
        self._registration = None
        self._armed = False
        self._probing_now = False
        self._ever_armed = False
        self._estopped = False
        self._moving = False
        self._sock: socket.socket | None = None
        self._nonce = None
        self._stop = threading.Event()
        self._send_lock = threading.Lock()
        self._pose = None  # last tracked pose
        self._last_stamp = -math.inf
        self._intervals: list = []  # between fresh frames: the tracker's frame period is their least
        self._cmd: np.ndarray | None = None  # the command point: where the increments sent so far aim
        self._commanded = _Commanded()
        self._rest_ref = None  # (tracked tip at rest, commanded sum then): what the follow check measures from
        self._suspect_mm = 0.0  # the commanded motion over which the last check at rest misfitted (0: none)
        self._verified = False  # the first motion since arming was checked at rest
        self._verify_count = 0  # settles of that check so far (the first one is the reference)
        self._offset = _Offset(self.frame_noise_mm, self.offset_drift_mm, self.follow_share)
        self._gain_sums = np.zeros(2)  # decayed sums over legs at rest: (tracked along, commanded)
        self._packed = None  # the last (delta_um, carried) the gate's carry made
        self._virtual_t = None
        self._virtual_R = np.eye(4)
        self.log.write(self._now(), "configure", address=f"{address[0]}:{address[1]}", arm=arm, rate_hz=self.rate_hz,
                       authenticated=hmac_key is not None, dry_run=True, build=build,
                       gate={"lo": gate.lo, "hi": gate.hi, "max_step_mm": gate.max_step_mm,
                             "max_speed_mm_s": gate.max_speed_mm_s, "reject_jump_mm": gate.reject_jump_mm,
                             "feedback_timeout_s": gate.feedback_timeout_s, "zones": len(gate.zones)})
        if registration is not None:
            self.registration = registration

    # ---------------------------------------------------------------- state

    @property
    def armed(self) -> bool:
        return self._armed and not self._probing_now

    @property
    def dry_run(self) -> bool:
        return not self._armed

    @property
    def registration(self) -> ItpRegistration | None:
        """The arm's :class:`ItpRegistration` (None until measured or loaded)."""
        return self._registration

    @registration.setter
    def registration(self, registration) -> None:
        if registration is not None and not isinstance(registration, ItpRegistration):
            raise TypeError(f"registration must be an ItpRegistration (or None), got {type(registration).__name__}")
        if registration is not None and registration.arm != self.arm_index:
            raise ValueError(f"registration is of arm {registration.arm}, and this cell drives arm {self.arm_index}")
        if self._armed and not self._probing_now:
            raise RuntimeError("disarm the cell before changing its registration")
        self._registration = registration
        self._cmd, self._rest_ref, self._verified, self._verify_count = None, None, False, 0
        if registration is None:
            self.log.write(self._now(), "registration", cleared=True)
        else:
            self.log.write(self._now(), "registration", rotation=registration.rotation, scale=registration.scale,
                           residual_mm=registration.residual_mm, probes=registration.probes,
                           build=registration.build, source=registration.source, when=registration.when)

    @property
    def link_gain(self) -> float:
        """The share of the commanded motion the tool makes, measured between poses at rest over
        the last legs (1.0 until :data:`GAIN_MIN_MM` of motion has been seen): on a clean link
        about 1, at 20 % loss about 0.5 (a lost packet costs two, see :mod:`toolkit.bench.server`)."""
        along, commanded = self._gain_sums
        if commanded < GAIN_MIN_MM:
            return 1.0
        return float(np.clip(along / commanded, 0.0, 1.0))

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
                "registered": self._registration is not None,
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

    def arm(self, registration: ItpRegistration | None = None) -> None:
        """Go live: open the socket; from now on packets are sent. Clears an E-stop.

        Refuses (:class:`NotRegistered`) while the cell has no registration; ``registration``
        (one loaded from a file, say) sets it first."""
        if registration is not None:
            if self._armed:
                self.disarm("changing the registration")
            self.registration = registration
        if self._registration is None:
            self.log.write(self._now(), "refused", reason="arm() without an ITP registration")
            self.counts["refused"] += 1
            raise NotRegistered(
                "the cell has no ITP registration, so it does not know which way its increments move the tool: "
                "measure one with toolkit.robot.register_itp(cell, tracker), or load a saved one "
                "(cell.arm(ItpRegistration.load(path)))")
        if self._estopped:
            self.log.write(self._now(), "estop cleared", by="arm()")
            self._estopped = False
        if self._armed:
            return
        self._open("arm")

    def _open(self, event: str) -> None:
        self._virtual_t = None
        if not self._ever_armed:  # a dry run's numbers were never sent: the robot's first packet is 1
            self.sequence = 0
            self._ever_armed = True
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._nonce = os.urandom(NONCE_SIZE) if self.hmac_key is not None else None
        self._armed = True
        self._stop.clear()
        self._pose, self._cmd, self._rest_ref, self._verified, self._verify_count = None, None, None, False, 0
        self._suspect_mm = 0.0
        self._gain_sums = np.zeros(2)  # a new session measures its link afresh
        self.log.write(self._now(), event, session=None if self._nonce is None else self._nonce.hex()[:8])

    @contextlib.contextmanager
    def _probing(self, tracker, radius_mm: float):
        """The link open for :func:`toolkit.robot.register_itp`'s probes only; disarmed after."""
        if self._estopped:
            raise MotionRefused("E-stop: motion refused until arm()")
        saved = self.tracker
        self.tracker = tracker
        self._probing_now = True
        self._open("probe link open")
        try:
            yield _ProbeLink(self, tracker, radius_mm)
        finally:
            if self._armed:
                self._release("disarm", "registration probes done")
            self._probing_now = False
            self.tracker = saved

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
                    self.clock.sleep_until(self._now())  # a simulated link takes it in at the time it was sent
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
        pose = self._latest() or self._measure_real()
        if pose is None:
            raise MotionRefused(self._fault("dry run: the tracker does not see the markers"))
        self._virtual_R = np.array(pose.world_from_tool, float)
        self._cmd = np.array(pose.world_from_tool, float)[:3, 3].copy()

    def _measure_real(self):
        flush = getattr(self.clock, "flush", None)
        if flush is not None:
            flush()
        return self.tracker.measure()

    def _latest(self):
        """The newest tracked pose the cell knows: its own, or the tracker's last (an executor's check)."""
        mine, theirs = self._pose, getattr(self.tracker, "last", None)
        if theirs is None or not hasattr(theirs, "timestamp") or not hasattr(theirs, "world_from_tool"):
            return mine
        if mine is None or float(theirs.timestamp) > float(mine.timestamp):
            return theirs
        return mine

    def _frame_due(self) -> float:
        """When the tracker's next frame is expected (its period learnt from the stamps)."""
        if not self._intervals:
            return -math.inf
        return self._last_stamp + min(self._intervals)

    def _frame(self):
        """One fresh tracker frame: ``(tip, stamp)``, or None for a miss or a stale frame
        (MotionRefused after ``max_misses`` misses, or no fresh frame within the feedback timeout)."""
        deadline = self._now() + self.gate.feedback_timeout_s
        misses = 0
        while True:
            p = self._measure_real()
            if p is None:
                misses += 1
                if misses >= self.max_misses:
                    raise MotionRefused(self._fault("the tracker lost the markers"))
                continue
            stamp = float(p.timestamp)
            if stamp <= self._last_stamp:  # the same frame again: frozen, or not yet a new one
                if self._now() > deadline:
                    raise MotionRefused(self._fault(
                        f"tracker frozen: no fresh frame for {self.gate.feedback_timeout_s:.2f} s"))
                self.clock.sleep(min(0.01, self.gate.feedback_timeout_s / 10))
                continue
            if math.isfinite(self._last_stamp):
                self._intervals = (self._intervals + [stamp - self._last_stamp])[-8:]
            self._last_stamp = stamp
            self.counts["frames"] += 1
            self.gate.note_feedback(stamp)
            self._pose = p
            return np.array(p.world_from_tool, float)[:3, 3].copy(), stamp

    def _landed(self, stamp: float) -> bool:
        """Every increment sent before this frame had reached the robot when it was taken."""
        return stamp >= self._last_send_t + self.link_latency_s - 1e-9

    def _observe(self) -> np.ndarray:
        """A tracked tip that saw every increment land (the gate is told its time)."""
        if not self._armed:
            if self._cmd is None:
                self._start_virtual()
            self.gate.note_feedback(self._now())
            self._pose = self._virtual_pose()
            return self._cmd.copy()
        latest = self._latest()
        if latest is not None:
            stamp = float(latest.timestamp)
            if self._landed(stamp) and self._now() - stamp <= 0.5 * self.gate.feedback_timeout_s \
                    and stamp >= self._last_stamp - 1e-12:
                self._pose = latest
                self._last_stamp = max(self._last_stamp, stamp)
                self.gate.note_feedback(stamp)
                return np.array(latest.world_from_tool, float)[:3, 3].copy()
        fresh_after = self._last_send_t + self.link_latency_s
        if self._now() < fresh_after:
            self._sleep_until(fresh_after)
        while True:
            tip, stamp = self._frame()
            if self._landed(stamp):
                return tip

    def tip_pose(self) -> np.ndarray:
        """The tracked ``world_from_tool`` pose (the newest the cell or its tracker has; tracked now if none)."""
        if not self._armed:  # a dry run's tool is its command point
            self._pose = self._virtual_pose()
            return np.array(self._pose.world_from_tool, float)
        latest = self._latest()
        if latest is None:
            self._observe()
            latest = self._pose
        return np.array(latest.world_from_tool, float)

    # ---------------------------------------------------------------- sending

    def _fault(self, what: str) -> str:
        self.counts["faults"] += 1
        self.last_reason = what
        self.log.write(self._now(), "fault", what=what)
        return what

    def _datagram(self, packet) -> bytes:
        data = encode(packet)
        return data if self.hmac_key is None else sign(data, self.hmac_key, self._nonce)

    def _carry(self, step_mm) -> np.ndarray:
        """The gate's ``carry``: the world step the packet for ``step_mm`` will make (remembered)."""
        self._packed = self._registration.packet(step_mm)
        return self._packed[1]

    def _emit(self, delta_um, carried, now: float, *, extra: dict) -> None:
        """Encode, log and (armed) send one packet of ``delta_um`` (ITP frame); the command point moves by ``carried``."""
        self.sequence += 1
        packet = packet_from_increment(self.sequence, np.asarray(delta_um) / 1000.0, arm=self.arm_index,
                                       surgeon_mode=1)
        data = self._datagram(packet)
        event = "sent" if self._armed else "dry-run"
        if self._armed:
            try:
                self._sock.sendto(data, self.address)
            except OSError as exc:
                raise MotionRefused(self._fault(f"send failed: {exc}")) from None
            self.counts["sent"] += 1
            self._last_send_t = now
            self._commanded.add(now, carried)
            self.clock.sleep_until(now)  # a simulated link takes it in at the time it was sent
        else:
            self.counts["dry_run"] += 1
        self.log.write(now, event, seq=self.sequence, digest=datagram_digest(data), delta_um=np.asarray(delta_um),
                       **extra)
        self._moving = True

    def _send_probe(self, delta_um) -> None:
        """One of :func:`register_itp`'s probe packets: a raw ITP increment. Its world direction is
        not known yet, so the box and the zones were checked over the probes' whole ball; here the
        gate's other rules (feedback age, step, speed) judge it, on a step of its length."""
        with self._send_lock:
            if self._stop.is_set() or self._estopped:
                raise RegistrationFailed("probing stopped")
            now = self._now()
            length = float(np.linalg.norm(delta_um)) / 1000.0
            probe = self._cmd + np.array([0.0, 0.0, length])
            v = self.gate.check(self._cmd, probe, now)
            if not v.ok or v.clamped:
                self.counts["refused"] += 1
                why = v.reason or "clamped"
                self.log.write(now, "refused", reason=why, probe=True, delta_um=np.asarray(delta_um))
                raise RegistrationFailed(f"the gate refused a probe packet: {why}")
            self._emit(delta_um, np.zeros(3), now, extra={"probe": True})

    def _send_toward(self, nxt) -> bool:
        """Gate, encode, log and (armed) send one increment from the command point towards
        ``nxt``. False after a stop; MotionRefused when the gate refuses."""
        with self._send_lock:
            if self._stop.is_set():
                return False
            if self._estopped:
                raise MotionRefused("E-stop: motion refused until arm()")
            now = self._now()
            reg = self._registration
            self._packed = None
            v = self.gate.check(self._cmd, nxt, now, carry=None if reg is None else self._carry)
            if not v.ok:
                self.counts["refused"] += 1
                self.last_reason = v.reason
                self.log.write(now, "refused", reason=v.reason, **{"from": self._cmd, "to": nxt})
                self._moving = False
                raise MotionRefused(f"safety gate: {v.reason}")
            carried = np.asarray(v.target, float) - self._cmd
            if reg is None:  # a dry run before registration: world-frame microns, as the gate cut them
                delta_um = np.rint(carried * 1000.0).astype(np.int64)
            else:
                delta_um = self._packed[0]
            if v.clamped:
                self.counts["clamped"] += 1
            extra = {"to": v.target, **({"clamped": v.reason} if v.clamped else {}),
                     **({} if reg is not None else {"frame": "world (no registration)"})}
            self._emit(delta_um, carried, now, extra=extra)
            self._cmd = np.asarray(v.target, float)
            return True

    # ---------------------------------------------------------------- the follow check

    def _misfit(self, tip0, c0, tip, c1, noise_mm: float, kind: str, *, still: bool = False) -> None:
        """Fault (:class:`MotionRefused`) on :meth:`_misfit_of`'s misfit."""
        misfit = self._misfit_of(tip0, c0, tip, c1, noise_mm, kind, still=still)
        if misfit is not None:
            self._refuse_misfit(misfit[0])

    def _refuse_misfit(self, why: str) -> None:
        self._rest_ref = None
        self._suspect_mm = 0.0
        self._moving = False
        raise MotionRefused(self._fault(why))

    def _misfit_of(self, tip0, c0, tip, c1, noise_mm: float, kind: str, *, still: bool = False):
        """Whether the tracked displacement ``tip - tip0`` misfits the commanded one ``c1 - c0``:
        off its direction by more than ``follow_share`` of it plus ``noise_mm``, backwards, or
        more than ``1 + follow_share`` times as long; with ``still``, also when the tool did not
        move at all over 3.6 times ``follow_check_mm`` (the cables' dead band and lost packets can
        swallow the first millimetre). Falling short is allowed (lost packets), short of not
        moving at all (see the module notes). ``(why, not_moving)`` or None."""
        commanded = np.asarray(c1, float) - np.asarray(c0, float)
        size = float(np.linalg.norm(commanded))
        if size < 1e-9:
            return None
        u = commanded / size
        tracked = np.asarray(tip, float) - np.asarray(tip0, float)
        along = float(tracked @ u)
        across = float(np.linalg.norm(tracked - along * u))
        moved = float(np.linalg.norm(tracked))
        share = self.follow_share
        not_moving = False
        if across > share * size + noise_mm or along < -noise_mm:
            why = "the arm does not follow the commands"
            hint = "a wrong ITP registration, the wrong arm, or a reversed axis"
        elif along > (1.0 + share) * size + noise_mm:
            why = "the arm moves farther than commanded"
            hint = "a wrong ITP registration's scale, or a robot that runs on"
        elif still and size >= 3.6 * self.follow_check_mm and moved < 0.5 * noise_mm + 0.05 * size:
            why, not_moving = "robot not responding: the tool did not move", True
            hint = "the wrong arm, a robot not engaged, or a link that passes nothing"
        else:
            return None
        angle = math.degrees(math.atan2(across, along))
        return (f"{why} ({kind}): {size:.2f} mm commanded along {np.round(u, 2).tolist()}, {moved:.2f} mm tracked "
                f"({along:.2f} along, {across:.2f} across, {angle:.0f} deg apart): {hint}; motion stopped"), not_moving

    def _at_rest(self, stamp: float) -> bool:
        """A pose taken after the tool had stood still for ``verify_frames`` frames (the
        executor's check, or the cell's own settle), whose tracker averaged only those: one that
        has filtered on through the motion before (``frames_filtered`` more than the frames since
        the last packet) lags the tool, and is not one."""
        period = min(self._intervals) if self._intervals else 0.5 * self.gate.feedback_timeout_s
        still = stamp - self._last_send_t
        if still < (self.verify_frames - 1) * period - 1e-9:
            return False
        filtered = getattr(self._pose, "frames_filtered", None)
        return filtered is None or filtered <= still / period + 1.5

    def _rest_check(self, tip, stamp: float) -> bool:
        """A landed pose at rest: held against the last one (see the module notes). False when
        the tool moved less than half the commanded motion: the reference is kept, so that
        the next check, over more (1.8 and then 3.6 times ``follow_check_mm``), can tell lost packets
        and the cables' dead band from a tool that never moved."""
        c_now = self._commanded.at(stamp)
        if self._rest_ref is not None:
            tip0, c0 = self._rest_ref
            size = float(np.linalg.norm(c_now - c0))
            if size < max(self.follow_check_mm, CONFIRM_SHARE * self._suspect_mm):
                return not self._suspect_mm  # too little commanded since: keep the older reference
            misfit = self._misfit_of(tip0, c0, tip, c_now, self.follow_noise_mm, "at rest", still=True)
            if misfit is not None:
                why, not_moving = misfit
                if not_moving or self._suspect_mm:
                    self._refuse_misfit(why if not self._suspect_mm else
                                        f"{why} (confirmed after {self._suspect_mm:.2f} mm)")
                self._suspect_mm = size  # one noisy pose or the dead band taken up; a wrong frame misfits again
                self.log.write(self._now(), "follow suspect", what=why.replace("; motion stopped", ""))
                return False
            self._suspect_mm = 0.0
            if float(np.linalg.norm(np.asarray(tip) - tip0)) < 0.5 * size and size < 3.6 * self.follow_check_mm:
                return False
            along = float((np.asarray(tip, float) - tip0) @ (c_now - c0)) / size
            self._gain_sums = GAIN_DECAY * self._gain_sums + (along, size)
        self._rest_ref = (np.asarray(tip, float).copy(), c_now)
        return True

    def _verify_now(self) -> None:
        """The first ``follow_check_mm`` after arming: stop, settle and check at rest."""
        self._sleep_until(self._last_send_t + self.link_latency_s)
        self.tracker.reset(at_rest=True)
        tips, stamp = [], None
        for _ in range(self.verify_frames):
            _, stamp = self._frame()
            tips.append(self._measured())
        tip = np.mean(tips, axis=0)  # each frame alone: a tracker's own filter may not average at rest
        self._take_rest(tip, stamp)
        self._offset.start(tip - self._commanded.at(stamp), self._rest_noise())
        return tip

    def _verify_at(self) -> float:
        """The commanded motion from the reference at which the first motion after arming is
        settled and checked next: ``follow_check_mm``, then 1.8 and 3.6 times it (a tool that
        did not move yet), or 1.5 times a misfit's motion (to confirm it)."""
        if self._suspect_mm:
            return CONFIRM_SHARE * self._suspect_mm
        return self.follow_check_mm * ((1.0, 1.8, 3.6)[min(self._verify_count, 3) - 1] if self._verify_count else 1.0)

    def _take_rest(self, tip, stamp: float) -> None:
        """A pose at rest: the follow check's reference, or a check against it; the first motion
        after arming counts as checked once a check has passed over ``follow_check_mm``."""
        first = self._rest_ref is None
        advanced = self._rest_check(tip, stamp)
        if first:
            self._verify_count = 1
        elif advanced:
            self._verified = self._verified or self._rest_ref is not None
        else:
            self._verify_count += 1

    def _rest_noise(self) -> float:
        return self.frame_noise_mm / math.sqrt(self.verify_frames)

    # ---------------------------------------------------------------- motion

    def _measured(self) -> np.ndarray:
        """The tip of the last pose, as measured in that frame alone when the tracker says (a
        filter tuned for a tool at rest lags a moving one by a frame or more)."""
        T = getattr(self._pose, "raw_world_from_tool", None)
        return np.array(self._pose.world_from_tool if T is None else T, float)[:3, 3].copy()

    def _begin_move(self, target, speed_mm_s: float) -> "_Stroke":
        """A move's start: its target through the gate, its packet rate, its reference pose."""
        if self._estopped:
            raise MotionRefused("E-stop: motion refused until arm()")
        self._stop.clear()
        try:
            p = np.asarray(target, float).reshape(-1)
        except (TypeError, ValueError):
            p = np.full(3, np.nan)
        self.target = p
        m = _Stroke()
        m.target = p
        # the tool's speed is the one asked: the stream makes up for the motion a lossy link loses
        speedup = 1.0 / max(self.link_gain, 1.0 / self.max_speedup)
        speed = m.full_speed = min(float(speed_mm_s) * speedup, self.gate.max_speed_mm_s)
        if self._armed and not self._verified:  # the first motion after arming goes slowly: many packets
            speed = min(speed, self.verify_speed_mm_s)  # in its check, so lost ones cannot pass for a still tool
        m.period = 1.0 / self.rate_hz
        m.step = speed * m.period
        if m.step < 2 * self.gate.quantum_mm:  # slower than two microns a packet: send less often
            m.step = 2 * self.gate.quantum_mm
            m.period = m.step / speed
        m.t0 = self._now()
        tip = self._observe()
        v = self.gate.check_target(tip, p if p.shape == tip.shape else np.full(3, np.nan), m.t0)
        if not v.ok:  # the move's target itself must pass the gate's rules, before any motion
            self.counts["refused"] += 1
            self.last_reason = v.reason
            self.log.write(m.t0, "refused", reason=v.reason, **{"from": tip, "to": p})
            raise MotionRefused(f"safety gate: {v.reason}")
        c = self._commanded
        m.last_seen = None
        if self._armed:
            stamp = float(self._pose.timestamp)
            if self._rest_ref is not None and math.isfinite(self._last_send_t) and stamp - self._last_send_t > IDLE_S:
                # idle long enough to disengage: the arm may have been moved since (its console, a
                # hand), so the follow check measures from here, not from before that
                self._rest_ref, self._suspect_mm = None, 0.0
                self.log.write(m.t0, "follow reference", why=f"idle {stamp - self._last_send_t:.1f} s")
            if self._at_rest(stamp):
                self._take_rest(tip, stamp)
            elif self._rest_ref is None:  # the first reference must be a settled one
                tip = self._verify_now()
                stamp = float(self._pose.timestamp)
            self._offset.start(tip - c.at(stamp), self._rest_noise())
            self._cmd = tip.copy()
            m.last_seen = c.at(stamp - self.typical_latency_s)
        m.error = float(np.linalg.norm(p - tip))
        m.best, m.best_t, m.near = m.error, m.t0, 0
        m.lead = np.zeros(3)  # the gate's point less the aim (see _move_frame)
        m.seen_sum = c.sum.copy()  # what had been commanded at the last frame
        m.t_next = self._now()
        return m

    def _move_frame(self, m: "_Stroke") -> tuple:
        """A tracker frame during a move: the filtered offset, the new aim, and whether the move
        is over: ``(done, now)``. Raises for a robot that stalls or a move that takes too long."""
        c, p = self._commanded, m.target
        L, lat = self.link_latency_s, self.typical_latency_s
        self._frame()
        stamp = float(self._pose.timestamp)
        z = self._measured()
        seen = c.at(stamp - lat)
        self._offset.predict(float(np.linalg.norm(seen - m.last_seen)))
        self._offset.update(z - seen)
        m.last_seen = seen
        m.seen_sum = c.sum.copy()
        if self._rest_ref is not None:  # gross errors, on a moving frame's noise
            self._misfit(self._rest_ref[0], self._rest_ref[1], z, seen,
                         self.moving_noise_mm + float(np.linalg.norm(seen - c.at(stamp - L))), "in motion")
        # the aim: the filtered offset on all that was commanded; the gate's point adds
        # what was sent within the link's latency, as if it were all still to come
        m.lead = seen - c.at(stamp - L)
        self._cmd = self._offset.e + c.sum + m.lead
        est = self._offset.e + c.at(stamp)
        e = m.error = float(np.linalg.norm(p - est))
        now = self._now()
        if e < m.best - 0.02:
            m.best, m.best_t = e, now
        elif now - m.best_t > self.stall_s:
            raise MotionRefused(self._fault(f"robot not responding: no progress for {self.stall_s:.1f} s "
                                            f"({e:.2f} mm to go): the wrong arm, a robot not engaged, "
                                            "or a link that passes nothing"))
        if now - m.t0 > self.max_move_s:
            raise MotionRefused(self._fault(f"move took over {self.max_move_s:.0f} s ({e:.2f} mm to go)"))
        if self._landed(stamp):
            if e <= self.tol_mm:
                return True, now
            if np.linalg.norm(p - self._cmd + m.lead) < 2e-3:  # at the end of the line, and still off
                m.near += 1
                if m.near > self.near_tries:
                    return True, now
        return False, now

    def _move(self, target, speed_mm_s: float, *, confirm: bool = True) -> None:
        m = self._begin_move(target, speed_mm_s)
        c, p = self._commanded, m.target
        try:
            while not self._stop.is_set():
                now = self._now()
                if self._armed and not self._verified and self._rest_ref is not None \
                        and np.linalg.norm(c.sum - self._rest_ref[1]) >= self._verify_at():
                    self._verify_now()  # the first motion after arming, checked at rest
                    if self._verified:  # the rest of the move at its own speed
                        m.step = max(m.full_speed * m.period, m.step)
                    self._cmd = self._offset.e + c.sum
                    m.lead[:] = 0.0
                    continue
                if self._armed and now + m.period > self._frame_due():  # a frame is due before the next packet
                    done, now = self._move_frame(m)
                    if done:
                        return
                cmd = self._cmd
                if cmd is None:  # released from another thread (disarm, E-stop)
                    return
                d = p - (cmd - m.lead)
                dist = float(np.linalg.norm(d))
                if not math.isfinite(dist):
                    self._send_toward(p)  # the gate refuses it, and says why
                    return
                if dist < 2e-3:  # the line is sent, to the micron
                    unseen = float(np.linalg.norm(c.sum - m.seen_sum))
                    if not self._armed or not confirm or unseen <= self.confirm_mm:
                        return  # the last frame's aim holds: what went out since is too short to go astray
                    self._sleep_until(max(self._frame_due(), self._last_send_t + self.link_latency_s, now))
                    continue
                self._sleep_until(m.t_next)  # the packet's slot
                if not self._armed:
                    self.gate.note_feedback(self._now())  # a dry run's tracker is its command point: always fresh
                cmd = self._cmd
                if cmd is None or not self._send_toward(cmd + d * min(1.0, m.step / dist)):  # the gate judges from its point
                    return
                m.t_next = max(m.t_next, self._now()) + m.period
        finally:
            self._moving = False
            c.prune(self._now() - 2.0)

    def move_to(self, point, **options) -> None:
        """Bring the tracked tip to ``point`` [mm] at the gate's speed limit."""
        self._move(point, self.gate.max_speed_mm_s)

    def follow_path(self, points, *, speed_mm_s: float = 1.0, **options) -> None:
        """Through ``points`` (N, 3) [mm] in straight lines at ``speed_mm_s`` (at most the gate's);
        the stream goes on through the intermediate points, and the last is confirmed."""
        v = as_positive_float(speed_mm_s, "speed_mm_s")
        pts = np.asarray(points, float)
        pts = list(pts.reshape(-1, 3)) if pts.size % 3 == 0 and pts.size else [pts]
        for k, p in enumerate(pts):
            self._move(p, v, confirm=k == len(pts) - 1)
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
                f"{RUNLEVEL_NAMES[self.runlevel]}, seq={self.sequence}, "
                f"{'registered' if self._registration is not None else 'no registration'})")
