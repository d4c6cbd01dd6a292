"""``python -m toolkit.robot.cell``: send one approved plan to a RAVEN II.

    python -m toolkit.robot.cell --host H --port P --plan plans.json --approval approval.json [--arm]

Without ``--arm`` it is a dry run: every packet is encoded, checked by the gate and logged,
and nothing is sent. The plan file is one :func:`toolkit.planning.save_plans` wrote (the
procedure's, or notebook 07's); the plan executed is the one in it that the approval matches,
to the last bit, and none is executed when none matches.

The cell closes its loop on a stereo tracker. ``--tracker module:function`` names a function
that returns the lab's calibrated tracker (``measure()``, ``reset()``). ``--stand-in`` instead
starts the simulated bench: a stand-in RAVEN on ``--host``/``--port`` (loopback; port 0 picks
one) moving the simulated arm, watched by the simulated webcams.

Exit status: 0 when the plan was executed (or dry-run) to the end, 1 when it stopped early
(the reason is printed and logged), 2 for a usage or approval error.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import importlib
import sys
from pathlib import Path

import numpy as np

from ...planning.io import load_plans
from ..approval import Approval
from . import NotApproved, RavenItpRobot, cavity_workspace, send_plan
from ..gate import SafetyGate


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m toolkit.robot.cell", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--host", required=True, help="the RAVEN's address")
    p.add_argument("--port", type=int, default=36000, help="its network command port (default 36000)")
    p.add_argument("--plan", required=True, type=Path, help="plans file (toolkit.planning.save_plans)")
    p.add_argument("--approval", required=True, type=Path, help="approval file (toolkit.robot.Approval.save)")
    p.add_argument("--arm", action="store_true", help="send packets (default: dry run)")
    p.add_argument("--log", type=Path, default=None, help="command log (default cell_<time>.jsonl here)")
    p.add_argument("--tracker", default=None, help="module:function returning the lab's tracker")
    p.add_argument("--stand-in", action="store_true", help="run against the simulated bench")
    p.add_argument("--phantom", default="default", help="the stand-in's phantom (default 'default')")
    p.add_argument("--workspace", default=None,
                   help="gate box 'xmin,ymin,zmin,xmax,ymax,zmax' in mm (default: the stand-in's cavity)")
    p.add_argument("--rate-hz", type=float, default=100.0, help="packets per second (default 100)")
    p.add_argument("--max-speed", type=float, default=5.0, help="the gate's speed limit, mm/s (default 5)")
    p.add_argument("--hmac-key-file", type=Path, default=None,
                   help="authenticated datagrams with this key (not for a stock RAVEN)")
    return p


def _plan_for(approval: Approval, path: Path):
    plans = load_plans(path)
    for rid, ps in plans.items():
        for rank, plan in enumerate(ps, 1):
            if approval.matches(plan):
                return rid, rank, plan
    n = sum(len(ps) for ps in plans.values())
    raise NotApproved(f"none of the {n} plan(s) in {path} matches the approval by {approval.approved_by} at "
                      f"{approval.approved_at} (digest {approval.digest[:12]}...): refusing to execute")


def _tracker_from(spec: str):
    module, _, name = spec.partition(":")
    if not module or not name:
        raise ValueError(f"--tracker must be module:function, got {spec!r}")
    return getattr(importlib.import_module(module), name)()


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        approval = Approval.load(args.approval)
        rid, rank, plan = _plan_for(approval, args.plan)
    except (NotApproved, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not args.stand_in and args.tracker is None:
        print("error: the cell closes its loop on a tracker: give --tracker module:function (the lab's "
              "calibrated webcams), or --stand-in for the simulated bench", file=sys.stderr)
        return 2
    key = args.hmac_key_file.read_bytes().strip() if args.hmac_key_file else None
    log = args.log or Path(f"cell_{_dt.datetime.now().strftime('%Y%m%d_%H%M%S')}.jsonl")
    world = server = None
    try:
        if args.stand_in:
            from ...phantom import load_phantom
            from ...sim import World
            from ..clock import SimClock
            from ..server import ItpServer

            world = World(load_phantom(args.phantom))
            clock = SimClock(world.robot)
            server = ItpServer(world.robot, host=args.host, port=args.port, clock=clock.now, hmac_key=key).start()
            address, tracker, sfe = server.address, world.stereo_tracker(), world
            print(f"stand-in RAVEN II listening on {address[0]}:{address[1]} (phantom {args.phantom!r})")
        else:
            clock, address, tracker, sfe = None, (args.host, args.port), _tracker_from(args.tracker), None
        if args.workspace is not None:
            v = [float(x) for x in args.workspace.split(",")]
            if len(v) != 6:
                raise ValueError(f"--workspace must be six numbers, got {args.workspace!r}")
            box = (v[:3], v[3:])
        elif world is not None:
            box = cavity_workspace(world.phantom)
        else:
            raise ValueError("--workspace is needed for a real robot (the cavity plus a margin, in mm)")
        zones = tuple(plan.forbidden_zones)
        gate = SafetyGate(box, forbidden_zones=zones, max_speed_mm_s=args.max_speed)
        with RavenItpRobot(address, tracker, gate=gate, log_path=log, hmac_key=key, clock=clock,
                           rate_hz=args.rate_hz) as cell:
            if args.arm:
                cell.arm()
            mode = "ARMED" if args.arm else "dry run (nothing sent; --arm to send)"
            n_via = sum(len(np.asarray(s).reshape(-1, 3)) for s in plan.segments)
            print(f"plan: residue {rid}, rank {rank}, {plan.pattern}, {n_via} via-points; approved by "
                  f"{approval.approved_by} at {approval.approved_at}\nmode: {mode}")
            truth = (lambda: world.robot.true_tip_pose()[:3, 3]) if world is not None and args.arm else None
            ex = send_plan(cell, plan, approval, tracker=tracker, sfe=sfe, truth=truth)
            status = cell.status()
        print(f"result: {ex.reason}; {len(ex.via_points)} via-points, tracked path RMS {ex.path_rms_mm:.3f} mm"
              + (f", true {ex.true_path_rms_mm:.3f} mm" if np.isfinite(ex.true_path_rms_mm) else "")
              + f", {ex.time_s:.1f} s {'robot' if args.arm else 'of dry-run'} time")
        print(f"packets: {status['sent']} sent, {status['dry_run']} dry-run, {status['refused']} refused, "
              f"{status['clamped']} clamped, {status['faults']} faults; log {log}")
        if server is not None:
            print(f"stand-in received {len(server.receive_log)} datagrams, applied {server.stats.applied}")
        return 0 if ex.completed else 1
    except (ValueError, TypeError, OSError, NotApproved) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        if server is not None:
            server.stop()
        if world is not None:
            world.close()


if __name__ == "__main__":
    sys.exit(main())
