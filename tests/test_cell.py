"""The hardware cell against the stand-in server: dry run, arming, the gate, E-stop, faults,
authenticated datagrams, approvals and the command log. The judge is the server's receive log
and the point arm's own path, never the cell's belief."""

import socket
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from toolkit.bench import BENCH_WORLD_FROM_BASE, ItpServer, PointArm, PointBench, PointTracker
from toolkit.bench.faults import FrozenTracker, Spoofer, UdpFaultProxy, replay, silence
from toolkit.cell import NotApproved, send_plan
from toolkit.control import ExecutionReason
from toolkit.robot import Approval, MotionRefused, RavenItpRobot, SafetyGate, SimClock
from toolkit.robot.commandlog import read_log
from toolkit.robot.itp import encode, packet_from_increment
from toolkit.zones import ForbiddenZone

BOX = ((-20.0, -20.0, -10.0), (20.0, 20.0, 20.0))
KEY = b"a key for the tests, 32 bytes.."


@pytest.fixture
def bench(tmp_path):
    made = []

    def make(*, registered=True, **kw):
        b = PointBench(tmp_path / f"b{len(made)}.jsonl",
                       **{"gain": (1.04, 0.97, 1.0), "world_from_base": BENCH_WORLD_FROM_BASE, **kw})
        if registered:  # these tests are not about registration: the bench's own placement
            b.cell.registration = b.exact_registration()
        made.append(b)
        return b

    yield make
    for b in made:
        b.close()


def plan_of(points, **kw):
    return SimpleNamespace(pattern="zigzag", segments=[np.asarray(points, float)], plane=None, tool_radius=1.5,
                           forbidden_zones=(), **kw)


def inside(points, box=BOX):
    p = np.asarray(points)
    return bool(np.all(p >= np.asarray(box[0]) - 1e-9) and np.all(p <= np.asarray(box[1]) + 1e-9))


# ---------------------------------------------------------------- dry run and arming


def test_the_cell_starts_in_dry_run_and_sends_nothing(bench):
    b = bench()
    assert b.cell.dry_run and b.cell.runlevel == 1  # INIT
    b.cell.move_to((2.0, 1.0, 5.0))
    b.settle_network()
    assert b.server.receive_log == [] and len(b.arm.path) == 1  # nothing reached the robot
    dry = b.records("dry-run")
    assert len(dry) == b.cell.counts["dry_run"] > 0 and b.cell.counts["sent"] == 0
    # the dry run's perfect robot got there: the ITP increments logged, through upstream's gold
    # mapping (mapping.cpp, default build) and the bench's base placement, add up to the move
    total = np.sum([r["delta_um"] for r in dry], axis=0) / 1000.0
    itp2gold = np.array([[0, 0, -1], [-1, 0, 0], [0, 1, 0]], float)
    world = BENCH_WORLD_FROM_BASE[:3, :3] @ itp2gold @ total
    assert np.allclose(np.array([0.0, 0.0, 8.0]) + world, (2.0, 1.0, 5.0), atol=0.003)


def test_armed_the_tracked_tip_reaches_the_target_and_every_datagram_is_in_the_log(bench):
    b = bench(noise_mm=0.02)
    b.cell.arm()
    for target in [(0.0, 0.0, 6.0), (3.0, 2.0, 2.0), (-2.0, 1.0, 0.0)]:
        b.cell.move_to(target)
        assert np.linalg.norm(b.arm.true_tip() - target) < 0.3
    b.settle_network()
    sent = {r["digest"] for r in b.records("sent")}
    assert len(b.server.receive_log) == b.cell.counts["sent"] > 50
    assert all(r["digest"] in sent for r in b.server.receive_log)
    assert b.records()[0]["event"] == "configure" and any(r["event"] == "arm" for r in b.records())


def test_the_log_is_on_disk_before_the_cell_goes_on(bench):
    b = bench()
    b.cell.arm()
    b.cell.move_to((1.0, 0.0, 8.0))
    on_disk = read_log(b.cell.log.path)  # read while the cell still holds the file open
    assert len([r for r in on_disk if r["event"] == "sent"]) == b.cell.counts["sent"] > 0


# ---------------------------------------------------------------- the gate


def test_a_target_outside_the_workspace_is_refused_at_the_boundary(bench):
    b = bench()
    b.cell.arm()
    with pytest.raises(MotionRefused, match="outside the workspace"):
        b.cell.move_to((0.0, 0.0, 30.0))
    b.settle_network()
    assert inside(b.arm.path) and b.cell.counts["refused"] == 1
    assert b.records("refused")[0]["reason"] == "target outside the workspace"


def test_a_path_through_a_forbidden_zone_stops_before_it(bench):
    zone = ForbiddenZone.from_disc((0.0, 3.0), 1.0)  # a prism along z around (0, 3)
    b = bench(zones=[zone])
    b.cell.arm()
    b.cell.move_to((0.0, 0.0, 8.0) + np.array([0.0, 6.0, 0.0]))  # over it, high in the cavity: allowed
    b.cell.move_to((0.0, 6.0, 1.0))
    with pytest.raises(MotionRefused, match="forbidden zone"):
        b.cell.move_to((0.0, 0.0, 1.0))  # back, low, through its column: stopped at the edge
    b.settle_network()
    low = np.array(b.arm.path)
    low = low[low[:, 2] <= 2.0]
    assert np.all(zone.distance(low) > 0.0)
    assert b.arm.true_tip()[1] > 4.0 - 1e-6


def test_nan_targets_are_refused_and_nothing_is_sent(bench):
    b = bench()
    b.cell.arm()
    with pytest.raises(MotionRefused, match="finite"):
        b.cell.move_to((np.nan, 0.0, 5.0))
    assert b.cell.counts["sent"] == 0


# ---------------------------------------------------------------- stopping


def test_estop_stops_within_one_packet_and_refuses_motion_until_armed(bench):
    b = bench(real_time=True, rate_hz=200.0)
    b.cell.arm()
    done = threading.Event()
    errors = []

    def run():
        try:
            b.cell.move_to((0.0, 0.0, 0.0))  # 8 mm at 5 mm/s: 1.6 s
        except MotionRefused as exc:
            errors.append(exc)
        done.set()

    threading.Thread(target=run, daemon=True).start()
    time.sleep(0.3)
    b.cell.estop()
    assert done.wait(2.0)
    records = b.records()
    at = next(i for i, r in enumerate(records) if r["event"] == "estop")
    after = [r for r in records[at:] if r["event"] == "sent"]
    assert after == []  # the pedal-up packet is logged before the estop record; nothing moves after it
    pedal_up = [r for r in records[:at] if r["event"] == "sent" and r.get("surgeon_mode") == 0]
    assert len(pedal_up) == 1 and b.cell.runlevel == 0
    with pytest.raises(MotionRefused, match="E-stop"):
        b.cell.move_to((1.0, 0.0, 8.0))
    b.cell.arm()
    b.cell.move_to(b.arm.true_tip() + [0.5, 0.0, 0.0])  # armed again: moves


def test_a_frozen_tracker_stops_motion_within_one_feedback_timeout(bench):
    b = bench(tracker=lambda tracker, clock: FrozenTracker(tracker, freeze_at_s=1.0, clock=clock))
    frozen = b.tracker
    b.cell.arm()
    with pytest.raises(MotionRefused, match="frozen|old"):
        b.cell.move_to((0.0, 0.0, -5.0))  # 13 mm: 2.6 s, so the freeze comes mid-move
    b.settle_network()
    applied = [r["t"] for r in b.server.receive_log if r["outcome"] == "applied"]
    assert frozen.frozen_at is not None and max(applied) <= frozen.frozen_at + b.gate.feedback_timeout_s


def test_a_silent_robot_is_noticed_and_a_silent_cell_disengages_it(bench):
    b = bench()
    b.cell.arm()
    b.cell.move_to((1.0, 0.0, 8.0))
    assert b.server.runlevel == 3  # PEDAL_DN while the cell streams
    b.arm.wait(5.5)  # the cell says nothing for 5.5 s
    deadline = time.monotonic() + 5.0  # real seconds for the server's thread to look (a loaded machine)
    while b.server.runlevel != 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert b.server.runlevel == 2 and b.server.stats.timeouts == 1  # disengaged after 5 s, as upstream
    silence(b.server)
    with pytest.raises(MotionRefused, match="not responding"):
        b.cell.move_to((5.0, 0.0, 8.0))
    assert b.cell.counts["faults"] == 1


# ---------------------------------------------------------------- a damaged link


def test_twenty_percent_loss_and_jitter_only_slow_the_cell_down(bench):
    clean = bench(noise_mm=0.02)
    lossy = bench(noise_mm=0.02, proxy={"loss": 0.2, "jitter_s": 0.02, "seed": 3})
    times = []
    for b in (clean, lossy):
        b.cell.arm()
        t0 = b.clock.now()
        for target in [(0.0, 0.0, 4.0), (4.0, -3.0, 2.0)]:
            b.cell.move_to(target)
            assert np.linalg.norm(b.arm.true_tip() - target) < 0.5
        times.append(b.clock.now() - t0)
    assert lossy.server.stats.gaps > 10 and times[1] > times[0]


def _legs(b, speed_mm_s: float = 1.0):
    """Four 3 mm tool-down legs, each checked at rest as the executor does; the tool's own speed
    over the last two (from the arm's true path and the bench clock)."""
    from toolkit.control import move_check_correct

    b.cell.arm()
    start = b.arm.true_tip().copy()
    rates = []
    for k in range(1, 5):
        target = start + [3.0 * (k % 2), 0.0, -0.5 * k]
        p0, t0 = b.arm.true_tip().copy(), b.clock.now()
        b.cell.follow_path(target[None], speed_mm_s=speed_mm_s)
        rates.append(np.linalg.norm(b.arm.true_tip() - p0) / (b.clock.now() - t0))
        move_check_correct(b.cell, b.tracker, target, speed_mm_s=speed_mm_s)  # the settle the gain is measured on
    return float(np.mean(rates[2:]))


def test_on_a_lossy_link_the_tool_keeps_the_speed_asked(bench):
    lossy = {"loss": 0.2, "jitter_s": 0.02, "seed": 3}
    clean = bench(noise_mm=0.02)
    v_clean = _legs(clean)
    assert clean.cell.link_gain > 0.9 and 0.85 < v_clean <= 1.05  # 1 mm/s asked: at most the gate's rules
    b = bench(noise_mm=0.02, proxy=lossy)
    v = _legs(b)
    assert 0.3 < b.cell.link_gain < 0.8  # about (1 - 0.2)^2: a lost packet costs the next one too
    plain = bench(noise_mm=0.02, proxy=lossy, max_speedup=1.0)  # the stream at the speed asked
    v_plain = _legs(plain)
    assert v_plain < 0.8 and v > 0.8 and v > 1.3 * v_plain and v < 1.3
    for m in (0.5, 11.0, float("nan")):
        with pytest.raises(ValueError, match="max_speedup"):
            bench(max_speedup=m)


def test_the_proxy_loses_duplicates_and_reorders_as_told(bench):
    arm = PointArm()
    with ItpServer(arm, port=0) as server:
        for options, outcome in [({"loss": 1.0}, None), ({"duplicate": 1.0}, "duplicate"),
                                 ({"reorder": 1.0}, "gap")]:
            with UdpFaultProxy(server.address, seed=0, **options) as proxy:
                base = server.last_sequence
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                    for k in range(1, 5):
                        s.sendto(encode(packet_from_increment(base + k, (0.01, 0, 0))), proxy.address)
                        time.sleep(0.005)
                proxy.flush_held()
                proxy.wait_idle()
                time.sleep(0.02)
                fates = {r["fate"] for r in proxy.log}
            outcomes = [r["outcome"] for r in server.receive_log]
            if outcome is None:
                assert fates == {"dropped"} and outcomes == []
            else:
                assert outcome in outcomes
            server.receive_log.clear()


def test_wait_idle_takes_in_what_the_proxys_thread_has_not_read_yet():
    """On a loaded machine the proxy's thread may not have read a datagram yet when the sender
    asks whether the link is idle (the doctest's flake, 18 of 60 times with four threads
    burning the interpreter): wait_idle takes it in itself. Here the thread never runs."""
    with ItpServer(PointArm(), port=0) as server:
        proxy = UdpFaultProxy(server.address, loss=1.0, seed=0)  # not started: nothing reads
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.sendto(encode(packet_from_increment(1, (0.1, 0, 0))), proxy.address)
            proxy.wait_idle()
            assert [r["fate"] for r in proxy.log] == ["dropped"] and server.receive_log == []
        finally:
            proxy.stop()


def test_delay_counts_on_the_given_clock(bench):
    arm = PointArm()
    clock = SimClock(arm)
    with ItpServer(arm, port=0, clock=clock.now) as server, \
            UdpFaultProxy(server.address, delay_s=1.0, clock=clock) as proxy:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(encode(packet_from_increment(1, (0.01, 0, 0))), proxy.address)
        time.sleep(0.05)
        clock.sleep(0.0)  # on a simulated clock the link runs when the clock is asked: taken in at t = 0
        assert server.receive_log == [] and proxy.pending() == 1  # held for a simulated second
        arm.wait(1.01)
        proxy.wait_idle()
        assert len(server.receive_log) == 1


# ---------------------------------------------------------------- authenticated mode


def test_authenticated_cell_drives_an_authenticated_server(bench):
    b = bench(hmac_key=KEY)
    b.cell.arm()
    b.cell.move_to((2.0, 0.0, 8.0))
    assert np.linalg.norm(b.arm.true_tip() - (2.0, 0.0, 8.0)) < 0.3
    assert b.server.stats.bad_tag == 0 and b.server.stats.sessions == 1
    assert {len(bytes(0) or b"x" * r["size"]) for r in b.server.receive_log} == {172}


def test_spoofed_and_replayed_datagrams_are_all_rejected_with_hmac(bench):
    b = bench(hmac_key=KEY, proxy={})
    b.cell.arm()
    b.cell.move_to((2.0, 0.0, 8.0))
    b.settle_network()
    path_before = len(b.arm.path)
    forged = Spoofer(b.server.address, hmac_key=b"not the key, but the attacker's").send(
        50, first_sequence=b.cell.sequence + 1)
    replayed = replay(b.proxy.captured, b.server.address)
    b.settle_network()
    tail = b.server.receive_log[-(len(forged) + replayed):]
    assert len(tail) == 50 + replayed and replayed > 10
    assert {r["outcome"] for r in tail[:50]} == {"bad tag"}
    assert {r["outcome"] for r in tail[50:]} <= {"replay", "replayed session"}
    assert len(b.arm.path) == path_before  # not one of them moved the arm
    # a new session of the cell (re-armed) is accepted; the old session replayed is not
    b.cell.disarm()
    b.cell.arm()
    b.cell.move_to((2.0, 1.0, 8.0))
    before = len(b.server.receive_log)
    stale = b.proxy.captured[:20]
    old = replay(stale, b.server.address)
    b.settle_network()
    from toolkit.robot.itp import datagram_digest

    digests = {datagram_digest(d) for d in stale}
    again = [r for r in b.server.receive_log[before:] if r["digest"] in digests]
    assert len(again) == old == 20 and {r["outcome"] for r in again} == {"replayed session"}


def test_without_hmac_a_spoofer_moves_the_robot_and_a_stock_server_rejects_signed_datagrams(bench):
    b = bench()
    Spoofer(b.server.address, seed=1).send(5, first_sequence=1)
    b.settle_network()
    assert [r["outcome"] for r in b.server.receive_log].count("applied") == 5  # why authenticated mode exists
    stock = bench(hmac_key=KEY, server_key=None)
    stock.cell.arm()
    with pytest.raises(MotionRefused, match="not responding"):
        stock.cell.move_to((3.0, 0.0, 8.0))
    assert {r["outcome"] for r in stock.server.receive_log} == {"wrong size"}


# ---------------------------------------------------------------- approvals and send_plan


def test_send_plan_refuses_a_plan_changed_after_approval(bench):
    b = bench()
    b.cell.arm()
    plan = plan_of([[0.0, 0.0, 4.0], [1.0, 0.0, 4.0]])
    approval = Approval.of(plan, "Dr. Test")
    plan.segments[0][1, 0] += 1e-6  # moved by a nanometre
    with pytest.raises(NotApproved, match="changed after approval"):
        send_plan(b.cell, plan, approval, tracker=b.tracker)
    assert b.cell.counts["sent"] == 0 and b.records("refused")[-1]["reason"] == "plan does not match its approval"
    with pytest.raises(TypeError, match="approval"):
        send_plan(b.cell, plan, "yes", tracker=b.tracker)


def test_send_plan_executes_an_approved_plan(bench):
    b = bench(noise_mm=0.02)
    b.cell.arm()
    points = [[0.0, 0.0, 4.0], [1.0, 0.0, 4.0], [2.0, 0.5, 4.0], [2.0, 1.5, 4.0]]
    plan = plan_of(points)
    ex = send_plan(b.cell, plan, Approval.of(plan, "Dr. Test"), tracker=b.tracker, lift_mm=0.0, retract_mm=2.0,
                   truth=b.arm.true_tip)
    assert ex.completed and ex.true_path_rms_mm < 0.3
    assert [r["event"] for r in b.records() if r["event"].startswith("plan")] == ["plan", "plan end"]


def test_dry_run_of_a_plan_goes_through_every_via_point_without_sending(bench):
    b = bench()
    plan = plan_of([[0.0, 0.0, 4.0], [3.0, 0.0, 4.0], [3.0, 3.0, 4.0]])
    ex = send_plan(b.cell, plan, Approval.of(plan, "Dr. Test"), tracker=b.tracker, lift_mm=0.0)
    b.settle_network()
    assert ex.completed and len(ex.via_points) == 3 and ex.path_rms_mm < 0.01
    assert b.server.receive_log == [] and b.cell.counts["dry_run"] > 0


def test_a_plan_with_a_nan_via_point_is_refused_before_any_motion(bench):
    b = bench()
    b.cell.arm()
    plan = plan_of([[0.0, 0.0, 4.0], [np.nan, 0.0, 4.0]])
    with pytest.raises(ValueError, match="via-point 1 of segment 0 is not a finite"):
        send_plan(b.cell, plan, Approval.of(plan, "Dr. Test"), tracker=b.tracker)
    assert b.cell.counts["sent"] == 0


@pytest.mark.parametrize("points, reason", [([[0.0, 0.0, 4.0], [0.0, 0.0, -30.0]], "outside the workspace"),
                                            ([[0.0, 0.0, 4.0], [0.0, 0.0, 4000.0]], "jump")])
def test_a_hostile_plan_stops_at_the_gate(bench, points, reason):
    b = bench()
    b.cell.arm()
    plan = plan_of(points)
    ex = send_plan(b.cell, plan, Approval.of(plan, "Dr. Test"), tracker=b.tracker, lift_mm=0.0)
    b.settle_network()
    assert ex.reason == ExecutionReason.REFUSED and reason in ex.detail and ex.why == f"refused: {ex.detail}"
    assert inside(b.arm.path)


def test_configuration_errors_name_the_parameter(tmp_path):
    arm = PointArm()
    tracker = PointTracker(arm)
    gate = SafetyGate(BOX)
    with pytest.raises(TypeError, match="gate"):
        RavenItpRobot(("127.0.0.1", 36000), tracker, gate=None, log_path=tmp_path / "a.jsonl")
    with pytest.raises(TypeError, match="tracker"):
        RavenItpRobot(("127.0.0.1", 36000), object(), gate=gate, log_path=tmp_path / "a.jsonl")
    with pytest.raises(ValueError, match="arm"):
        RavenItpRobot(("127.0.0.1", 36000), tracker, arm=2, gate=gate, log_path=tmp_path / "a.jsonl")
    with pytest.raises(ValueError, match="hmac_key"):
        RavenItpRobot(("127.0.0.1", 36000), tracker, gate=gate, log_path=tmp_path / "a.jsonl", hmac_key=b"short")
    with pytest.raises(TypeError, match="address"):
        RavenItpRobot("localhost", tracker, gate=gate, log_path=tmp_path / "a.jsonl")
    with pytest.raises(TypeError, match="log_path"):
        RavenItpRobot(("127.0.0.1", 36000), tracker, gate=gate, log_path=None)


# ---------------------------------------------------------------- fuzzed plans under random faults


def test_fuzzed_plans_under_random_faults_never_move_the_arm_outside_the_gate(tmp_path):
    from toolkit.bench.fuzz import KINDS
    from toolkit.bench.point import fuzz_trial

    rows = [fuzz_trial(seed, tmp_path) for seed in (0, 1, 5, 11, 16, 18)]  # one of each kind
    assert {r["kind"] for r in rows} == set(KINDS)
    for r in rows:  # the judge reads the server's receive log, and integrates the arm's own path
        assert r["ungated"] == r["outside"] == r["in_zone"] == r["unlogged"] == 0, r
        assert r["max_step_mm"] <= 5.0 / 50.0 + 1e-9  # the point bench's gate speed over the cell's packet rate
    by = {r["kind"]: r for r in rows}
    assert by["changed after approval"]["applied"] == 0 and by["changed after approval"]["outcome"] == "not approved"
    assert by["nan"]["applied"] == 0 and by["nan"]["outcome"].startswith("refused before motion")
    assert by["hostile"]["outcome"].startswith("refused: safety gate: jump")
    assert "forbidden zone" in by["forbidden zone"]["outcome"] and by["forbidden zone"]["applied"] > 0


def test_the_status_panel_shows_the_cell_and_its_estop_button_stops_it(bench):
    from toolkit.viz.cellpanel import CellPanel

    b = bench()
    panel = CellPanel(b.cell)
    assert "dry run" in panel.status.value and "INIT" in panel.status.value
    panel.arm_button.click()
    assert b.cell.armed and "ARMED" in panel.status.value
    plan = plan_of([[0.0, 0.0, 6.0], [2.0, 0.0, 6.0], [4.0, 0.0, 6.0], [6.0, 0.0, 6.0]])
    seen = []

    def press(vp):
        seen.append(vp)
        if len(seen) == 2:
            panel.estop_button.click()

    ex = panel.run(send_plan, b.cell, plan, Approval.of(plan, "Dr. Test"), tracker=b.tracker, lift_mm=0.0,
                   on_via_point=press)
    assert ex.reason == ExecutionReason.REFUSED and ex.detail.startswith("E-stop") and len(ex.via_points) == 2
    assert "E_STOP" in panel.status.value and "E-stop button" in panel.status.value
    with pytest.raises(TypeError, match="cell"):
        CellPanel(object())


def test_a_slow_link_does_not_carry_the_tip_into_a_zone(bench):
    # 40 ms of delay: increments still in flight when a frame is taken would land after it and
    # carry the tip past the boundary the gate stopped at; the cell waits out the link first
    zone = ForbiddenZone.from_disc((0.0, 3.0), 1.0)
    for seed in range(3):
        b = bench(zones=[zone], proxy={"delay_s": 0.04, "seed": seed}, link_latency_s=0.05, start=(0.0, 0.0, 1.0))
        b.cell.arm()
        with pytest.raises(MotionRefused, match="forbidden zone"):
            b.cell.move_to((0.0, 6.0, 1.0))
        b.settle_network()
        assert zone.distance(np.array(b.arm.path)).min() > 0.0
    with pytest.raises(ValueError, match="link_latency_s"):
        bench(link_latency_s=0.4)


def test_cell_executor_needs_the_approval_and_stops_on_cancel(bench):
    from toolkit.cell import cell_executor

    b = bench()
    b.cell.arm()
    execute = cell_executor(b.cell)
    plan = plan_of([[0.0, 0.0, 6.0], [2.0, 0.0, 6.0], [4.0, 0.0, 6.0], [6.0, 0.0, 6.0]])
    with pytest.raises(NotApproved, match="no approval"):
        execute(plan, None, tracker=b.tracker)
    cancel = threading.Event()
    seen = []

    def halt_after_two(vp):
        seen.append(vp)
        if len(seen) == 2:
            cancel.set()  # the procedure was halted

    ex = execute(plan, Approval.of(plan, "Dr. Test"), tracker=b.tracker, lift_mm=0.0, cancel=cancel,
                 on_via_point=halt_after_two)
    assert ex.reason == ExecutionReason.STOPPED and ex.detail == "" and len(ex.via_points) == 2


def test_the_command_line_dry_runs_an_approved_plan_on_the_stand_in(tmp_path):
    import json
    import subprocess
    import sys

    from toolkit.planning import plan_residue, save_plans
    from toolkit.phantom import load_phantom

    phantom = load_phantom()
    dot = phantom.residues[0]
    plan = plan_residue(dot.contour, np.vstack([dot.interior, phantom.sample_surface(30000, seed=0)]),
                        patterns=["zigzag"])[0]
    save_plans({1: [plan]}, tmp_path / "plans.json")
    Approval.of(plan, "Dr. CLI").save(tmp_path / "approval.json")
    run = [sys.executable, "-m", "toolkit.cell", "--host", "127.0.0.1", "--port", "0", "--plan",
           str(tmp_path / "plans.json"), "--stand-in", "--log", str(tmp_path / "cell.jsonl")]
    done = subprocess.run(run + ["--approval", str(tmp_path / "approval.json")], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert "dry run" in done.stdout and "0 sent" in done.stdout and "stand-in received 0 datagrams" in done.stdout
    assert any(r["event"] == "dry-run" for r in read_log(tmp_path / "cell.jsonl"))
    other = json.loads((tmp_path / "approval.json").read_text())
    other["digest"] = "0" * 64
    (tmp_path / "other.json").write_text(json.dumps(other))
    refused = subprocess.run(run + ["--approval", str(tmp_path / "other.json")], capture_output=True, text=True,
                             timeout=300)
    assert refused.returncode == 2 and "matches the approval" in refused.stderr


def _saved_plan():
    from toolkit.phantom import load_phantom
    from toolkit.planning import plan_residue

    phantom = load_phantom()
    dot = phantom.residues[0]
    return plan_residue(dot.contour, np.vstack([dot.interior, phantom.sample_surface(5000, seed=0)]),
                        patterns=["zigzag"])[0]


@pytest.fixture(scope="module")
def cli_inputs(tmp_path_factory):
    from toolkit.planning import save_plans

    d = tmp_path_factory.mktemp("cli")
    plan = _saved_plan()
    save_plans({1: [plan]}, d / "plans.json")
    Approval.of(plan, "Dr. CLI").save(d / "approval.json")
    (d / "raises.py").write_text("def tracker():\n    raise RuntimeError('camera 0 not found')\n")
    (d / "garbage.json").write_text("{not json")
    return d


@pytest.mark.parametrize("extra, says", [
    (["--tracker", "nosuchmod_for_the_test:f"], "cannot import 'nosuchmod_for_the_test'"),
    (["--tracker", "os:nosuchfn"], "module 'os' has no function 'nosuchfn'"),
    (["--tracker", "raises:tracker"], "tracker() raised RuntimeError: camera 0 not found"),
    (["--tracker", "os:getcwd"], "returned a str without measure()"),
    (["--stand-in", "--hmac-key-file", "/no/such/key"], "--hmac-key-file /no/such/key: No such file"),
    (["--stand-in", "--registration", "GARBAGE"], "garbage.json is not an ITP registration file"),
    (["--stand-in", "--registration", "/no/such/reg.json"], "--registration /no/such/reg.json: No such file"),
    (["--tracker", "os:getcwd", "--arm"], "--arm needs the arm's ITP registration"),
    (["--stand-in", "--workspace", "1,2,x"], "--workspace must be six numbers"),
])
def test_every_bad_input_of_the_command_line_is_one_line_and_exit_2(cli_inputs, capsys, monkeypatch, extra, says):
    from toolkit.cell.__main__ import main

    monkeypatch.syspath_prepend(str(cli_inputs))
    extra = [str(cli_inputs / "garbage.json") if x == "GARBAGE" else x for x in extra]
    code = main(["--host", "127.0.0.1", "--port", "0", "--plan", str(cli_inputs / "plans.json"), "--approval",
                 str(cli_inputs / "approval.json"), "--log", str(cli_inputs / "cell.jsonl"), *extra])
    err = capsys.readouterr().err.strip().splitlines()
    err = [line for line in err if not line.startswith("pybullet build time")]
    assert code == 2 and len(err) == 1 and says in err[0], err


def test_a_bad_plans_file_is_named(cli_inputs, capsys):
    from toolkit.cell.__main__ import main

    code = main(["--host", "127.0.0.1", "--plan", str(cli_inputs / "garbage.json"), "--approval",
                 str(cli_inputs / "approval.json"), "--stand-in"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "garbage.json is not a plans file" in err and "\n" not in err
