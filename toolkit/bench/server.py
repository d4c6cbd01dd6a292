"""A UDP server that listens the way a RAVEN II does (ITP, see :mod:`toolkit.robot.itp`).

It runs in a thread on the loopback interface, so the hardware cell can be tested end to end
against the simulated robot exactly as against the real one. It handles each datagram as the
RAVEN's ``network_layer.cpp`` (uw-biorobotics/raven2, ``src/raven/network_layer.cpp``) does,
with ``seq`` the last sequence number it took:

- a datagram of the wrong size is rejected;
- sequence 0 asks for the packet to be reflected (logged; not applied);
- a sequence that skips ahead (``u.sequence > seq + 1``) logs the gap, sets ``seq`` to it, and
  is **not applied**: every lost packet costs two packets of motion;
- a duplicate (``u.sequence == seq``) is ignored;
- only ``u.sequence == seq + 1`` is applied;
- when ``seq > 1000`` and ``u.sequence < seq - 1000`` the numbering is reset to it, without
  applying the packet;
- anything else older is ignored ("out of sequence").

The checksum is computed upstream but never checked (``verify_checksum=True`` checks it, beyond
upstream). Replies (``v_struct``) are sent only in builds with ``NET_SEND``, off by default:
``replies=True`` sends one per datagram of the right size, so by default a client hears nothing
back and must close its loop on something else (the stereo tracker).

On top of the network layer, as the RAVEN's control loop does: motion happens only in runlevel
PEDAL_DN. A packet with ``surgeon_mode`` 1 engages it, and one with ``surgeon_mode`` 0 releases
it. On engaging, the commanded pose is reset to the current one (``target.hold()``), so idle
increments do not pile up. After ``timeout_s`` (5 s) without a packet, the surgeon is
disengaged (back to PEDAL_UP).

Every datagram is recorded in ``receive_log`` (its time, size, sequence, digest, increment,
sender and what became of it): the judge of what reached the robot, independent of any
client's own log.

**Authenticated mode** (``hmac_key``, beyond upstream): every datagram must be 172 bytes, the
ITP packet followed by a 16-byte session nonce and an HMAC-SHA256 tag
(:func:`toolkit.robot.itp.sign`). A datagram whose tag does not verify is rejected ("bad
tag"); so are one from a session seen before but no longer current ("replayed session") and,
within the session, any sequence not above the highest one authenticated ("replay"). A new
session (a nonce not seen before) restarts the numbering. Only then do the network rules
above apply.

**Frames, as upstream.** Each arm's increment goes through ``fromITP``
(:mod:`toolkit.robot.mapping`): rotated into that arm's base frame for the RAVEN's ``build``
("default" or "orientation_v") and truncated towards zero to whole microns; then the arm's base
frame, placed in the world at ``world_from_base``, turns it into world motion. The target
receives that world motion: ``increment(arm, delta_mm)`` in world millimetres, as ``SimRaven``
and the point arm take it. ``receive_log`` records both the packet's increment (``delta_mm``,
in the ITP frame) and the motion applied (``world_mm``, per arm).

The target is any object with ``increment(arm, delta_mm)`` and ``hold()``; ``SimRaven``
implements both. The server converts the packets' microns to millimetres.

**On a simulated clock** the link must not take real time that the simulation does not
count: :meth:`drain` takes in, in the caller's thread, every datagram already waiting, so a
:class:`toolkit.robot.SimClock` the server is attached to hands each increment to the arm
before simulated time moves on (a loopback link has no latency to speak of; a
:class:`~toolkit.bench.faults.UdpFaultProxy` adds the latency it is told, in simulated time).
Without it, the server thread lagged behind the simulation whenever the processor was busy,
the tracker saw increments land late, and the cell took the tool for a robot that does not
respond.
"""

from __future__ import annotations

import select
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ..robot.itp import (
    AUTH_SIZE,
    E_STOP,
    INIT,
    PACKET_SIZE,
    PEDAL_DN,
    PEDAL_UP,
    RobotReply,
    checksum,
    datagram_digest,
    decode,
    encode_reply,
    increment_mm,
    verify,
)
from ..robot.mapping import BUILDS, base_from_itp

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
    gaps: int = 0
    resets: int = 0
    bad_tag: int = 0
    replays: int = 0
    sessions: int = 0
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
    >>> with ItpServer(arm, port=0) as server:   # as a stock RAVEN: no replies
    ...     server.send_and_wait(encode(packet_from_increment(1, (0.5, 0.0, 0.0))))
    ...     server.send_and_wait(encode(packet_from_increment(3, (0.5, 0.0, 0.0))))  # 2 was lost
    ...     server.send_and_wait(encode(packet_from_increment(4, (0.5, 0.0, 0.0))))
    >>> arm.moves, [r["outcome"] for r in server.receive_log]   # ITP x is the gold base's -y
    ([(0, (0.0, -0.5, 0.0)), (0, (0.0, -0.5, 0.0))], ['applied', 'gap', 'applied'])
    >>> with ItpServer(arm, port=0, replies=True) as server:   # a NET_SEND build
    ...     reply = decode_reply(server.send_and_wait(encode(packet_from_increment(1, (0.5, 0.0, 0.0)))))
    >>> reply.runlevel, reply.last_sequence
    (3, 1)
    """

    def __init__(self, target, *, host: str = "127.0.0.1", port: int = 36000, timeout_s: float = 5.0,
                 runlevel: int = PEDAL_UP, verify_checksum: bool = False, replies: bool = False,
                 hmac_key=None, clock=time.monotonic, build: str = "default", world_from_base=None):
        for name in ("increment", "hold"):
            if not callable(getattr(target, name, None)):
                raise TypeError(f"target must have a callable {name}(), got {type(target).__name__}")
        if host not in ("127.0.0.1", "localhost", "::1"):
            raise ValueError(f"host must be a loopback address (the bench never listens beyond this machine), got {host!r}")
        if runlevel not in RUNLEVEL_NAMES:
            raise ValueError(f"runlevel must be one of {sorted(RUNLEVEL_NAMES)}, got {runlevel!r}")
        if build not in BUILDS:
            raise ValueError(f"build must be one of {BUILDS} (upstream's default or ORIENTATION_V), got {build!r}")
        self.build = build
        self.world_from_base = _bases(world_from_base)
        self.target = target
        self.timeout_s = float(timeout_s)
        self.verify_checksum = verify_checksum
        self.replies = bool(replies)
        self.hmac_key = hmac_key
        if hmac_key is not None:
            verify(b"", hmac_key)  # validates the key (ValueError when too short)
        self._session = None
        self._sessions_seen: set = set()
        self._auth_sequence = 0
        self.silent = False  # a server gone silent: takes nothing in (faults.silence)
        self.clock = clock
        self.receive_log: list = []  # one dict per datagram: t, size, sequence, outcome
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
        self._rx = threading.Lock()  # a datagram is read and handled under it: none overtakes another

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

    def _authenticate(self, data: bytes, now: float):
        """(packet bytes, None) for an authenticated datagram that may go on, else (None, outcome)."""
        got = verify(data, self.hmac_key)
        if got is None:
            self.stats.bad_tag += 1
            return None, "bad tag"
        packet_bytes, nonce = got
        if nonce != self._session:
            if nonce in self._sessions_seen:
                self.stats.replays += 1
                return None, "replayed session"
            self._session = nonce
            self._sessions_seen.add(nonce)
            self._auth_sequence = 0
            self.last_sequence = 0
            self.stats.sessions += 1
            self.stats.events.append((now, f"new authenticated session {nonce.hex()[:8]}"))
        sequence = int.from_bytes(packet_bytes[:4], "little")
        if sequence <= self._auth_sequence:
            self.stats.replays += 1
            return None, "replay"
        self._auth_sequence = sequence
        return packet_bytes, None

    def handle(self, data: bytes, peer=None) -> bytes | None:
        """Take one datagram as the RAVEN does; returns the reply bytes when ``replies`` is on
        (None otherwise, and for a datagram of the wrong size)."""
        with self._lock:
            self.stats.received += 1
            now = self.clock()
            record = {"t": now, "size": len(data), "sequence": None, "digest": datagram_digest(data),
                      "peer": None if peer is None else f"{peer[0]}:{peer[1]}", "delta_mm": None}
            size = PACKET_SIZE if self.hmac_key is None else AUTH_SIZE
            if len(data) != size:
                self.stats.rejected_size += 1
                self.stats.events.append((now, f"rejected a {len(data)}-byte datagram"))
                self.receive_log.append({**record, "outcome": "wrong size"})
                return None
            if self.hmac_key is not None:
                data, outcome = self._authenticate(bytes(data), now)
                if data is None:
                    self.receive_log.append({**record, "outcome": outcome})
                    return None
            packet = decode(data)
            record["sequence"] = packet.sequence
            record["delta_mm"] = [increment_mm(packet, 0), increment_mm(packet, 1)]
            record["surgeon_mode"] = packet.surgeon_mode
            self._last_packet = now
            seq, u = self.last_sequence, packet.sequence
            if self.verify_checksum and packet.checksum != checksum(packet):  # upstream's commented-out check
                self.stats.bad_checksum += 1
                outcome = "bad checksum"
            elif u == 0:  # zero sequence: reflect the packet to the sender
                self.stats.reflected += 1
                outcome = "reflect"
            elif u > seq + 1:  # skipped (dropped?) packets: seq jumps, the packet is not applied
                self.stats.gaps += 1
                self.stats.events.append((now, f"skipped (dropped?) packets {seq + 1} - {u - 1}"))
                self.last_sequence = u
                outcome = "gap"
            elif u == seq:
                self.stats.duplicates += 1
                outcome = "duplicate"
            elif u > seq:  # u == seq + 1: the one packet that is applied
                self.last_sequence = u
                outcome = self._apply(packet)
                if outcome == "applied":
                    record["world_mm"] = self._world
            elif seq > 1000 and u < seq - 1000:  # numbering reset, the packet not applied
                self.stats.resets += 1
                self.stats.events.append((now, f"sequence numbering reset from {seq} to {u}"))
                self.last_sequence = u
                outcome = "reset"
            else:
                self.stats.skipped_old += 1
                outcome = "out of sequence"
            self.receive_log.append({**record, "outcome": outcome})
            if not self.replies:
                return None
            return encode_reply(RobotReply(sequence=packet.sequence, last_sequence=self.last_sequence,
                                           pactyp=packet.pactyp, version=packet.version, runlevel=self._runlevel))

    def _apply(self, packet) -> str:
        if self._runlevel in (PEDAL_UP, PEDAL_DN):
            self._set(PEDAL_DN if packet.surgeon_mode == 1 else PEDAL_UP, "surgeon_mode")
        if self._runlevel != PEDAL_DN:
            self.stats.ignored_runlevel += 1
            return "ignored: runlevel"
        self._world = [None, None]
        for arm in (0, 1):
            d_um = (packet.delx[arm], packet.dely[arm], packet.delz[arm])
            if not any(d_um):
                continue
            base_um = base_from_itp(d_um, arm=arm, build=self.build)  # fromITP: rotate, then (int)
            world = self.world_from_base[arm] @ (base_um / 1000.0)
            self._world[arm] = [float(x) for x in world]
            if np.any(base_um):
                self.target.increment(arm, tuple(self._world[arm]))
        self.stats.applied += 1
        return "applied"

    def check_timeout(self) -> None:
        """Disengage if no packet arrived for ``timeout_s`` (called by the serving loop)."""
        with self._lock:
            if self._runlevel == PEDAL_DN and self.clock() - self._last_packet > self.timeout_s:
                self.stats.timeouts += 1
                self._set(PEDAL_UP, f"no packet for {self.timeout_s:g} s: surgeon disengaged")

    def _take(self, data: bytes, peer) -> None:
        """Handle one datagram read from the socket (under ``_rx``), and answer it if asked to."""
        if not self.silent:
            try:
                reply = self.handle(data, peer)
                if reply is not None:
                    self._sock.sendto(reply, peer)
            except Exception as exc:  # never let a bad datagram kill the robot's network loop
                self.stats.events.append((self.clock(), f"error handling a datagram: {exc!r}"))
        with self._handled:
            self._count += 1
            self._handled.notify_all()

    def _read_waiting(self) -> int:
        """Read and handle every datagram already waiting on the socket (under ``_rx``)."""
        n = 0
        while True:
            try:
                ready, _, _ = select.select([self._sock], [], [], 0)
                if not ready:
                    return n
                data, peer = self._sock.recvfrom(4096, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                return n
            except (OSError, ValueError):  # closed
                return n
            self._take(data, peer)
            n += 1

    def drain(self) -> None:
        """Take in, now and in this thread, every datagram waiting (see the module notes: a
        :class:`toolkit.robot.SimClock` calls it whenever simulated time moves)."""
        if self._stop.is_set():
            return
        with self._rx:
            self._read_waiting()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._sock], [], [], 0.02)
            except (OSError, ValueError):
                break
            if ready:
                with self._rx:
                    self._read_waiting()
            self.check_timeout()

    def send_and_wait(self, data: bytes, *, timeout: float = 2.0) -> bytes | None:
        """Send ``data`` to the server from a client socket and wait until it is handled.

        Returns the reply (None without ``replies``, and for a rejected datagram). A test and
        notebook helper.
        """
        with self._handled:
            before = self._count
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
            client.settimeout(timeout)
            client.sendto(data, self.address)
            with self._handled:
                self._handled.wait_for(lambda: self._count > before, timeout=timeout)
            if not self.replies:
                return None
            client.settimeout(0.2)  # handled by now: a reply is already on its way, or none comes
            try:
                reply, _ = client.recvfrom(4096)
                return reply
            except socket.timeout:
                return None


def _bases(world_from_base) -> tuple:
    """(gold, green) world-from-base rotations from None, one pose (4x4 or 3x3) or a pair."""
    if world_from_base is None:
        return (np.eye(3), np.eye(3))
    if isinstance(world_from_base, dict):
        world_from_base = (world_from_base.get(0, np.eye(4)), world_from_base.get(1, np.eye(4)))
    try:
        a = np.asarray(world_from_base, float)
    except (TypeError, ValueError):
        a = None
    if a is not None and a.shape in ((4, 4), (3, 3)):
        pair = (a, a)
    elif a is not None and a.ndim == 3 and a.shape[0] == 2 and a.shape[1:] in ((4, 4), (3, 3)):
        pair = (a[0], a[1])
    else:
        raise ValueError("world_from_base must be a rigid pose (4x4) or rotation (3x3), one for both arms or a "
                         f"(gold, green) pair, got {world_from_base!r}")
    out = []
    for k, R in enumerate(pair):
        R = R[:3, :3]
        if not np.all(np.isfinite(R)) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ValueError(f"world_from_base must be rigid (a rotation, det +1); arm {k} got {R.round(4).tolist()}")
        out.append(R.copy())
    return tuple(out)
