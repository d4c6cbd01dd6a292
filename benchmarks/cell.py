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
7. **As fast as direct.** Each residue's first-ranked plan on the default phantom and on
   ``make_phantom(7)``, executed with stereo and SFE feedback on a fresh bench, directly and
   through the cell (registered by its own probes, the arm's base turned and tilted), on a clean
   link and at 20 % loss with 20 ms jitter: robot time as a ratio, and every via-point's true
   error.
8. **No stalls.** Full procedures through the cell, ten on each phantom (seeds 0-9), two at a
   time: faults by kind, "robot not responding" above all, and whether each run succeeded on
   the simulator's tissue; and one direct run of each for the robot time.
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

from concurrent.futures import ProcessPoolExecutor

from toolkit.control import execute_plan
from toolkit.phantom import load_phantom, make_phantom
from toolkit.planning import plan_residue
from toolkit.cell import send_plan
from toolkit.robot import Approval, MotionRefused
from toolkit.robot.commandlog import read_log
from toolkit.bench.faults import FrozenTracker, Spoofer, replay
from toolkit.bench.standin import StandIn
from toolkit.bench import PointBench
from toolkit.sim import World
from toolkit.bench.point import fuzz_trial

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
            bench.register()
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
    cell.arm(b.exact_registration())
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
    cell.arm(b.exact_registration())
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
    cell.arm(b.exact_registration())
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
    cell.arm(b.exact_registration())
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


def first_plans(phantom) -> list:
    """Each residue's first-ranked plan, planned from the truth: the same plans for both executors."""
    out = []
    for r in phantom.residues:
        plans = plan_residue(r.contour, np.vstack([r.interior, phantom.sample_surface(30000, seed=0)]))
        out.append(plans[0])
    return out


def _execute_all(phantom, plans, tmp: Path, *, cell: bool, proxy=None) -> dict:
    truth_rows = []
    with World(phantom, seed=0) as world:
        truth = lambda: world.robot.true_tip_pose()[:3, 3]  # noqa: E731
        t0 = world.robot.time
        bench = None
        if cell:
            bench = StandIn(world, log_path=tmp / f"vs_{phantom.name}_{proxy is not None}.jsonl", proxy=proxy)
            bench.register()
            bench.cell.arm()
            t0 = world.robot.time  # the registration is bring-up, once per session: not the plans' time
        tracker = bench.tracker if cell else world.stereo_tracker()
        robot_s, reasons = 0.0, []
        for plan in plans:
            if cell:
                ex = send_plan(bench.cell, plan, Approval.of(plan, "benchmark"), tracker=tracker, sfe=world, truth=truth)
            else:
                ex = execute_plan(world.robot, tracker, plan, sfe=world, truth=truth)
            robot_s += ex.time_s
            reasons.append(ex.reason)
            truth_rows += [np.linalg.norm(np.subtract(v.true, v.target)) for v in ex.via_points]
        outcome = world.tissue.outcome()
        faults = bench.cell.counts["faults"] if cell else 0
        if bench is not None:
            bench.close()
    err = np.array(truth_rows)
    return {"robot s": robot_s, "total s": world.robot.time - t0, "done": all(r == "done" for r in reasons),
            "via-points": len(err), "true max mm": err.max(), "true mean mm": err.mean(),
            "within 0.5 mm": float(np.mean(err <= 0.5)), "healthy mm2": outcome.healthy_removed_mm2,
            "tumor left %": 100.0 * sum(outcome.residual_tumor_mm2.values()) / sum(outcome.initial_tumor_mm2.values()),
            "faults": faults}


def cell_vs_direct(tmp: Path) -> pd.DataFrame:
    print("\n7. the same plans, directly and through the cell (stereo + SFE feedback, true tip at every via-point):")
    rows = {}
    for phantom in (load_phantom(), make_phantom(7)):
        plans = first_plans(phantom)
        direct = _execute_all(phantom, plans, tmp, cell=False)
        rows[(phantom.name, "direct")] = direct
        for link, proxy in [("cell, clean link", None), ("cell, 20 % loss, 20 ms jitter",
                                                          {"loss": 0.2, "jitter_s": 0.02, "seed": 7})]:
            r = _execute_all(phantom, plans, tmp, cell=True, proxy=proxy)
            r["x direct"] = r["robot s"] / direct["robot s"]
            rows[(phantom.name, link)] = r
        rows[(phantom.name, "direct")]["x direct"] = 1.0
    df = pd.DataFrame(rows).T
    print(df.to_string(float_format=lambda v: f"{v:.3f}"))
    print("   goals: through the cell <= 1.3x direct on a clean link, <= 1.6x at 20 % loss and 20 ms jitter, every "
          "via-point within 0.5 mm of its target (true tip)")
    return df


def _full_run(job) -> dict:
    """One whole procedure through the cell (or directly), on its own process."""
    import tempfile as _t

    from toolkit.evaluation import judged_procedure
    from toolkit.procedure import ProcedureOptions
    from toolkit.cell import cell_executor

    name, seed, through_cell = job
    phantom = load_phantom() if name == "default" else make_phantom(int(name.split()[-1]))
    tmp = Path(_t.mkdtemp(prefix="stall_"))
    with World(phantom, seed=seed) as world:
        executor, bench = None, None
        if through_cell:
            bench = StandIn(world, log_path=tmp / "cell.jsonl")
            bench.register()
            bench.cell.arm()
            executor = cell_executor(bench.cell)
        t0 = world.robot.time
        result = judged_procedure(world, options=ProcedureOptions(tick_hz=None), executor=executor)
        robot_s = world.robot.time - t0
        faults = []
        if bench is not None:
            faults = [r["what"] for r in read_log(bench.cell.log.path) if r["event"] == "fault"]
            bench.close()
        return {"phantom": name, "seed": seed, "cell": through_cell, "status": result.status.name,
                "success": bool(result.outcome.success), "rounds": len(result.rounds),
                "aborted": sum(bool(r.get("aborted")) for r in result.rounds), "robot s": robot_s,
                "faults": len(faults), "stalls": sum("not responding" in f for f in faults),
                "fault kinds": "; ".join(sorted({f.split(":")[0] for f in faults}))}


def stalls(n: int) -> pd.DataFrame:
    print(f"\n8. full procedures through the cell: {n} on each phantom, and one direct run of each:")
    jobs = [(name, seed, True) for name in ("default", "make_phantom 7") for seed in range(n)]
    jobs += [("default", 0, False), ("make_phantom 7", 0, False)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        df = pd.DataFrame(list(pool.map(_full_run, jobs)))
    print(df.to_string(index=False, float_format=lambda v: f"{v:.1f}"))
    for name in ("default", "make_phantom 7"):
        c = df[(df.phantom == name) & df.cell]
        d = df[(df.phantom == name) & ~df.cell]
        print(f"   {name}: {len(c)} runs through the cell, {int(c.stalls.sum())} stalls, {int(c.faults.sum())} faults, "
              f"{int(c.success.sum())} succeeded on the tissue; robot time median {c['robot s'].median():.0f} s "
              f"against {d['robot s'].iloc[0]:.0f} s direct (seed 0): {c['robot s'].median() / d['robot s'].iloc[0]:.2f}x")
    return df


def main(argv=None):  # noqa: C901
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true", help="40 fuzzed plans, 10 s of load, 2 full runs per phantom")
    p.add_argument("--only", choices=("fuzz", "direct", "stalls"), default=None, help="run one part only")
    args = p.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="bench_cell_"))
    if args.only == "direct":
        return cell_vs_direct(tmp)
    if args.only == "stalls":
        return stalls(2 if args.quick else 10)
    rows = fuzz(40 if args.quick else 200, tmp)
    plan = dot_plan()
    out = reach(tmp, plan)
    stopping(tmp)
    authenticated(tmp)
    print("\n5. nothing lost: datagrams received that are not in the command log: "
          f"{int(rows['unlogged'].sum())} over the fuzzed plans, "
          + ", ".join(f"{int(v['unlogged'])} on the {k} link" for k, v in out.items()))
    load(tmp, 10.0 if args.quick else 60.0)
    if args.only != "fuzz":
        cell_vs_direct(tmp)
        stalls(2 if args.quick else 10)


if __name__ == "__main__":
    main()
