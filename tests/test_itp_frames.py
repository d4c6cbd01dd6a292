"""The RAVEN's ITP frames (upstream mapping.cpp and local_io.cpp), the cell's registration, the
check that the arm follows the commands, and the stand-in link's timing on a simulated clock.

The expected mappings are written here from upstream's source, not from the toolkit's: the
default build's two matrices as ``tf::Matrix3x3`` lists them, and ``ORIENTATION_V``'s shared
matrix followed by a rotation of +25 degrees (gold) or -25 degrees (green) about z, then C's
``(int)`` cast towards zero. The judge of motion is the point arm's own position."""

import json
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolkit.robot import (ItpRegistration, MotionRefused, NotRegistered, RegistrationFailed,
                           fit_registration, register_itp)
from toolkit.robot.itp import ItpPacket, encode
from toolkit.robot.mapping import base_from_itp, itp_to_base
from toolkit.bench.standin import BENCH_WORLD_FROM_BASE
from toolkit.bench import ItpServer, PointArm, PointBench

# mapping.cpp, rows as written in tf::Matrix3x3(r11, r12, r13, r21, ...)
GOLD = np.array([[0, 0, -1], [-1, 0, 0], [0, 1, 0]], float)
GREEN = np.array([[0, 0, -1], [1, 0, 0], [0, -1, 0]], float)
V = np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], float)


def rz(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


UPSTREAM = {(0, "default"): GOLD, (1, "default"): GREEN, (0, "orientation_v"): rz(25.0) @ V,
            (1, "orientation_v"): rz(-25.0) @ V}


@pytest.mark.parametrize("arm,build", sorted(UPSTREAM))
def test_the_rotation_is_upstreams(arm, build):
    np.testing.assert_allclose(itp_to_base(arm, build), UPSTREAM[arm, build], atol=1e-6)  # float32 angle upstream


@settings(max_examples=300, deadline=None)
@given(st.tuples(*[st.integers(-60000, 60000)] * 3), st.sampled_from(sorted(UPSTREAM)))
def test_an_increment_is_rotated_then_cut_towards_zero(d, arm_build):
    arm, build = arm_build
    exact = UPSTREAM[arm_build] @ np.asarray(d, float)
    got = base_from_itp(d, arm=arm, build=build)
    assert got.dtype.kind == "i"
    # where float32 and double angles may disagree: upstream's float32 25 degrees moves each matrix
    # entry by up to 3e-8, so a product by up to 3e-8 times the increment's size (0.0016 at 53 mm)
    near_integer = np.abs(exact - np.round(exact)) < 1e-3 + 4e-8 * np.abs(np.asarray(d, float)).sum()
    assert np.all((got == np.trunc(exact)) | near_integer)
    assert np.all(np.abs(got) <= np.abs(exact) + 1e-3)  # towards zero, never away


def test_hand_checked_increments():
    assert base_from_itp((1000, 0, 0), arm=0).tolist() == [0, -1000, 0]  # gold: ITP x is base -y
    assert base_from_itp((1000, 0, 0), arm=1).tolist() == [0, 1000, 0]  # green: ITP x is base +y
    assert base_from_itp((0, 0, 1000), arm=1, build="orientation_v").tolist() == [-906, 422, 0]
    assert base_from_itp((0, 0, 1000), arm=0, build="orientation_v").tolist() == [-906, -422, 0]
    assert base_from_itp((0, 0, 3), arm=1, build="orientation_v").tolist() == [-2, 1, 0]  # 2.72, 1.27: cut
    with pytest.raises(ValueError, match="whole microns"):
        base_from_itp((0.5, 0, 0))
    with pytest.raises(ValueError, match="build must be one of"):
        itp_to_base(0, "ORIENTATION_V")


class Arm:
    def __init__(self):
        self.moves = []

    def increment(self, arm, delta_mm):
        self.moves.append((arm, np.asarray(delta_mm)))

    def hold(self):
        pass


def test_the_stand_in_moves_each_arm_in_its_own_base_frame():
    """local_io.cpp: each arm's delx/dely/delz through fromITP, then into the world where its base stands."""
    gold_base, green_base = rz(90.0), rz(-30.0)
    arm = Arm()
    with ItpServer(arm, port=0, world_from_base=(gold_base, green_base)) as server:
        packet = ItpPacket(sequence=1, delx=(1000, 1000), dely=(0, 0), delz=(0, 500), surgeon_mode=1)
        server.send_and_wait(encode(packet))
    (a0, w0), (a1, w1) = arm.moves
    assert (a0, a1) == (0, 1)
    np.testing.assert_allclose(w0, gold_base @ GOLD @ [1.0, 0.0, 0.0], atol=1e-12)  # = (1, 0, 0)
    np.testing.assert_allclose(w1, green_base @ GREEN @ [1.0, 0.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(w0, [1.0, 0.0, 0.0], atol=1e-12)
    assert server.receive_log[0]["world_mm"][0] == pytest.approx([1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="world_from_base must be rigid"):
        ItpServer(Arm(), port=0, world_from_base=np.diag([1.0, 1.0, -1.0]))


def test_orientation_v_truncation_loses_microns_on_every_packet():
    """The green arm, ORIENTATION_V: ITP z 3 um is (-2.72, 1.27) um in the base frame, cut to (-2, 1)."""
    arm = PointArm((0.0, 0.0, 0.0), arm=1)
    with ItpServer(arm, port=0, build="orientation_v") as server:
        for k in range(1, 101):
            server.send_and_wait(encode(ItpPacket(sequence=k, delz=(0, 3), surgeon_mode=1)))
    np.testing.assert_allclose(arm.true_tip(), [-0.2, 0.1, 0.0], atol=1e-9)  # not (-0.272, 0.127, 0)


# ---------------------------------------------------------------- the registration


def test_a_registration_round_trips_and_names_a_bad_file(tmp_path):
    reg = ItpRegistration.of_base(BENCH_WORLD_FROM_BASE, arm=1, build="orientation_v", scale=1.1)
    np.testing.assert_allclose(reg.rotation, BENCH_WORLD_FROM_BASE[:3, :3] @ UPSTREAM[1, "orientation_v"], atol=1e-6)
    back = ItpRegistration.load(reg.save(tmp_path / "reg.json"))
    assert np.array_equal(back.rotation, reg.rotation) and (back.scale, back.arm, back.build) == (1.1, 1, "orientation_v")
    assert back.source.startswith("file reg.json")
    (tmp_path / "bad.json").write_text(json.dumps({"rotation": np.eye(3).tolist(), "colour": "red"}))
    with pytest.raises(ValueError, match="bad.json is not an ITP registration file"):
        ItpRegistration.load(tmp_path / "bad.json")
    (tmp_path / "garbage.json").write_text("{not json")
    with pytest.raises(ValueError, match="garbage.json"):
        ItpRegistration.load(tmp_path / "garbage.json")
    with pytest.raises(ValueError, match="rotation must be a rotation"):
        ItpRegistration(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="scale"):
        ItpRegistration(np.eye(3), scale=0.0)


def test_a_packet_never_carries_more_than_asked_and_predicts_the_robots_cut():
    reg = ItpRegistration.of_base(BENCH_WORLD_FROM_BASE, build="orientation_v")
    rng = np.random.default_rng(0)
    for _ in range(200):
        step = rng.normal(0.0, 0.02, 3)
        d_um, carried = reg.packet(step)
        assert np.linalg.norm(carried) <= np.linalg.norm(step) + 1e-12
        # the robot: fromITP on the packet's integers, then the base frame into the world
        robot = BENCH_WORLD_FROM_BASE[:3, :3] @ np.trunc(UPSTREAM[0, "orientation_v"] @ d_um) / 1000.0
        np.testing.assert_allclose(carried, robot, atol=1e-9)


def test_fit_refuses_a_mirror_and_an_axis_that_did_not_move():
    legs = np.vstack([np.eye(3), -np.eye(3)]) * 1.5
    with pytest.raises(RegistrationFailed, match="mirror image"):
        fit_registration(legs, legs @ np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(RegistrationFailed, match="hardly moved along ITP y"):
        fit_registration(legs, legs @ np.diag([1.0, 0.0, 1.0]))


@pytest.mark.parametrize("arm,build", [(0, "default"), (1, "default"), (0, "orientation_v"), (1, "orientation_v")])
def test_register_itp_measures_the_arm_from_an_unknown_start(tmp_path, arm, build):
    """Tracker noise of the webcams (0.07 / 0.22 / 0.04 mm per frame) and a 25 % gain error."""
    b = PointBench(tmp_path / "r.jsonl", fps=7.5, noise_mm=(0.07, 0.22, 0.04), gain=1.25, start=(2.0, -3.0, 6.0),
                   world_from_base=BENCH_WORLD_FROM_BASE, build=build, arm=arm)
    try:
        assert b.cell.registration is None
        with pytest.raises(NotRegistered, match="register_itp"):
            b.cell.arm()
        reg = register_itp(b.cell, b.tracker)
        truth = b.exact_registration()
        assert b.cell.registration is reg and not b.cell.armed and b.cell.dry_run  # left disarmed
        # 0.09 mm of noise left on each settled end of a 2.5 mm leg: about 1.5 deg (the worst of 12 noise
        # seeds, 2.95 deg); the servo closes its loop on the tracker, and the follow check allows 26 deg
        assert np.degrees(reg.angle_to(truth)) < 3.5 and reg.scale == pytest.approx(1.25, abs=0.06)
        assert reg.probes == 6 and reg.residual_mm < 0.3 and (reg.arm, reg.build) == (arm, build)
        assert np.linalg.norm(b.arm.true_tip() - (2.0, -3.0, 6.0)) < 0.5  # back where it started
        assert all(r.get("probe") for r in b.records("sent") if r.get("surgeon_mode", 1) == 1)
        b.cell.arm()
        b.cell.move_to((-2.0, 3.0, 4.0))
        assert np.linalg.norm(b.arm.true_tip() - (-2.0, 3.0, 4.0)) < 0.3
    finally:
        b.close()


def test_register_itp_refuses_to_probe_near_the_workspace_boundary(tmp_path):
    b = PointBench(tmp_path / "r.jsonl", start=(19.0, 0.0, 8.0), world_from_base=BENCH_WORLD_FROM_BASE)
    try:
        with pytest.raises(RegistrationFailed, match="inside the workspace"):
            register_itp(b.cell, b.tracker)
        assert b.arm.applied == 0 and b.cell.registration is None  # the link opened and closed: pedal up only
        assert {r["surgeon_mode"] for r in b.server.receive_log} <= {0}
    finally:
        b.close()


# ---------------------------------------------------------------- the arm follows, or the motion stops


def _wrong(tmp_path, name, target, registration, **bench):
    b = PointBench(tmp_path / f"{name}.jsonl", fps=7.5, noise_mm=(0.07, 0.22, 0.04),
                   world_from_base=BENCH_WORLD_FROM_BASE, **bench)
    try:
        b.cell.arm(registration(b))
        start = b.arm.true_tip()
        with pytest.raises(MotionRefused) as caught:
            b.cell.move_to(target)
        b.settle_network()
        sent = np.sum([r["delta_um"] for r in b.records("sent")], axis=0) / 1000.0
        return str(caught.value), float(np.linalg.norm(b.arm.true_tip() - start)), float(np.linalg.norm(sent))
    finally:
        b.close()


def test_a_registration_90_degrees_off_stops_within_a_millimetre(tmp_path):
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    why, travel, commanded = _wrong(tmp_path, "turned", (3.0, 3.0, 5.0),
                                    lambda b: ItpRegistration(turn @ b.exact_registration().rotation))
    # the first check at rest (0.5 mm) finds the misfit; the motion stops when it holds, over 1.5 times that
    assert "does not follow the commands" in why and "confirmed after 0.5" in why
    assert travel < 1.0 and commanded < 1.0


def test_a_swapped_arm_stops_before_two_millimetres_commanded(tmp_path):
    """The cell drives the green arm while the tool is on the gold one: the tool never moves."""
    why, travel, commanded = _wrong(tmp_path, "swapped", (5.0, 0.0, 8.0), lambda b: b.exact_registration(arm=1),
                                    driven_arm=1)
    # the tool never moves; the cell commands the other arm less than 2 mm before it stops (lost packets
    # and the cables' dead band can swallow a first millimetre, so it waits for that much more)
    assert "not responding" in why and "wrong arm" in why and travel < 1e-9 and commanded < 2.0


def test_a_reversed_axis_stops_within_a_millimetre(tmp_path):
    why, travel, commanded = _wrong(tmp_path, "reversed", (3.0, 3.0, 5.0), lambda b: b.exact_registration(),
                                    gain=(-1.0, 1.0, 1.0))
    assert "does not follow" in why and travel < 1.0 and commanded < 1.0


def _steps(b, start, direction, n, step_mm=0.25):
    """``n`` moves of ``step_mm`` along ``direction`` from ``start``, each followed by a settle of
    six frames, as an ablation's via-points go with move-check-correct."""
    u = np.asarray(direction, float) / np.linalg.norm(direction)
    for k in range(1, n + 1):
        b.cell.move_to(np.asarray(start, float) + k * step_mm * u)
        b.tracker.reset(at_rest=True)
        for _ in range(6):
            b.tracker.measure()


def test_a_tool_that_jumps_once_is_not_stopped(tmp_path):
    """Trial 46 through the cell: the tool, settled, moved 0.5 mm across the commands once (the
    cables' dead band taken up on a turn, and a noisy pose); the check at rest misfitted over
    0.52 mm and stopped a correct plan. A misfit must now hold over half as much motion again;
    one jump's does not, and a wrong frame's grows with the travel (the tests above and below)."""
    start = np.array([2.0, -3.0, 6.0])
    b = PointBench(tmp_path / "jump.jsonl", fps=7.5, noise_mm=(0.02, 0.02, 0.02), start=start,
                   world_from_base=BENCH_WORLD_FROM_BASE)
    try:
        b.cell.arm(b.exact_registration())
        _steps(b, start, (1.0, 0.0, 0.0), 4)  # verified, and at rest
        with b.arm._lock:
            b.arm.position = b.arm.position + (0.0, 0.55, 0.0)  # across the motion, once
        _steps(b, b.cell.target, (1.0, 0.0, 0.0), 8)
        assert b.cell.counts["faults"] == 0
        assert np.linalg.norm(b.arm.true_tip() - b.cell.target) < 0.3
        suspects = b.records("follow suspect")
        assert len(suspects) == 1 and "does not follow the commands (at rest)" in suspects[0]["what"]
    finally:
        b.close()


@pytest.mark.parametrize("idle_s", [0.5, 6.0])
def test_an_arm_moved_while_the_cell_was_idle_is_judged_from_where_it_is_after_a_disengagement(tmp_path, idle_s):
    """Trial 44 through the cell: between two plans the arm was moved 15 mm by other means, and
    the next plan's first check at rest measured from a reference 77 s old. After 5 s without
    a packet the RAVEN disengages and its arm may be moved from its console, so a move after
    that measures from where it starts; within those 5 s the arm is the cell's, and an arm
    that moved on its own is a fault."""
    start = np.array([2.0, -3.0, 6.0])
    b = PointBench(tmp_path / f"idle{idle_s}.jsonl", fps=7.5, noise_mm=(0.02, 0.02, 0.02), start=start,
                   world_from_base=BENCH_WORLD_FROM_BASE)
    try:
        b.cell.arm(b.exact_registration())
        _steps(b, start, (1.0, 0.0, 0.0), 4)
        b.clock.sleep(idle_s)
        with b.arm._lock:
            b.arm.position = b.arm.position + (-4.0, 3.0, 1.0)  # moved by hand, or from the console
        b.clock.sleep(0.5)
        if idle_s > 5.0:
            _steps(b, b.arm.true_tip(), (0.0, 1.0, 0.0), 4)
            assert b.cell.counts["faults"] == 0 and len(b.records("follow reference")) == 1
        else:
            with pytest.raises(MotionRefused, match="does not follow the commands"):
                _steps(b, b.arm.true_tip(), (0.0, 1.0, 0.0), 4)
    finally:
        b.close()


def test_lost_packets_only_slow_the_check_down(tmp_path):
    b = PointBench(tmp_path / "loss.jsonl", fps=7.5, noise_mm=(0.07, 0.22, 0.04), world_from_base=BENCH_WORLD_FROM_BASE,
                   proxy={"loss": 0.2, "jitter_s": 0.02, "seed": 3})
    try:
        b.cell.arm(b.exact_registration())
        for target in [(5.0, 0.0, 8.0), (0.0, 5.0, 2.0), (-3.0, -3.0, 4.0)]:
            b.cell.move_to(target)
            assert np.linalg.norm(b.arm.true_tip() - target) < 0.5
        assert b.cell.counts["faults"] == 0 and b.server.stats.gaps > 10
    finally:
        b.close()


# ---------------------------------------------------------------- the stall, found


def slow_down(arm):
    """The server thread now takes 2 ms of real time per increment (a busy processor)."""
    applied = arm.increment

    def increment(a, delta_mm):
        time.sleep(0.002)
        applied(a, delta_mm)

    arm.increment = increment


def test_without_draining_the_stand_in_lags_simulated_time(tmp_path):
    """The stall's cause. On a simulated clock, a frame could be taken before the server thread had
    applied the increments sent before it: simulated time ran ahead of a busy server, the tracker
    saw the tool lag, and the cell judged it a robot that does not respond. Attached to the clock,
    the server takes in every waiting datagram before time moves on."""
    for attached in (False, True):
        b = PointBench(tmp_path / f"lag{attached}.jsonl", world_from_base=BENCH_WORLD_FROM_BASE)
        try:
            slow_down(b.arm)
            if not attached:
                b.clock.detach(b.server)
            b.cell.arm(b.exact_registration())
            sent = b.cell.counts["sent"]
            for _ in range(30):  # what the cell does between frames: send, wait a packet period
                b.cell.increment(0, (0.0, 0.0, -0.01))
                b.clock.sleep(0.01)
            b.clock.flush()  # a frame is taken now
            applied = b.arm.applied
            b.settle_network()
            time.sleep(0.2)
            if attached:
                assert applied == b.arm.applied  # nothing was still on its way when the frame was taken
            else:
                assert applied < b.arm.applied  # the frame would have seen the tool short of where it was sent
            assert b.cell.counts["sent"] - sent == 30
        finally:
            b.close()


def test_a_busy_stand_in_no_longer_stalls_the_cell(tmp_path):
    """Today's code on the old link stalled in 18 of 20 random moves ("robot not responding: no
    progress for 2.0 s"); the drained link never does."""
    b = PointBench(tmp_path / "busy.jsonl", fps=7.5, noise_mm=0.02, world_from_base=BENCH_WORLD_FROM_BASE)
    try:
        slow_down(b.arm)
        b.cell.arm(b.exact_registration())
        rng = np.random.default_rng(0)
        for _ in range(4):
            target = rng.uniform((-5, -5, 0), (5, 5, 8))
            b.cell.follow_path(target[None], speed_mm_s=2.0)
            assert np.linalg.norm(b.arm.true_tip() - target) < 0.3
        assert b.cell.counts["faults"] == 0
    finally:
        b.close()
