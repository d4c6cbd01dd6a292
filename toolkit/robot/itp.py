"""The RAVEN II network command path: ITP (interoperable telesurgery protocol) packets over UDP.

A master sends ``u_struct`` packets to the robot's port 36000. Each packs, little-endian, into
124 bytes as ``<3I6i8d2i2iii``:

- ``sequence``, ``pactyp`` and ``version`` (uint32);
- ``delx[2]``, ``dely[2]`` and ``delz[2]``: int32 position increments in microns;
- ``Qx[2]``, ``Qy[2]``, ``Qz[2]`` and ``Qw[2]``: float64 quaternion increments;
- ``buttonstate[2]`` and ``grasp[2]`` (int32);
- ``surgeon_mode`` and ``checksum`` (int32).

Index 0 is the gold arm and index 1 the green arm. The robot answers with a 52-byte
``v_struct`` (``<4I6iiIi``): ``sequence``, ``last_sequence``, ``pactyp``, ``version``,
``fx[2]``, ``fy[2]``, ``fz[2]``, ``runlevel``, ``jointflags`` and ``checksum``.

Microns are the protocol's unit; everything else in the toolkit is in millimetres, and the
conversion happens only here (:func:`increment_mm`, :func:`packet_from_increment`).

**Authenticated datagrams** (beyond upstream, off by default): :func:`sign` appends a 16-byte
session nonce and an HMAC-SHA256 tag over nonce and packet (124 + 16 + 32 = 172 bytes);
:func:`verify` checks the tag in constant time. A stock RAVEN rejects a 172-byte datagram as
the wrong size, so both ends must be built for it.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
from dataclasses import dataclass, fields

__all__ = [
    "ItpPacket", "RobotReply", "encode", "decode", "encode_reply", "decode_reply", "checksum",
    "with_checksum", "increment_mm", "packet_from_increment", "PACKET_FORMAT", "PACKET_SIZE",
    "REPLY_FORMAT", "REPLY_SIZE", "E_STOP", "INIT", "PEDAL_UP", "PEDAL_DN", "RAVEN_PORT",
    "sign", "verify", "datagram_digest", "NONCE_SIZE", "TAG_SIZE", "AUTH_SIZE",
]

PACKET_FORMAT = "<3I6i8d2i2iii"
PACKET_SIZE = struct.calcsize(PACKET_FORMAT)  # 124
REPLY_FORMAT = "<4I6iiIi"
REPLY_SIZE = struct.calcsize(REPLY_FORMAT)  # 52
RAVEN_PORT = 36000
E_STOP, INIT, PEDAL_UP, PEDAL_DN = 0, 1, 2, 3  # runlevels
NONCE_SIZE = 16
TAG_SIZE = 32
AUTH_SIZE = PACKET_SIZE + NONCE_SIZE + TAG_SIZE  # 172

_INT32 = (-(2**31), 2**31 - 1)
_UINT32 = (0, 2**32 - 1)


def _wrap32(v: int) -> int:
    """Two's-complement 32-bit signed wrap-around (the C int arithmetic of the checksum)."""
    return ((v + 2**31) % 2**32) - 2**31


@dataclass(frozen=True)
class ItpPacket:
    """A RAVEN ``u_struct`` command packet; every field defaults to zero (Qw to the identity).

    Examples
    --------
    >>> p = ItpPacket(sequence=7, delx=(100, 0), surgeon_mode=1)
    >>> decode(encode(p)) == p, len(encode(p))
    (True, 124)
    """

    sequence: int = 0
    pactyp: int = 0
    version: int = 0
    delx: tuple = (0, 0)
    dely: tuple = (0, 0)
    delz: tuple = (0, 0)
    Qx: tuple = (0.0, 0.0)
    Qy: tuple = (0.0, 0.0)
    Qz: tuple = (0.0, 0.0)
    Qw: tuple = (1.0, 1.0)
    buttonstate: tuple = (0, 0)
    grasp: tuple = (0, 0)
    surgeon_mode: int = 0
    checksum: int = 0

    def __post_init__(self):
        for name in ("sequence", "pactyp", "version"):
            object.__setattr__(self, name, _int(getattr(self, name), name, _UINT32))
        for name in ("delx", "dely", "delz", "buttonstate", "grasp"):
            object.__setattr__(self, name, _pair(getattr(self, name), name, int))
        for name in ("Qx", "Qy", "Qz", "Qw"):
            object.__setattr__(self, name, _pair(getattr(self, name), name, float))
        for name in ("surgeon_mode", "checksum"):
            object.__setattr__(self, name, _int(getattr(self, name), name, _INT32))


def _int(value, name, bounds) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    if not bounds[0] <= value <= bounds[1]:
        raise ValueError(f"{name} must be in [{bounds[0]}, {bounds[1]}], got {value}")
    return value


def _pair(value, name, kind) -> tuple:
    try:
        a, b = value
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (gold arm, green arm), got {value!r}") from None
    if kind is int:
        return (_int(a, f"{name}[0]", _INT32), _int(b, f"{name}[1]", _INT32))
    for v, i in ((a, 0), (b, 1)):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise TypeError(f"{name}[{i}] must be a number, got {type(v).__name__}")
    return (float(a), float(b))


def _flat(packet: ItpPacket) -> list:
    out = []
    for f in fields(packet):
        v = getattr(packet, f.name)
        out.extend(v if isinstance(v, tuple) else (v,))
    return out


def encode(packet: ItpPacket) -> bytes:
    """The packet's 124 bytes, laid out as ``<3I6i8d2i2iii``."""
    if not isinstance(packet, ItpPacket):
        raise TypeError(f"packet must be an ItpPacket, got {type(packet).__name__}")
    return struct.pack(PACKET_FORMAT, *_flat(packet))


def decode(data: bytes) -> ItpPacket:
    """An :class:`ItpPacket` from exactly 124 bytes; ValueError on any other size."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise TypeError(f"data must be bytes, got {type(data).__name__}")
    if len(data) != PACKET_SIZE:
        raise ValueError(f"data must be {PACKET_SIZE} bytes (an ITP u_struct), got {len(data)}")
    v = struct.unpack(PACKET_FORMAT, bytes(data))
    return ItpPacket(v[0], v[1], v[2], (v[3], v[4]), (v[5], v[6]), (v[7], v[8]), (v[9], v[10]), (v[11], v[12]),
                     (v[13], v[14]), (v[15], v[16]), (v[17], v[18]), (v[19], v[20]), v[21], v[22])


def checksum(packet: ItpPacket) -> int:
    """The upstream ``UDPChecksum``: the int32 sum of surgeon_mode, both arms' del{x,y,z},
    both buttonstates and the sequence."""
    total = packet.surgeon_mode + sum(packet.delx) + sum(packet.dely) + sum(packet.delz)
    total += sum(packet.buttonstate) + packet.sequence
    return _wrap32(total)


def with_checksum(packet: ItpPacket) -> ItpPacket:
    """The same packet with its checksum field filled in."""
    from dataclasses import replace

    return replace(packet, checksum=checksum(packet))


def increment_mm(packet: ItpPacket, arm: int = 0) -> tuple[float, float, float]:
    """One arm's position increment in millimetres (the packet carries microns)."""
    if arm not in (0, 1):
        raise ValueError(f"arm must be 0 (gold) or 1 (green), got {arm!r}")
    return (packet.delx[arm] / 1000.0, packet.dely[arm] / 1000.0, packet.delz[arm] / 1000.0)


def packet_from_increment(sequence: int, delta_mm, *, arm: int = 0, surgeon_mode: int = 1) -> ItpPacket:
    """A packet moving one arm by ``delta_mm`` (rounded to whole microns), with its checksum."""
    if arm not in (0, 1):
        raise ValueError(f"arm must be 0 (gold) or 1 (green), got {arm!r}")
    try:
        dx, dy, dz = (int(round(float(d) * 1000.0)) for d in delta_mm)
    except (TypeError, ValueError):
        raise ValueError(f"delta_mm must be three numbers [mm], got {delta_mm!r}") from None

    def pair(v):
        return (v, 0) if arm == 0 else (0, v)

    return with_checksum(ItpPacket(sequence=sequence, delx=pair(dx), dely=pair(dy), delz=pair(dz),
                                   surgeon_mode=surgeon_mode))


@dataclass(frozen=True)
class RobotReply:
    """The robot's ``v_struct`` answer."""

    sequence: int = 0
    last_sequence: int = 0
    pactyp: int = 0
    version: int = 0
    fx: tuple = (0, 0)
    fy: tuple = (0, 0)
    fz: tuple = (0, 0)
    runlevel: int = 0
    jointflags: int = 0
    checksum: int = 0


def encode_reply(reply: RobotReply) -> bytes:
    """The reply's 52 bytes (``<4I6iiIi``)."""
    return struct.pack(REPLY_FORMAT, reply.sequence, reply.last_sequence, reply.pactyp, reply.version,
                       *reply.fx, *reply.fy, *reply.fz, reply.runlevel, reply.jointflags, reply.checksum)


def decode_reply(data: bytes) -> RobotReply:
    """A :class:`RobotReply` from exactly 52 bytes."""
    if len(data) != REPLY_SIZE:
        raise ValueError(f"data must be {REPLY_SIZE} bytes (an ITP v_struct), got {len(data)}")
    v = struct.unpack(REPLY_FORMAT, bytes(data))
    return RobotReply(v[0], v[1], v[2], v[3], (v[4], v[5]), (v[6], v[7]), (v[8], v[9]), v[10], v[11], v[12])


def _key(key) -> bytes:
    if isinstance(key, str):
        key = key.encode("utf-8")
    if not isinstance(key, (bytes, bytearray)) or len(key) < 16:
        raise ValueError(f"hmac_key must be at least 16 bytes (or a str of them), got {type(key).__name__} "
                         f"of length {len(key) if hasattr(key, '__len__') else '?'}")
    return bytes(key)


def sign(packet_bytes: bytes, key, nonce: bytes) -> bytes:
    """An authenticated datagram: ``packet || nonce || HMAC-SHA256(key, nonce || packet)``.

    Examples
    --------
    >>> data = sign(encode(ItpPacket(sequence=1)), b"k" * 32, b"n" * 16)
    >>> len(data), verify(data, b"k" * 32)[1] == b"n" * 16, verify(data, b"x" * 32)
    (172, True, None)
    """
    if len(packet_bytes) != PACKET_SIZE:
        raise ValueError(f"packet_bytes must be {PACKET_SIZE} bytes, got {len(packet_bytes)}")
    if not isinstance(nonce, (bytes, bytearray)) or len(nonce) != NONCE_SIZE:
        raise ValueError(f"nonce must be {NONCE_SIZE} bytes, got {nonce!r}")
    tag = hmac.new(_key(key), bytes(nonce) + bytes(packet_bytes), hashlib.sha256).digest()
    return bytes(packet_bytes) + bytes(nonce) + tag


def verify(data: bytes, key) -> tuple[bytes, bytes] | None:
    """``(packet bytes, nonce)`` of an authenticated datagram whose tag is right, else None
    (wrong size, altered, or signed with another key). ValueError for a key under 16 bytes."""
    key = _key(key)
    if len(data) != AUTH_SIZE:
        return None
    packet, nonce, tag = data[:PACKET_SIZE], data[PACKET_SIZE:PACKET_SIZE + NONCE_SIZE], data[-TAG_SIZE:]
    good = hmac.new(key, bytes(nonce) + bytes(packet), hashlib.sha256).digest()
    return (bytes(packet), bytes(nonce)) if hmac.compare_digest(good, bytes(tag)) else None


def datagram_digest(data: bytes) -> str:
    """A datagram's identity in the logs: the first 16 hex digits of its SHA-256. The cell's
    command log and the server's receive log both record it, so each can be checked against
    the other."""
    return hashlib.sha256(bytes(data)).hexdigest()[:16]
