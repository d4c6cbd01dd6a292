"""The RAVEN ITP codec and the UDP server's rules (sequence, timeout, runlevel)."""

import struct
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from toolkit.bench import ItpServer
from toolkit.robot.itp import (
    E_STOP,
    PACKET_SIZE,
    PEDAL_DN,
    PEDAL_UP,
    REPLY_SIZE,
    ItpPacket,
    RobotReply,
    checksum,
    decode,
    decode_reply,
    encode,
    encode_reply,
    increment_mm,
    packet_from_increment,
    with_checksum,
)

i32 = st.integers(-(2**31), 2**31 - 1)
u32 = st.integers(0, 2**32 - 1)
f64 = st.floats(allow_nan=False)
pairs_i = st.tuples(i32, i32)
pairs_f = st.tuples(f64, f64)


# ------------------------------------------------------------------ codec


def test_sizes_and_defaults():
    assert PACKET_SIZE == 124 and REPLY_SIZE == 52
    p = ItpPacket()
    assert p.Qw == (1.0, 1.0) and p.Qx == (0.0, 0.0) and p.delx == (0, 0) and p.sequence == 0
    assert len(encode(p)) == 124


def test_byte_layout_matches_the_u_struct():
    p = ItpPacket(sequence=1, pactyp=2, version=3, delx=(4, 5), dely=(6, 7), delz=(8, 9), Qx=(0.5, 0.25),
                  Qy=(1.5, 2.5), Qz=(3.5, 4.5), Qw=(5.5, 6.5), buttonstate=(10, 11), grasp=(-32768, 32767),
                  surgeon_mode=1, checksum=-12)
    b = encode(p)
    assert struct.unpack_from("<3I", b, 0) == (1, 2, 3)
    assert struct.unpack_from("<6i", b, 12) == (4, 5, 6, 7, 8, 9)  # delx[2], dely[2], delz[2]
    assert struct.unpack_from("<8d", b, 36) == (0.5, 0.25, 1.5, 2.5, 3.5, 4.5, 5.5, 6.5)  # Qx, Qy, Qz, Qw
    assert struct.unpack_from("<2i2iii", b, 100) == (10, 11, -32768, 32767, 1, -12)
    assert struct.unpack("<3I6i8d2i2iii", b) == struct.unpack_from("<3I6i8d2i2iii", b)


@given(sequence=u32, pactyp=u32, version=u32, delx=pairs_i, dely=pairs_i, delz=pairs_i, qx=pairs_f, qy=pairs_f,
       qz=pairs_f, qw=pairs_f, buttons=pairs_i, grasp=pairs_i, mode=i32, check=i32)
def test_round_trip(sequence, pactyp, version, delx, dely, delz, qx, qy, qz, qw, buttons, grasp, mode, check):
    p = ItpPacket(sequence, pactyp, version, delx, dely, delz, qx, qy, qz, qw, buttons, grasp, mode, check)
    data = encode(p)
    assert len(data) == 124
    assert decode(data) == p
    assert encode(decode(data)) == data


@pytest.mark.parametrize("size", [0, 1, 123, 125, 200])
def test_decode_rejects_wrong_size(size):
    with pytest.raises(ValueError, match=f"data must be 124 bytes .*got {size}"):
        decode(bytes(size))


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"sequence": -1}, ValueError, r"sequence must be in \[0, 4294967295\]"),
        ({"delx": (2**31, 0)}, ValueError, r"delx\[0\] must be in"),
        ({"delx": (1, 2, 3)}, ValueError, "delx must be a pair"),
        ({"Qw": ("a", 1.0)}, TypeError, r"Qw\[0\] must be a number"),
        ({"surgeon_mode": 1.5}, TypeError, "surgeon_mode must be an int"),
    ],
)
def test_packet_validates_fields(kwargs, error, message):
    with pytest.raises(error, match=message):
        ItpPacket(**kwargs)


def test_checksum_is_the_upstream_int32_sum():
    p = ItpPacket(sequence=10, delx=(1, 2), dely=(3, 4), delz=(5, 6), buttonstate=(7, 8), surgeon_mode=1,
                  grasp=(1000, 1000))  # grasp is not part of the sum
    assert checksum(p) == 1 + 1 + 2 + 3 + 4 + 5 + 6 + 7 + 8 + 10
    big = ItpPacket(sequence=2**32 - 1, delx=(2**31 - 1, 2**31 - 1))
    assert checksum(big) == ((2**32 - 1 + 2 * (2**31 - 1) + 2**31) % 2**32) - 2**31  # wraps like C int
    assert with_checksum(p).checksum == checksum(p)


def test_microns_convert_to_millimetres_only_here():
    p = packet_from_increment(3, (0.25, -1.0, 0.001), arm=1)
    assert p.delx == (0, 250) and p.dely == (0, -1000) and p.delz == (0, 1)
    assert increment_mm(p, 1) == (0.25, -1.0, 0.001) and increment_mm(p, 0) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="arm must be 0 .gold. or 1 .green."):
        increment_mm(p, 2)


def test_reply_round_trip():
    r = RobotReply(5, 4, 1, 2, (1, -1), (2, -2), (3, -3), PEDAL_DN, 0b101, 9)
    assert len(encode_reply(r)) == 52 and decode_reply(encode_reply(r)) == r


# ------------------------------------------------------------------ server


# upstream mapping.cpp, default build, rows as written in tf::Matrix3x3(r11, r12, r13, r21, ...):
# the gold arm's increment in its base frame is ITP2Gold @ d
UPSTREAM_ITP2GOLD = np.array([[0, 0, -1], [-1, 0, 0], [0, 1, 0]], float)


def on_gold(d_mm):
    """What a default-build RAVEN hands the gold arm (base frame at the world's) for ITP ``d_mm``."""
    return (0, tuple(float(x) for x in UPSTREAM_ITP2GOLD @ np.asarray(d_mm, float)))


class FakeArm:
    def __init__(self):
        self.moves = []
        self.holds = 0

    def increment(self, arm, delta_mm):
        self.moves.append((arm, delta_mm))

    def hold(self):
        self.holds += 1


@pytest.fixture
def server():
    arm = FakeArm()
    srv = ItpServer(arm, port=0, timeout_s=0.3, replies=True).start()  # a NET_SEND build: replies to read
    yield srv
    srv.stop()


def send(srv, packet):
    reply = srv.send_and_wait(encode(packet))
    return None if reply is None else decode_reply(reply)


def test_server_applies_increments_in_pedal_down(server):
    reply = send(server, packet_from_increment(1, (1.0, 2.0, -0.5)))
    assert server.target.moves == [on_gold((1.0, 2.0, -0.5))]
    assert reply.runlevel == PEDAL_DN and reply.last_sequence == 1 and reply.sequence == 1
    assert server.target.holds == 1  # engaging reset the commanded pose


def test_server_follows_the_ravens_sequence_rules(server):
    """network_layer.cpp: only seq + 1 is applied; a gap moves seq without applying; duplicates
    and older packets are ignored; seq 0 is reflected."""
    outcomes = lambda: [r["outcome"] for r in server.receive_log]  # noqa: E731
    send(server, packet_from_increment(1, (1.0, 0, 0)))   # seq 0 -> 1: applied
    send(server, packet_from_increment(3, (2.0, 0, 0)))   # 2 was lost: the gap is logged, 3 is NOT applied
    send(server, packet_from_increment(3, (3.0, 0, 0)))   # duplicate
    send(server, packet_from_increment(2, (4.0, 0, 0)))   # older: out of sequence (a late or replayed packet)
    send(server, packet_from_increment(4, (0, 1.0, 0)))   # seq + 1: applied
    assert server.target.moves == [on_gold((1.0, 0, 0)), on_gold((0, 1.0, 0))]  # every loss costs two packets
    assert outcomes() == ["applied", "gap", "duplicate", "out of sequence", "applied"]
    assert (server.stats.gaps, server.stats.duplicates, server.stats.skipped_old, server.stats.applied) == (1, 1, 1, 2)
    assert any("skipped (dropped?) packets 2 - 2" in text for _, text in server.stats.events)
    reflect = send(server, ItpPacket(sequence=0))
    assert reflect.last_sequence == 4 and server.stats.reflected == 1 and outcomes()[-1] == "reflect"


def test_server_resets_the_numbering_after_a_restart(server):
    send(server, packet_from_increment(1, (1.0, 0, 0)))
    send(server, packet_from_increment(1500, (1.0, 0, 0)))  # a gap: seq = 1500, not applied
    send(server, packet_from_increment(600, (1.0, 0, 0)))   # older, but not by more than 1000: ignored
    send(server, packet_from_increment(1, (1.0, 0, 0)))     # seq > 1000 and 1 < seq - 1000: reset to 1, not applied
    send(server, packet_from_increment(2, (0, 0, 1.0)))     # seq + 1 again: applied
    assert [r["outcome"] for r in server.receive_log] == ["applied", "gap", "out of sequence", "reset", "applied"]
    assert server.target.moves == [on_gold((1.0, 0, 0)), on_gold((0, 0, 1.0))] and server.stats.resets == 1
    assert server.last_sequence == 2


def test_a_stock_server_never_replies():
    arm = FakeArm()
    with ItpServer(arm, port=0) as srv:  # NET_SEND is off by default, as upstream
        assert srv.send_and_wait(encode(packet_from_increment(1, (1.0, 0, 0)))) is None
        assert srv.send_and_wait(encode(ItpPacket(sequence=0))) is None
        assert arm.moves == [on_gold((1.0, 0, 0))] and len(srv.receive_log) == 2


def test_the_receive_log_holds_every_datagram(server):
    sent = [packet_from_increment(k, (0.1, 0, 0)) for k in (1, 2, 2, 5, 6, 3)]
    for pk in sent:
        send(server, pk)
    server.send_and_wait(b"\x01" * 7)
    log = server.receive_log
    assert [r["sequence"] for r in log] == [1, 2, 2, 5, 6, 3, None] and log[-1]["outcome"] == "wrong size"
    assert sum(r["outcome"] == "applied" for r in log) == server.stats.applied == 3


def test_server_moves_only_when_engaged(server):
    send(server, packet_from_increment(1, (1.0, 0, 0), surgeon_mode=0))  # pedal up
    assert server.target.moves == [] and server.runlevel == PEDAL_UP
    server.set_runlevel(E_STOP)
    send(server, packet_from_increment(2, (1.0, 0, 0)))
    assert server.target.moves == [] and server.runlevel == E_STOP
    assert server.stats.ignored_runlevel == 2


def test_server_disengages_after_silence(server):
    send(server, packet_from_increment(1, (1.0, 0, 0)))
    assert server.runlevel == PEDAL_DN
    deadline = time.monotonic() + 3.0
    while server.runlevel == PEDAL_DN and time.monotonic() < deadline:
        time.sleep(0.05)
    assert server.runlevel == PEDAL_UP and server.stats.timeouts == 1
    assert any("surgeon disengaged" in text for _, text in server.stats.events)


def test_server_rejects_wrong_size_and_survives(server):
    assert server.send_and_wait(b"\x00" * 50) is None
    assert server.stats.rejected_size == 1
    send(server, packet_from_increment(1, (1.0, 0, 0)))  # still serving
    assert server.target.moves


def test_server_checksum_verification_is_optional():
    arm = FakeArm()
    with ItpServer(arm, port=0, verify_checksum=True) as srv:
        bad = ItpPacket(sequence=1, delx=(1000, 0), surgeon_mode=1, checksum=12345)
        srv.send_and_wait(encode(bad))
        assert arm.moves == [] and srv.stats.bad_checksum == 1
        srv.send_and_wait(encode(with_checksum(ItpPacket(sequence=1, delx=(1000, 0), surgeon_mode=1))))
        assert arm.moves == [on_gold((1.0, 0, 0))]


def test_server_listens_only_on_loopback():
    with pytest.raises(ValueError, match="host must be a loopback address"):
        ItpServer(FakeArm(), host="0.0.0.0", port=0)
    with pytest.raises(TypeError, match="target must have a callable increment"):
        ItpServer(object(), port=0)
