"""A UDP server that listens the way a RAVEN II does (ITP, see :mod:`toolkit.robot.itp`).

It runs in a thread on the loopback interface, so the hardware cell can be tested end to end
against the simulated robot exactly as against the real one. Its rules follow the RAVEN
software:

- packets of the wrong size are rejected;
- only packets whose sequence is greater than the last applied one are applied (sequence 0
  asks for a reply only); older and duplicate ones are counted and skipped;
- motion happens only in runlevel PEDAL_DN. A packet with ``surgeon_mode`` 1 engages it, and
  one with ``surgeon_mode`` 0 releases it. On engaging, the commanded pose is reset to the
  current one (``target.hold()``), so idle increments do not pile up;
- after ``timeout_s`` (5 s) without a packet, the surgeon is disengaged (back to PEDAL_UP);
- every packet is answered with a ``v_struct`` carrying the runlevel and last sequence.

The target is any object with ``increment(arm, delta_mm)`` and ``hold()``; ``SimRaven``
implements both. The server converts the packets' microns to millimetres.
"""

from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass, field

from .itp import (
    E_STOP,
    INIT,
    PACKET_SIZE,
    PEDAL_DN,
    PEDAL_UP,
    RobotReply,
    checksum,
    decode,
    encode_reply,
    increment_mm,
)

__all__ = ["ItpServer", "ServerStats"]

RUNLEVEL_NAMES = {E_STOP: "E_STOP", INIT: "INIT", PEDAL_UP: "PEDAL_UP", PEDAL_DN: "PEDAL_DN"}


@dataclass
class ServerStats:
    """What the server has seen; ``events`` is a log of (time, text) lines."""

    received: int = 0
    applied: int = 0
    rejected_size: int = 0
    skipped_old: int = 0
    duplicates: int = 0
    reflected: int = 0
    ignored_runlevel: int = 0
    bad_checksum: int = 0
    timeouts: int = 0
    events: list = field(default_factory=list)


class ItpServer:
    """Serve ITP packets to a robot target on ``host:port`` (port 0: any free port).

    Examples
    --------
    >>> class Arm:
    ...     def __init__(self): self.moves = []
    ...     def increment(self, arm, delta_mm): self.moves.append((arm, delta_mm))
    ...     def hold(self): pass
    >>> from toolkit.robot.itp import decode_reply, encode, packet_from_increment
    >>> arm = Arm()
    >>> with ItpServer(arm, port=0) as server:
    ...     reply = decode_reply(server.send_and_wait(encode(packet_from_increment(1, (0.5, 0.0, 0.0)))))
    >>> arm.moves, reply.runlevel, reply.last_sequence
    ([(0, (0.5, 0.0, 0.0))], 3, 1)
    """

    def __init__(self, target, *, host: str = "127.0.0.1", port: int = 36000, timeout_s: float = 5.0,
                 runlevel: int = PEDAL_UP, verify_checksum: bool = False, clock=time.monotonic):
        for name in ("increment", "hold"):
            if not callable(getattr(target, name, None)):
                raise TypeError(f"target must have a callable {name}(), got {type(target).__name__}")
        if host not in ("127.0.0.1", "localhost", "::1"):
            raise ValueError(f"host must be a loopback address (the bench never listens beyond this machine), got {host!r}")
        if runlevel not in RUNLEVEL_NAMES:
            raise ValueError(f"runlevel must be one of {sorted(RUNLEVEL_NAMES)}, got {runlevel!r}")
        self.target = target
        self.timeout_s = float(timeout_s)
        self.verify_checksum = verify_checksum
        self.clock = clock
        self.stats = ServerStats()
        self.last_sequence = 0
        self._runlevel = runlevel
        self._last_packet = clock()
        self._lock = threading.Lock()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self._sock.settimeout(0.02)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._handled = threading.Condition()
        self._count = 0

    # ---------------------------------------------------------------- lifecycle

    @property
    def address(self) -> tuple[str, int]:
        return self._sock.getsockname()

    @property
    def runlevel(self) -> int:
        return self._runlevel

    def set_runlevel(self, runlevel: int) -> None:
        """Set the runlevel (the RAVEN's keyboard / pedal controls)."""
        if runlevel not in RUNLEVEL_NAMES:
            raise ValueError(f"runlevel must be one of {sorted(RUNLEVEL_NAMES)}, got {runlevel!r}")
        with self._lock:
            self._set(runlevel, "set by operator")

    def start(self) -> "ItpServer":
        if self._thread is None:
            self._thread = threading.Thread(target=self._serve, name="itp-server", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._sock.close()

    def __enter__(self) -> "ItpServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---------------------------------------------------------------- protocol

    def _set(self, runlevel: int, why: str) -> None:
        if runlevel != self._runlevel:
            self.stats.events.append((self.clock(), f"{RUNLEVEL_NAMES[self._runlevel]} -> {RUNLEVEL_NAMES[runlevel]}: {why}"))
            if runlevel == PEDAL_DN:
                self.target.hold()  # engaging: commanded pose := current pose
            self._runlevel = runlevel

    def handle(self, data: bytes) -> bytes | None:
        """Apply one datagram; returns the reply bytes (None for a rejected datagram)."""
        with self._lock:
            self.stats.received += 1
            if len(data) != PACKET_SIZE:
                self.stats.rejected_size += 1
                self.stats.events.append((self.clock(), f"rejected a {len(data)}-byte datagram"))
                return None
            packet = decode(data)
            self._last_packet = self.clock()
            if packet.sequence == 0:
                self.stats.reflected += 1
            elif packet.sequence <= self.last_sequence:
                if packet.sequence == self.last_sequence:
                    self.stats.duplicates += 1
                else:
                    self.stats.skipped_old += 1
            elif self.verify_checksum and packet.checksum != checksum(packet):
                self.stats.bad_checksum += 1
            else:
                self.last_sequence = packet.sequence
                if self._runlevel in (PEDAL_UP, PEDAL_DN):
                    self._set(PEDAL_DN if packet.surgeon_mode == 1 else PEDAL_UP, "surgeon_mode")
                if self._runlevel == PEDAL_DN:
                    for arm in (0, 1):
                        delta = increment_mm(packet, arm)
                        if any(delta):
                            self.target.increment(arm, delta)
                    self.stats.applied += 1
                else:
                    self.stats.ignored_runlevel += 1
            return encode_reply(RobotReply(sequence=packet.sequence, last_sequence=self.last_sequence,
                                           pactyp=packet.pactyp, version=packet.version, runlevel=self._runlevel))

    def check_timeout(self) -> None:
        """Disengage if no packet arrived for ``timeout_s`` (called by the serving loop)."""
        with self._lock:
            if self._runlevel == PEDAL_DN and self.clock() - self._last_packet > self.timeout_s:
                self.stats.timeouts += 1
                self._set(PEDAL_UP, f"no packet for {self.timeout_s:g} s: surgeon disengaged")

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data, peer = self._sock.recvfrom(4096)
            except socket.timeout:
                self.check_timeout()
                continue
            except OSError:
                break
            try:
                reply = self.handle(data)
                if reply is not None:
                    self._sock.sendto(reply, peer)
            except Exception as exc:  # never let a bad datagram kill the robot's network loop
                self.stats.events.append((self.clock(), f"error handling a datagram: {exc!r}"))
            with self._handled:
                self._count += 1
                self._handled.notify_all()
            self.check_timeout()

    def send_and_wait(self, data: bytes, *, timeout: float = 2.0) -> bytes | None:
        """Send ``data`` to the server from a client socket and wait until it is handled.

        Returns the reply (None when the datagram was rejected). A test and notebook helper.
        """
        with self._handled:
            before = self._count
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
            client.settimeout(timeout)
            client.sendto(data, self.address)
            with self._handled:
                self._handled.wait_for(lambda: self._count > before, timeout=timeout)
            client.settimeout(0.2)  # handled by now: a reply is already on its way, or none comes
            try:
                reply, _ = client.recvfrom(4096)
                return reply
            except socket.timeout:
                return None
