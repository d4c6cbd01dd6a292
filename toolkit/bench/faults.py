"""Faults to prove the hardware cell against: a lossy link, spoofed and replayed datagrams, a
robot that goes silent, a tracker that freezes.

- :class:`UdpFaultProxy` sits on loopback between the cell and the (stand-in) RAVEN and
  loses, delays, jitters, duplicates and reorders datagrams, from a seed.
- :class:`Spoofer` forges well-formed ITP datagrams from another socket (signed with a wrong
  key when it targets an authenticated server); :func:`replay` sends captured datagrams again.
- :func:`silence` makes a stand-in server stop taking datagrams in.
- :class:`FrozenTracker` wraps a tracker and, once frozen, returns its last pose again and
  again, time stamp and all: a camera driver stuck on one buffer.

Every proxy decision is logged in ``proxy.log``.
"""

from __future__ import annotations

import heapq
import select
import socket
import threading
import time

import numpy as np

from ..robot.clock import RealClock
from ..robot.itp import NONCE_SIZE, datagram_digest, encode, packet_from_increment, sign

__all__ = ["UdpFaultProxy", "Spoofer", "replay", "silence", "FrozenTracker"]


def _prob(value, name) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a probability in [0, 1], got {type(value).__name__}") from None
    if not 0.0 <= v <= 1.0:
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
    return v


def _seconds(value, name) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a time [s] >= 0, got {type(value).__name__}") from None
    if not v >= 0.0:
        raise ValueError(f"{name} must be a time [s] >= 0, got {value!r}")
    return v


class UdpFaultProxy:
    """A loopback UDP proxy that damages the link from a client to ``target``.

    Parameters
    ----------
    target : (host, port)
        Where datagrams go on (the RAVEN or its stand-in).
    loss : float
        Probability that a datagram is dropped.
    delay_s, jitter_s : float
        Each datagram is held ``delay_s`` plus a uniform ``[0, jitter_s]`` before it goes on
        (so jitter alone also reorders datagrams that follow closely).
    duplicate : float
        Probability that a datagram is sent twice.
    reorder : float
        Probability that a datagram is held back until the next one has gone (the two swap
        places, however long the next one takes to come).
    seed : int
    clock : RealClock or SimClock
        Delays count on this clock (the cell's).

    The proxy listens on ``proxy.address``: point the cell there. ``proxy.log`` has one record
    per datagram (``t``, ``digest``, ``fate``); ``proxy.captured`` keeps every datagram in,
    for :func:`replay`.

    Examples
    --------
    >>> from toolkit.bench import ItpServer
    >>> class Arm:
    ...     def increment(self, arm, delta_mm): pass
    ...     def hold(self): pass
    >>> with ItpServer(Arm(), port=0) as server, UdpFaultProxy(server.address, loss=1.0, seed=0) as proxy:
    ...     with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
    ...         _ = s.sendto(encode(packet_from_increment(1, (0.1, 0, 0))), proxy.address)
    ...     proxy.wait_idle()
    ...     [r["fate"] for r in proxy.log], len(server.receive_log)
    (['dropped'], 0)
    """

    def __init__(self, target, *, loss: float = 0.0, delay_s: float = 0.0, jitter_s: float = 0.0,
                 duplicate: float = 0.0, reorder: float = 0.0, seed: int = 0, clock=None, host: str = "127.0.0.1"):
        try:
            self.target = (str(target[0]), int(target[1]))
        except (TypeError, ValueError, IndexError):
            raise TypeError(f"target must be (host, port), got {target!r}") from None
        self.loss = _prob(loss, "loss")
        self.duplicate = _prob(duplicate, "duplicate")
        self.reorder = _prob(reorder, "reorder")
        self.delay_s = _seconds(delay_s, "delay_s")
        self.jitter_s = _seconds(jitter_s, "jitter_s")
        self.rng = np.random.default_rng(seed)
        self.clock = RealClock() if clock is None else clock
        self.log: list = []
        self.captured: list = []
        self._held = None  # a datagram held back for reordering
        self._queue: list = []  # (release time, n, data)
        self._n = 0
        self._lock = threading.Lock()
        self._in = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._in.bind((host, 0))
        self._in.settimeout(0.001)
        self._out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._stop = threading.Event()
        self._thread = None
        self._rx = threading.Lock()  # a datagram is read and taken under it: none overtakes another
        self._simulated = callable(getattr(self.clock, "attach", None))
        if self._simulated:
            self.clock.attach(self)  # simulated time: send on what is due whenever the clock moves

    @property
    def address(self) -> tuple[str, int]:
        return self._in.getsockname()

    @property
    def sender(self) -> tuple[str, int]:
        """The address datagrams reach the target from (after the first has gone)."""
        return self._out.getsockname()

    def start(self) -> "UdpFaultProxy":
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="udp-fault-proxy", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if callable(getattr(self.clock, "detach", None)):
            self.clock.detach(self)
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._in.close()
        self._out.close()

    def drain(self) -> None:
        """Take in what has arrived, and send on every datagram due by now (the clock's)."""
        with self._rx:
            while True:
                try:
                    ready, _, _ = select.select([self._in], [], [], 0)
                    if not ready:
                        break
                    data, _ = self._in.recvfrom(4096, socket.MSG_DONTWAIT)
                except (BlockingIOError, socket.timeout, OSError, ValueError):
                    break
                self._take(data)
            self._release()

    def __enter__(self) -> "UdpFaultProxy":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _schedule(self, data: bytes, now: float) -> float:
        hold = self.delay_s + (self.rng.uniform(0.0, self.jitter_s) if self.jitter_s > 0 else 0.0)
        self._n += 1
        heapq.heappush(self._queue, (now + hold, self._n, data))
        return now + hold

    def _take(self, data: bytes) -> None:
        now = self.clock.now()
        with self._lock:
            self.captured.append(data)
            record = {"t": now, "digest": datagram_digest(data)}
            if self.rng.random() < self.loss:
                self.log.append({**record, "fate": "dropped"})
                return
            copies = 2 if self.rng.random() < self.duplicate else 1
            if self._held is None and self.rng.random() < self.reorder:
                self._held = data
                self.log.append({**record, "fate": "held back"})
                return
            for _ in range(copies):
                release = self._schedule(data, now)
            self.log.append({**record, "fate": "duplicated" if copies == 2 else "forwarded"})
            if self._held is not None:  # the held one goes right after this one: the two swap places
                self._n += 1
                heapq.heappush(self._queue, (release, self._n, self._held))
                self._held = None

    def _release(self) -> None:
        now = self.clock.now()
        while True:
            with self._lock:
                if not self._queue or self._queue[0][0] > now:
                    return
                _, _, data = heapq.heappop(self._queue)
            try:
                self._out.sendto(data, self.target)
            except OSError:
                return

    def _run(self) -> None:
        if self._simulated:  # on a simulated clock the clock's moves drive the link: in order, in its time
            self._stop.wait()
            return
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._in], [], [], 0.001)
            except (OSError, ValueError):
                break
            with self._rx:
                if ready:
                    try:
                        data, _ = self._in.recvfrom(4096, socket.MSG_DONTWAIT)
                        self._take(data)
                    except (BlockingIOError, socket.timeout):
                        pass
                    except OSError:
                        break
                self._release()

    def pending(self) -> int:
        """Datagrams waiting to go on (delayed or held back)."""
        with self._lock:
            return len(self._queue) + (self._held is not None)

    def flush_held(self) -> None:
        """Send on a datagram still held back for reordering (nothing came after it)."""
        with self._lock:
            if self._held is not None:
                self._n += 1
                heapq.heappush(self._queue, (self.clock.now(), self._n, self._held))
                self._held = None

    def wait_idle(self, timeout: float = 2.0) -> None:
        """Wait until every datagram sent to the proxy so far has been taken in, and every
        delayed one has gone on (``timeout`` in real time; on a simulated clock, its time is let
        run on meanwhile). On the real clock, a datagram still in the socket's buffer, not yet
        read by the proxy's thread (a loaded machine may keep it waiting), is taken in here; on
        a simulated one, the clock's moves take it in, at their time."""
        end = time.monotonic() + timeout
        simulated = callable(getattr(self.clock, "attach", None))
        while time.monotonic() < end:
            if not simulated:
                self.drain()
            with self._lock:
                if not self._queue:
                    break
            if simulated:  # simulated time stands still unless something waits: let it run on
                self.clock.sleep(0.005)
            time.sleep(0.001)
        time.sleep(0.005)  # and the server has taken it


class Spoofer:
    """Forges ITP datagrams to ``address`` from a socket of its own.

    ``hmac_key`` is what the attacker signs with (a guess: anything but the cell's key), for an
    authenticated server; without it the datagrams are plain 124-byte ITP.
    """

    def __init__(self, address, *, hmac_key=None, seed: int = 0):
        self.address = (str(address[0]), int(address[1]))
        self.hmac_key = hmac_key
        self.rng = np.random.default_rng(seed)
        self.sent: list = []

    def send(self, n: int, *, first_sequence: int = 1, delta_mm: float = 0.5) -> list:
        """Send ``n`` forged packets with sequences from ``first_sequence`` and random
        increments up to ``delta_mm``; returns their bytes."""
        out = []
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for k in range(int(n)):
                d = self.rng.uniform(-delta_mm, delta_mm, 3)
                data = encode(packet_from_increment(first_sequence + k, d, surgeon_mode=1))
                if self.hmac_key is not None:
                    data = sign(data, self.hmac_key, self.rng.bytes(NONCE_SIZE))
                s.sendto(data, self.address)
                out.append(data)
        self.sent.extend(out)
        return out


def replay(datagrams, address, *, gap_s: float = 0.0) -> int:
    """Send captured ``datagrams`` to ``address`` again, ``gap_s`` apart; returns how many."""
    address = (str(address[0]), int(address[1]))
    n = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for data in datagrams:
            s.sendto(bytes(data), address)
            n += 1
            if gap_s > 0:
                time.sleep(gap_s)
    return n


def silence(server, silent: bool = True) -> None:
    """Make a stand-in :class:`toolkit.bench.ItpServer` stop (or resume) taking datagrams in:
    a RAVEN whose network layer hung."""
    if not hasattr(server, "silent"):
        raise TypeError(f"server must be an ItpServer, got {type(server).__name__}")
    server.silent = bool(silent)


class FrozenTracker:
    """A tracker that freezes: after :meth:`freeze` (or once ``clock.now() >= freeze_at_s``)
    ``measure()`` returns the last pose again, with its old time stamp. Everything else passes
    through to the wrapped tracker."""

    def __init__(self, tracker, *, freeze_at_s: float | None = None, clock=None):
        self._tracker = tracker
        self.freeze_at_s = freeze_at_s
        self.clock = clock
        self.frozen_at: float | None = None
        self._last = None

    def freeze(self) -> None:
        if self.frozen_at is None:
            self.frozen_at = self.clock.now() if self.clock is not None else time.monotonic()

    @property
    def frozen(self) -> bool:
        if self.frozen_at is None and self.freeze_at_s is not None and self.clock is not None \
                and self.clock.now() >= self.freeze_at_s:
            self.freeze()
        return self.frozen_at is not None

    def measure(self):
        if self.frozen and self._last is not None:
            return self._last
        self._last = self._tracker.measure()
        return self._last

    def reset(self, *args, **kwargs):
        if not self.frozen:
            return self._tracker.reset(*args, **kwargs)
        return None

    def __getattr__(self, name):
        return getattr(self._tracker, name)
