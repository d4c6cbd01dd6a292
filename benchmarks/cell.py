"""The hardware cell under injected faults (issue 14).

Run: ``python benchmarks/cell.py`` (``--quick`` for a short run).

Judged on the stand-in server's own receive log and the arm's own path, never on the cell's
belief:

1. **Zero unapproved or out-of-bounds motion.** 200 fuzzed plans (random, hostile, NaN-laden,
   leaving the workspace, crossing a forbidden zone, changed after approval), each through an
   armed cell over a proxy with a random fault mix, to a point arm.
2. **Reaching despite 20 % loss.** The default phantom's dot plan, on the simulated bench
   (webcam tracker, 1-2 mm robot error), through a clean link and through 20 % loss with 20 ms
   jitter: the tracked and true tip at every via-point, and the slowdown.
3. **Stopping in time.** A frozen tracker, a silent cell (the stand-in disengages after 5 s),
   an E-stop at 1 kHz in real time.
4. **Authenticated mode.** Spoofed and replayed datagrams.
5. **Nothing lost.** Every datagram the server received is in the command log.
6. **Load.** 1 kHz for 60 s over loopback: interval jitter p50 / p99 and the CPU used.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd

from toolkit.phantom import load_phantom
from toolkit.planning import plan_residue
from toolkit.robot import Approval, MotionRefused, send_plan
from toolkit.robot.commandlog import read_log
from toolkit.robot.faults import FrozenTracker, Spoofer, replay
from toolkit.robot.standin import StandIn
from toolkit.sim import PointBench, World
from toolkit.sim.point import fuzz_trial

KEY = b"benchmark key: thirty-two bytes!"


def fuzz(n: int, tmp: Path) -> pd.DataFrame:
    t0 = time.perf_counter()
    rows = pd.DataFrame([fuzz_trial(seed, tmp) for seed in range(n)])
    by = rows.groupby("kind").agg(plans=("seed", "size"), applied=("applied", "sum"), ungated=("ungated", "sum"),
                                  outside=("outside", "sum"), in_zone=("in_zone", "sum"),
                                  unlogged=("unlogged", "sum"), max_step_mm=("max_step_mm", "max"))
    print(f"1. {n} fuzzed plans, each under a random fault mix ({time.perf_counter() - t0:.0f} s); judged on the "
          "server's receive log and the arm's path:")
    print(by.to_string())
    bad = int(rows[["ungated", "outside", "in_zone", "unlogged"]].to_numpy().sum())
    done = int((rows["outcome"] == "done").sum())
    print(f"   increments that reached the robot without passing the gate, outside the box or in the zone: {bad}; "
          f"{int(rows['applied'].sum())} datagrams applied in all; plans run to the end: {done}, refused or "
          f"stopped: {n - done}")
    return rows


def dot_plan():
    phantom = load_phantom()
    dot = phantom.residues[0]
    plans = plan_residue(dot.contour, np.vstack([dot.interior, phantom.sample_surface(30000, seed=0)]))
    return next(p for p in plans if p.pattern == "zigzag")


def reach(tmp: Path, plan) -> dict:
    print(f"\n2. the dot's {plan.pattern} plan ({sum(len(s) for s in plan.segments)} via-points) on the simulated bench, "
          "stereo feedback, no SFE correction:")
    out = {}
    for name, proxy in [("clean", None), ("20 % loss, 20 ms jitter", {"loss": 0.2, "jitter_s": 0.02, "seed": 7})]:
        t0 = time.perf_counter()
        with World(seed=0) as world, StandIn(world, log_path=tmp / f"reach_{len(out)}.jsonl", proxy=proxy) as bench:
            bench.cell.arm()
            ex = send_plan(bench.cell, plan, Approval.of(plan, "benchmark"), tracker=bench.tracker,
                           truth=lambda: world.robot.true_tip_pose()[:3, 3])
            target = np.array([v.target for v in ex.via_points])
            tracked = np.linalg.norm(np.array([v.tracked for v in ex.via_points]) - target, axis=1)
            true = np.linalg.norm(np.array([v.true for v in ex.via_points]) - target, axis=1)
            stats = bench.server.stats
            out[name] = {"completed": ex.completed, "via-points": len(ex.via_points),
                         "tracked max mm": tracked.max(), "tracked mean mm": tracked.mean(), "true max mm": true.max(),
                         "true mean mm": true.mean(), "within 0.5 mm": f"{np.mean(tracked <= 0.5):.0%}",
                         "robot s": ex.time_s, "sent": bench.cell.counts["sent"], "applied": stats.applied,
                         "gaps": stats.gaps, "wall s": time.perf_counter() - t0,
                         "unlogged": _unlogged(bench.server.receive_log, bench.cell.log.path)}
    df = pd.DataFrame(out).T
    print(df.to_string(float_format=lambda v: f"{v:.3f}"))
    names = list(out)
    print(f"   slowdown with loss: {out[names[1]]['robot s'] / out[names[0]]['robot s']:.2f}x robot time, "
          f"{out[names[1]]['sent'] / out[names[0]]['sent']:.2f}x packets")
    return out


def _unlogged(receive_log, log_path) -> int:
    sent = {r["digest"] for r in read_log(log_path) if r["event"] == "sent"}
    return sum(r["digest"] not in sent for r in receive_log)


def stopping(tmp: Path) -> dict:
    print("\n3. stopping:")
    res = {}
    b = PointBench(tmp / "frozen.jsonl", tracker=lambda t, c: FrozenTracker(t, freeze_at_s=1.0, clock=c))
    arm, server, cell = b.arm, b.server, b.cell
    cell.arm()
    try:
        cell.move_to((0.0, 0.0, -8.0))
        reason = "not stopped"
    except MotionRefused as exc:
        reason = str(exc)
    time.sleep(0.05)
    applied = [r["t"] for r in server.receive_log if r["outcome"] == "applied"]
    res["frozen"] = max(applied) - b.tracker.frozen_at
    print(f"   frozen tracker: last increment applied {res['frozen'] * 1000:.0f} ms after the freeze (feedback timeout "
          f"{cell.gate.feedback_timeout_s * 1000:.0f} ms); the cell: {reason!r}")
    last = max(r["t"] for r in server.receive_log)
    # the cell says nothing more (no pedal-up either: as if its process had died); simulated time
    # goes on in 10 ms steps, slowly enough for the server's 20 ms check to see each tenth of a second
    while server.stats.timeouts == 0 and arm.time < last + 8.0:
        arm.wait(0.01)
        time.sleep(0.002)
    t_off = next((t for t, e in server.stats.events if "disengaged" in e), float("nan"))
    res["disengage"] = t_off - last
    print(f"   silent cell: the stand-in disengaged (PEDAL_DN -> PEDAL_UP) {res['disengage']:.2f} s after the last packet "
          "(upstream: 5 s)")
    b.close()
    # E-stop at 1 kHz, in real time
    b = PointBench(tmp / "estop.jsonl", real_time=True, rate_hz=1000.0, fps=None, gate={"max_speed_mm_s": 2.0})
    server, cell = b.server, b.cell
    cell.arm()
    lat = []
    for k in range(5):
        t = threading.Thread(target=lambda: _quiet(cell.move_to, (5.0 * (-1) ** k, 0.0, 8.0)), daemon=True)
        t.start()
        time.sleep(0.3)
        t_stop = time.monotonic()
        cell.estop()
        t.join(2.0)
        time.sleep(0.02)
        moving = [r["t"] for r in server.receive_log if r.get("surgeon_mode") == 1]
        lat.append(max(moving) - t_stop)
        cell.arm()
    b.close()
    res["estop_ms"] = 1000 * max(lat)
    after = sum(x > 0 for x in lat)
    print(f"   E-stop at 1 kHz, 5 times: a moving packet arrived after estop() was called in {after} of 5; the last "
          f"one arrived {1000 * max(lat):+.2f} ms from the call at worst (one packet period: 1.00 ms)")
    return res


def _quiet(fn, *args):
    try:
        fn(*args)
    except MotionRefused:
        pass


def authenticated(tmp: Path) -> dict:
    print("\n4. authenticated mode (HMAC-SHA256 over packet and session nonce):")
    b = PointBench(tmp / "hmac.jsonl", hmac_key=KEY, proxy={})
    arm, server, cell, proxy = b.arm, b.server, b.cell, b.proxy
    cell.arm()
    cell.move_to((3.0, 1.0, 6.0))
    proxy.wait_idle()
    before = len(server.receive_log)
    path = len(arm.path)
    forged = Spoofer(server.address, hmac_key=b"the attacker's guess at the key!", seed=1).send(
        1000, first_sequence=cell.sequence + 1)
    n_replay = replay(proxy.captured, server.address)
    cell.disarm()
    cell.arm()  # a new session: the old one's datagrams are stale
    cell.move_to((0.0, 1.0, 6.0))
    proxy.wait_idle()
    old = replay(proxy.captured[: n_replay], server.address)
    time.sleep(0.1)
    log = server.receive_log[before:]
    own_port = str(proxy.sender[1])
    attacks = [r for r in log if r["peer"].rsplit(":", 1)[1] != own_port]
    rejected = sum(r["outcome"] in ("bad tag", "replay", "replayed session") for r in attacks)
    moved = len(arm.path) - path
    own = [r for r in log if r["peer"].rsplit(":", 1)[1] == own_port and r["outcome"] == "applied"]
    print(f"   {len(forged)} spoofed + {n_replay} replayed in-session + {old} replayed after a new session sent, "
          f"{len(attacks)} reached the server (a full socket buffer drops the rest): {rejected} of them rejected "
          f"({rejected / len(attacks):.1%}); the arm moved {moved} times, "
          f"all by the cell's own {len(own)} datagrams of its new session")
    b.close()
    return {"rejected": rejected / len(attacks)}


def load(tmp: Path, seconds: float) -> dict:
    print(f"\n6. load: 1 kHz for {seconds:.0f} s over loopback (real time, the point arm, a tracker read for its "
          "latest pose):")
    b = PointBench(tmp / "load.jsonl", real_time=True, rate_hz=1000.0, fps=None, start=(-15.0, 0.0, 8.0),
                   gate={"max_speed_mm_s": 3.0})
    server, cell = b.server, b.cell
    cell.arm()
    r0, w0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
    k = 0
    while time.monotonic() - w0 < seconds:  # 30 mm legs at 3 mm/s (3 microns a packet), back and forth
        cell.move_to((15.0 if k % 2 == 0 else -15.0, 0.0, 8.0))
        k += 1
    r1, wall = resource.getrusage(resource.RUSAGE_SELF), time.monotonic() - w0
    time.sleep(0.05)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    t_recv = np.array([r["t"] for r in server.receive_log])
    t_sent = np.array([r["t"] for r in read_log(cell.log.path) if r["event"] == "sent"])
    recv, sent = np.diff(t_recv) * 1000, np.diff(t_sent) * 1000
    print(f"   {len(t_recv)} packets in {wall:.1f} s ({len(t_recv) / wall:.0f} per s); interval received p50 "
          f"{np.percentile(recv, 50):.3f} ms, p99 {np.percentile(recv, 99):.3f} ms, max {recv.max():.2f} ms "
          f"(goal p99 <= 2 ms); sent p50 {np.percentile(sent, 50):.3f}, p99 {np.percentile(sent, 99):.3f} ms; "
          f"CPU {cpu:.1f} s = {cpu / wall:.0%} of one core (cell, server and log together); the longest gaps are "
          "the link wait and the tracker settling at each end of a leg")
    b.close()
    return {"p99_ms": float(np.percentile(recv, 99)), "cpu": cpu / wall}


def main(argv=None):  # noqa: C901
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true", help="40 fuzzed plans, 10 s of load")
    args = p.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="bench_cell_"))
    rows = fuzz(40 if args.quick else 200, tmp)
    plan = dot_plan()
    out = reach(tmp, plan)
    stopping(tmp)
    authenticated(tmp)
    print("\n5. nothing lost: datagrams received that are not in the command log: "
          f"{int(rows['unlogged'].sum())} over the fuzzed plans, "
          + ", ".join(f"{int(v['unlogged'])} on the {k} link" for k, v in out.items()))
    load(tmp, 10.0 if args.quick else 60.0)


if __name__ == "__main__":
    main()
