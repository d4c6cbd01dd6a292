"""``python -m toolkit.cell``: send one approved plan to a RAVEN II.

    python -m toolkit.cell --host H --port P --plan plans.json --approval approval.json [--arm]

Without ``--arm`` it is a dry run: every packet is encoded, checked by the gate and logged,
and nothing is sent. The plan file is one :func:`toolkit.planning.save_plans` wrote (the
procedure's, or notebook 07's); the plan executed is the one in it that the approval matches,
to the last bit, and none is executed when none matches.

The cell closes its loop on a stereo tracker. ``--lab lab.json`` (:class:`toolkit.sensors.Lab`)
builds it from the lab's file: the webcams through ``cv2.VideoCapture``, their calibration,
the adapter's markers; the SFE too, and the robot's address, arm, build, registration and the
gate's workspace, each unless given on the command line. ``--tracker module:function`` stays
as the escape hatch: a function that returns the lab's calibrated tracker (``measure()``,
``reset()``). ``--stand-in`` instead
starts the simulated bench: a stand-in RAVEN on ``--host``/``--port`` (loopback; port 0 picks
one) moving the simulated arm (upstream's ITP mapping, its base turned and tilted), watched by
the simulated webcams.

Before it is armed, the cell must know which way the arm's ITP increments move the tool:
``--registration FILE`` loads a registration saved earlier (:class:`toolkit.robot.ItpRegistration`),
``--register`` measures one first with small, slow, gated probes
(:func:`toolkit.robot.register_itp`), and ``--save-registration FILE`` keeps it. A lab's
bring-up: ``--register --save-registration reg.json`` (the tool standing still in the cavity),
a dry run, then ``--arm --registration reg.json``.

Exit status: 0 when the plan was executed (or dry-run) to the end, 1 when it stopped early
(the reason is printed and logged), 2 for a usage, file or approval error (one line, naming
what was wrong).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import importlib
import sys
from pathlib import Path

import numpy as np

from ..planning.io import load_plans
from ..robot.approval import Approval
from ..robot.gate import SafetyGate
from ..robot.interface import MotionRefused
from ..robot.itp_robot import RavenItpRobot, cavity_workspace
from ..robot.mapping import BUILDS
from ..robot.bringup import register_itp
from ..robot.registration import ItpRegistration, NotRegistered, RegistrationFailed
from ..sensors.video import CameraError
from ..tool import tool_of
from . import NotApproved, send_plan


class UsageError(ValueError):
    """A bad input of the command line: printed as one line, exit status 2."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m toolkit.cell", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--lab", type=Path, default=None,
                   help="the lab file (toolkit.sensors.Lab): cameras, calibrations, adapter, SFE, robot, gate")
    p.add_argument("--host", default=None, help="the RAVEN's address (default: the lab file's)")
    p.add_argument("--port", type=int, default=None, help="its network command port (default: the lab file's, or 36000)")
    p.add_argument("--plan", required=True, type=Path, help="plans file (toolkit.planning.save_plans)")
    p.add_argument("--approval", required=True, type=Path, help="approval file (toolkit.robot.Approval.save)")
    p.add_argument("--arm", action="store_true", help="send packets (default: dry run)")
    p.add_argument("--log", type=Path, default=None, help="command log (default cell_<time>.jsonl here)")
    p.add_argument("--tracker", default=None, help="module:function returning the lab's tracker")
    p.add_argument("--stand-in", action="store_true", help="run against the simulated bench")
    p.add_argument("--phantom", default="default", help="the stand-in's phantom (default 'default')")
    p.add_argument("--workspace", default=None,
                   help="gate box 'xmin,ymin,zmin,xmax,ymax,zmax' in mm (default: the stand-in's cavity)")
    p.add_argument("--rate-hz", type=float, default=50.0, help="packets per second (default 50)")
    p.add_argument("--max-speed", type=float, default=None,
                   help="the gate's speed limit, mm/s (default: the lab file's, or 5)")
    p.add_argument("--hmac-key-file", type=Path, default=None,
                   help="authenticated datagrams with this key (not for a stock RAVEN)")
    p.add_argument("--registration", type=Path, default=None,
                   help="the arm's ITP registration (toolkit.robot.ItpRegistration.save)")
    p.add_argument("--register", action="store_true",
                   help="measure the ITP registration first, with small gated probes (the cell stays disarmed)")
    p.add_argument("--save-registration", type=Path, default=None, help="write the registration used to this file")
    p.add_argument("--build", choices=BUILDS, default=None,
                   help="the RAVEN's build: its ITP mapping (default: the lab file's, or 'default'; "
                        "'orientation_v' for ORIENTATION_V)")
    p.add_argument("--robot-arm", type=int, choices=(0, 1), default=None,
                   help="0 the gold arm, 1 the green (default: the lab file's, or 0)")
    return p


def _plan_for(approval: Approval, path: Path):
    try:
        plans = load_plans(path)
    except (ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"{path} is not a plans file: {exc}") from None
    for rid, ps in plans.items():
        for rank, plan in enumerate(ps, 1):
            if approval.matches(plan):
                return rid, rank, plan
    n = sum(len(ps) for ps in plans.values())
    raise NotApproved(f"none of the {n} plan(s) in {path} matches the approval by {approval.approved_by} at "
                      f"{approval.approved_at} (digest {approval.digest[:12]}...): refusing to execute")


def _tracker_from(spec: str):
    """The lab's tracker from ``module:function`` (UsageError, one line, for anything wrong)."""
    module, _, name = spec.partition(":")
    if not module or not name:
        raise UsageError(f"--tracker must be module:function, got {spec!r}")
    try:
        found = importlib.import_module(module)
    except Exception as exc:  # ImportError, or the module's own error while importing
        raise UsageError(f"--tracker {spec}: cannot import {module!r} ({type(exc).__name__}: {exc})") from None
    make = getattr(found, name, None)
    if not callable(make):
        raise UsageError(f"--tracker {spec}: module {module!r} has no function {name!r}")
    try:
        tracker = make()
    except Exception as exc:
        raise UsageError(f"--tracker {spec}: {name}() raised {type(exc).__name__}: {exc}") from None
    for method in ("measure", "reset"):
        if not callable(getattr(tracker, method, None)):
            raise UsageError(f"--tracker {spec}: {name}() returned a {type(tracker).__name__} without {method}()")
    return tracker


def _defaults(args, lab) -> None:
    """What the command line leaves out comes from the lab file, then from the defaults."""
    for name, from_lab, default in (("host", lab and lab.address[0], None), ("port", lab and lab.address[1], 36000),
                                    ("build", lab and lab.build, "default"), ("robot_arm", lab and lab.arm, 0)):
        if getattr(args, name) is None:
            setattr(args, name, from_lab if lab is not None else default)
    if args.host is None and args.stand_in:
        args.host = "127.0.0.1"


def _read_key(path: Path) -> bytes:
    try:
        key = path.read_bytes().strip()
    except OSError as exc:
        raise UsageError(f"--hmac-key-file {path}: {exc.strerror or exc}") from None
    if len(key) < 16:
        raise UsageError(f"--hmac-key-file {path}: the key must be at least 16 bytes, got {len(key)}")
    return key


def _registration(args, cell, tracker) -> None:
    """Give the cell its registration: loaded, or measured (then disarmed), and saved if asked."""
    if args.registration is not None:
        try:
            cell.registration = ItpRegistration.load(args.registration)
        except OSError as exc:
            raise UsageError(f"--registration {args.registration}: {exc.strerror or exc}") from None
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        print(f"registration: {cell.registration!r}")
    if args.register:
        reg = register_itp(cell, tracker)
        print(f"registration measured: {reg.probes} probe legs, residual {reg.residual_mm:.3f} mm, scale "
              f"{reg.scale:.3f}; the cell is disarmed")
    if args.save_registration is not None and cell.registration is not None:
        try:
            cell.registration.save(args.save_registration)
        except OSError as exc:
            raise UsageError(f"--save-registration {args.save_registration}: {exc.strerror or exc}") from None
        print(f"registration saved to {args.save_registration}")


def _inputs(args):
    """The approval, the plan it matches and the lab file: ``(approval, rid, rank, plan, lab)``,
    or an exit status 2 after a one-line error."""
    try:
        approval = Approval.load(args.approval)
        rid, rank, plan = _plan_for(approval, args.plan)
    except OSError as exc:
        print(f"error: {exc.filename or args.approval}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except (NotApproved, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    lab = None
    if args.lab is not None:
        from ..sensors import Lab

        try:
            lab = Lab.load(args.lab)
        except (OSError, ValueError) as exc:
            print(f"error: --lab {args.lab}: {exc}", file=sys.stderr)
            return 2
    if not args.stand_in and args.tracker is None and lab is None:
        print("error: the cell closes its loop on a tracker: give --lab lab.json (the lab's cameras and "
              "calibrations), --tracker module:function, or --stand-in for the simulated bench", file=sys.stderr)
        return 2
    return approval, rid, rank, plan, lab


def _stand_in(args, key):
    """The simulated bench for ``--stand-in``: ``(world, server, clock, address, tracker, sfe)``."""
    from ..bench.server import ItpServer
    from ..bench.standin import BENCH_WORLD_FROM_BASE
    from ..phantom import load_phantom
    from ..robot.clock import SimClock
    from ..sim import World

    world = World(load_phantom(args.phantom))
    try:
        clock = SimClock(world.robot)
        server = ItpServer(world.robot, host=args.host, port=args.port, clock=clock.now, hmac_key=key,
                           build=args.build, world_from_base=BENCH_WORLD_FROM_BASE).start()
    except BaseException:  # nothing left running: the caller never saw the world
        world.close()
        raise
    clock.attach(server)
    print(f"stand-in RAVEN II listening on {server.address[0]}:{server.address[1]} (phantom {args.phantom!r}, "
          f"build {args.build!r})")
    return world, server, clock, server.address, world.stereo_tracker(), world


def _workspace(args, world, lab):
    """The gate's box: ``--workspace``, the simulated cavity's, or the lab file's."""
    if args.workspace is not None:
        try:
            v = [float(x) for x in args.workspace.split(",")]
        except ValueError:
            v = []
        if len(v) != 6:
            raise UsageError(f"--workspace must be six numbers 'xmin,ymin,zmin,xmax,ymax,zmax' [mm], "
                             f"got {args.workspace!r}")
        return v[:3], v[3:]
    if world is not None:
        return cavity_workspace(world.phantom)
    if lab is not None and lab.workspace is not None:
        return lab.workspace
    raise UsageError("--workspace is needed for a real robot (the cavity plus a margin, in mm), or a lab "
                     "file with one")


def _report(args, ex, status, server, log) -> None:
    print(f"result: {ex.why}; {len(ex.via_points)} via-points, tracked path RMS {ex.path_rms_mm:.3f} mm"
          + (f", true {ex.true_path_rms_mm:.3f} mm" if np.isfinite(ex.true_path_rms_mm) else "")
          + f", {ex.time_s:.1f} s {'robot' if args.arm else 'of dry-run'} time")
    print(f"packets: {status['sent']} sent, {status['dry_run']} dry-run, {status['refused']} refused, "
          f"{status['clamped']} clamped, {status['faults']} faults; log {log}")
    if server is not None:
        print(f"stand-in received {len(server.receive_log)} datagrams, applied {server.stats.applied}")


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    got = _inputs(args)
    if isinstance(got, int):
        return got
    approval, rid, rank, plan, lab = got
    _defaults(args, lab)
    log = args.log or Path(f"cell_{_dt.datetime.now().strftime('%Y%m%d_%H%M%S')}.jsonl")
    world = server = tracker = sfe = None
    try:
        key = _read_key(args.hmac_key_file) if args.hmac_key_file else None
        if args.arm and not (args.register or args.registration or args.stand_in
                             or (lab is not None and lab.registration is not None)):
            raise UsageError("--arm needs the arm's ITP registration: --registration FILE, or --register to measure it")
        if args.stand_in:
            world, server, clock, address, tracker, sfe = _stand_in(args, key)
        else:
            if args.host is None:
                raise UsageError("--host is needed (or a lab file with the robot's address)")
            clock, address, sfe = None, (args.host, args.port), None
            # the escape hatch first: a lab's own code builds the tracker
            tracker = _tracker_from(args.tracker) if args.tracker is not None else lab.tracker()
            if lab is not None:
                sfe = lab.sfe_camera()
        box = _workspace(args, world, lab)
        options = dict(lab.gate_options) if lab is not None else {}
        options["max_speed_mm_s"] = args.max_speed if args.max_speed is not None else options.get("max_speed_mm_s", 5.0)
        gate = SafetyGate(box, forbidden_zones=tuple(plan.forbidden_zones), tool=tool_of(plan), **options)
        with RavenItpRobot(address, tracker, gate=gate, log_path=log, hmac_key=key, clock=clock,
                           rate_hz=args.rate_hz, arm=args.robot_arm, build=args.build) as cell:
            if args.stand_in and args.arm and not (args.register or args.registration):
                args.register = True  # the simulated bench is brought up as a lab's: measured first
            if lab is not None and lab.registration is not None and args.registration is None:
                cell.registration = lab.registration
                print(f"registration (from the lab file): {cell.registration!r}")
            _registration(args, cell, tracker)
            if args.arm:
                cell.arm()
            mode = "ARMED" if args.arm else "dry run (nothing sent; --arm to send)"
            n_via = sum(len(np.asarray(s).reshape(-1, 3)) for s in plan.segments)
            print(f"plan: residue {rid}, rank {rank}, {plan.pattern}, {n_via} via-points; approved by "
                  f"{approval.approved_by} at {approval.approved_at}\nmode: {mode}")
            truth = (lambda: world.robot.true_tip_pose()[:3, 3]) if world is not None and args.arm else None
            ex = send_plan(cell, plan, approval, tracker=tracker, sfe=sfe, truth=truth)
            status = cell.status()
        _report(args, ex, status, server, log)
        return 0 if ex.completed else 1
    except (RegistrationFailed, MotionRefused) as exc:
        print(f"stopped: {exc}", file=sys.stderr)
        return 1
    except (UsageError, NotRegistered, NotApproved, ValueError, TypeError, CameraError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {exc.filename + ': ' if exc.filename else ''}{exc.strerror or exc}", file=sys.stderr)
        return 2
    finally:
        for device in (getattr(tracker, "cameras", None), sfe):  # the lab's cameras and SFE, released
            if device is not None and device is not world and callable(getattr(device, "close", None)):
                device.close()
        if server is not None:
            server.stop()
        if world is not None:
            world.close()


if __name__ == "__main__":
    sys.exit(main())
