"""The main job: ``python -m toolkit`` (``make demo``).

The job runs the whole procedure of thesis Fig. 2.4 (``toolkit.procedure.run_procedure``) on the
simulated bench, with ``AutoSurgeon`` (or, with ``--interactive``, a terminal prompt at every
residue), and then reports what it did, judged against the phantom's ground truth:

1. build the phantom (the built-in default unless told otherwise), and report its residues;
2. run the procedure: calibrate the webcam pair and register it with the board on the rim
   (§5.2.2); then, round after round until the check finds no tumor: scan the cavity (7x7 at
   4 mm, poses from the stereo tracker), reconstruct it, localize the residues, plan each one,
   let the surgeon choose, execute with stereo + SFE feedback (§5.3), and check by fluorescence;
3. report the scan, the reconstruction against the true surface, the segmentation of every
   frame, the localization against the true residues, the plans with their coverage of the true
   residues, and the execution with the outcome in ground truth: tumor left per residue,
   healthy tissue removed, wall collisions; and, from the stored Monte-Carlo run
   (``make trials``), how often the procedure succeeds over 100 randomized trials;
4. write the figures (scan sheet, point cloud as in Fig. 6.6, plans, executed paths), the plans
   as JSON, the point cloud as PLY, and ``report.html``, one self-contained page with them all.

With ``--cell`` every approved plan is executed through the hardware cell instead
(``toolkit.robot.RavenItpRobot`` and ``send_plan``): ITP datagrams over loopback to a stand-in
RAVEN II that moves the simulated arm, behind the safety gate, only with the surgeon's
approval, with every packet in ``out/cell.jsonl``.

At the end it prints the time per subtask (robot and wall, as in Table 6.1), the procedure's tree
with every node's status, and saves the tick logs. A step that fails stops the job with its
traceback and a non-zero exit code.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from ._cli import nonnegative_int, writable_dir

__all__ = ["main", "job_tree", "summarize"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m toolkit", description=__doc__.split("\n\n")[0])
    src = p.add_mutually_exclusive_group()
    src.add_argument("--phantom", default="default", help="phantom name in phantoms/ or a .json path (default: default)")
    src.add_argument("--seed", type=nonnegative_int, help="use a random phantom drawn from this seed instead")
    p.add_argument("--out", type=writable_dir, default="out", help="folder for figures and exports (default: out)")
    p.add_argument("--interactive", action="store_true",
                   help="ask at the terminal which plan to execute for every residue (default: the best ranked)")
    p.add_argument("--cell", action="store_true",
                   help="execute through the hardware cell: ITP to a stand-in RAVEN II, behind the safety gate")
    p.add_argument("--segmentation-options", default=None, metavar="FILE",
                   help="segmentation options for the check and the SFE correction (the tuner's JSON export, "
                        "notebook 03)")
    return p


def _build_phantom(bb) -> bool:
    from .phantom import load_phantom, make_phantom

    t0 = time.perf_counter()
    phantom = make_phantom(bb["seed"]) if bb["seed"] is not None else load_phantom(bb["phantom_name"])
    bb["phantom"] = phantom
    print(f"{phantom!r}")
    print(f"  rim radius {phantom.rim_radius_mm:.2f} mm, floor z = {float(phantom.height(0.0, 0.0)):.2f} mm, "
          f"texture {phantom.texture.shape[1]}x{phantom.texture.shape[0]} px ({phantom.px_per_mm:g} px/mm), "
          f"built in {time.perf_counter() - t0:.2f} s\n")
    return True


def _report_residues(bb) -> bool:
    import pandas as pd

    from .viz import phantom_figure, residue_table

    phantom = bb["phantom"]
    table = residue_table(phantom.residues)[["shape", "area_mm2", "eq_diameter_mm", "circularity",
                                             "centre_x_mm", "centre_y_mm", "centre_z_mm"]]
    with pd.option_context("display.width", 120, "display.float_format", "{:.3f}".format):
        print("Residues (measured on each residue's guidance plane):")
        print(table.to_string())
    _save(phantom_figure(phantom), bb["out"] / f"phantom_{phantom.name}.png", bb, "phantom")
    return True


def _run_procedure(bb) -> bool:
    """The whole procedure of Fig. 2.4 on the simulated bench (default error model)."""
    from .evaluation import judged_procedure
    from .procedure import AutoSurgeon, ProcedureOptions, TerminalSurgeon
    from .sim import World

    t0 = time.perf_counter()
    world = World(bb["phantom"], seed=0)  # pybullet bench, default error model
    bb["world"] = world
    surgeon = TerminalSurgeon() if bb.get("interactive") else AutoSurgeon()
    executor = None
    if bb.get("cell"):
        from .robot import ItpRegistration
        from .cell import cell_executor
        from .bench.standin import StandIn

        stand_in = bb["stand_in"] = StandIn(world, log_path=bb["out"] / "cell.jsonl")
        t_reg = world.robot.time
        reg = stand_in.register()  # as a lab brings up a cell: measure the frames, then arm
        truth = ItpRegistration.of_base(stand_in.server.world_from_base[0], build=stand_in.server.build)
        bb["registration_s"] = world.robot.time - t_reg
        print(f"ITP registration: {reg.probes} probe legs through the gate in {bb['registration_s']:.1f} s of robot "
              f"time; residual {reg.residual_mm:.3f} mm, scale {reg.scale:.3f}, "
              f"{np.degrees(reg.angle_to(truth)):.2f} deg from the stand-in's true base frame")
        stand_in.cell.arm()
        executor = cell_executor(stand_in.cell)
    t_robot = world.robot.time
    options = ProcedureOptions(tick_hz=None, segmentation_options=bb.get("segmentation_options"))
    result = judged_procedure(world, surgeon=surgeon, options=options, out=bb["out"],
                           progress=not bb.get("interactive"), executor=executor)  # bars would garble the prompt
    bb["result"] = result
    if bb.get("cell"):
        _report_cell(bb["stand_in"])
    cal, _, reg_rms = world.stereo_calibration
    print(f"Stereo webcams: calibrated from {cal.n_views} chessboard views (reprojection RMS {cal.rms_px:.3f} px, "
          f"baseline {cal.baseline_mm:.1f} mm) and registered with the rim board (fit RMS {reg_rms:.3f} mm)")
    aborted = [r for r in result.rounds if r.get("aborted")]
    print(f"Procedure ({surgeon!r}): {result.status.name} after {len(result.rounds)} round(s)"
          + (f" ({len(aborted)} aborted: " + "; ".join(f"round {r['round']}: {r['aborted']}" for r in aborted) + ")"
             if aborted else "") + ", "
          f"{world.robot.time - t_robot:.0f} s of robot time, {time.perf_counter() - t0:.1f} s wall"
          + (f"; halted: {result.halted}" if result.halted else "") + "\n")
    proc = result.tree.blackboard
    if not result.rounds:
        return False
    first = result.rounds[0]
    bb["frames"], bb["reconstruction"], bb["surface"] = proc.get("frames"), proc.get("model"), proc.get("surface")
    bb["residues"] = first["residues"]
    bb["plans"] = first["plans"]
    bb["executions"] = {rid: ex for rnd in result.rounds for rid, ex in rnd["execution"].items()}
    bb["outcome"] = result.tissue
    return bool(bb["frames"])


def _report_cell(stand_in) -> None:
    """What went through the hardware cell, judged on the stand-in's own receive log."""
    from .robot.commandlog import read_log

    cell, server = stand_in.cell, stand_in.server
    cell.disarm("procedure done")
    records = read_log(cell.log.path)
    sent = {r["digest"] for r in records if r["event"] == "sent"}
    plans = [r for r in records if r["event"] == "plan"]
    unlogged = sum(r["digest"] not in sent for r in server.receive_log)
    print(f"Hardware cell: {len(plans)} approved plan(s) sent to the stand-in RAVEN II at "
          f"{server.address[0]}:{server.address[1]} (approved by {', '.join(sorted({p['approved_by'] for p in plans}))}); "
          f"{cell.counts['sent']} packets sent, {server.stats.applied} applied, {server.stats.gaps} gaps, "
          f"{cell.counts['refused']} refused by the gate, {cell.counts['faults']} faults; datagrams "
          f"received that are not in the command log: {unlogged}; log {cell.log.path}")
    stand_in.close()


def _report_scan(bb) -> bool:
    """Thesis Table 6.1: the 7x7 raster at 4 mm, each frame's pose measured by the stereo tracker."""
    import cv2
    import numpy as np

    from .viz import contact_sheet

    frames = bb["frames"]
    tracked = np.array([f.pose_error_mm for f in frames])
    scan = bb["result"].timings.query("action == 'scanning'")
    print(f"Scan: {len(frames)} SFE frames (7x7 at 4 mm) in {scan['wall_s'].iloc[-1]:.1f} s "
          f"({scan['robot_s'].iloc[-1]:.0f} s of robot time); tracked camera poses off by "
          f"{tracked.mean():.2f} mm on average (max {tracked.max():.2f})")
    sheet = bb["out"] / f"scan_{bb['phantom'].name}.png"
    _, png = cv2.imencode(".png", cv2.cvtColor(contact_sheet(frames), cv2.COLOR_RGB2BGR))
    sheet.write_bytes(png.tobytes())
    bb.setdefault("figures", {})["scan"] = png.tobytes()  # encoded once: the report embeds these bytes
    print(f"contact sheet: {sheet}\n")
    return True


def _timed(name, fn):
    """An action body that records its duration on the blackboard (the Table 6.1 column)."""
    def run(bb):
        t0 = time.perf_counter()
        ok = fn(bb)
        bb["timings"][name] = time.perf_counter() - t0
        return ok
    return run


def _reconstruct(bb) -> bool:
    """Thesis §4.1: the cavity's point cloud from the scan, and its TPS surface (eq. 4.15), against the truth."""
    import numpy as np

    phantom, frames = bb["phantom"], bb["frames"]
    rec, surface = bb["reconstruction"], bb["surface"]
    d = phantom.surface_distance(rec.points)
    before = np.mean([np.linalg.norm(f.world_from_camera[:3, 3] - f.true_world_from_camera[:3, 3]) for f in frames])
    after = np.mean([np.linalg.norm(T[:3, 3] - f.true_world_from_camera[:3, 3]) for T, f in zip(rec.poses, frames)])
    print(f"Reconstruction: {len(rec.points)} points ({int(rec.is_dense.sum())} from dense stereo), median "
          f"reprojection error {np.median(rec.errors):.2f} px; "
          + ", ".join(f"{k} {v:.2f} s" for k, v in rec.timings.items()))
    print(f"  against the true surface: RMS {np.sqrt(np.mean(d ** 2)):.3f} mm in the world frame (tracked camera "
          f"poses {before:.2f} mm off before bundle adjustment, {after:.2f} mm after; from the robot's believed poses "
          f"the map is 1.2-1.3 mm off, benchmarks/reconstruction.py)")
    print(f"  TPS surface (lambda = 1): {surface.z.shape[1]}x{surface.z.shape[0]} grid at "
          f"{surface.x[1] - surface.x[0]:.2f} mm, RMS residual {surface.rms_residual_mm:.3f} mm\n")
    return True


def _localize(bb) -> bool:
    """Thesis §4.3: residues on the surface from every frame's segmentation."""
    import pandas as pd

    from .viz import residue_comparison

    phantom = bb["phantom"]
    residues = bb["residues"]  # what the procedure's localization found in its first round
    table = residue_comparison(residues, phantom.residues)
    matched = set(table["true residue"]) if len(table) else set()
    print(f"Localization: {len(residues)} residue(s) found on the surface, {len(phantom.residues)} in the phantom "
          f"({len(phantom.residues) - len(matched)} missed, {len(residues) - len(matched)} extra)")
    with pd.option_context("display.width", 180, "display.float_format", "{:.3f}".format):
        print(table.to_string())
    print("  (the map is built on the tracked scan poses, so it is off by the tracker's error, tenths of a mm)\n")
    return bool(residues)


def _segment_frames(bb) -> bool:
    """Thesis §6.1.1 and §4.2: residues seen in each scan frame, and a fluorescence check per residue."""
    import cv2
    import numpy as np
    import pandas as pd

    from .geometry import project_points
    from .imaging import segment_color, segment_fluorescence
    from .sim import World
    from .viz import contact_sheet

    phantom, frames = bb["phantom"], bb["frames"]
    t0 = time.perf_counter()
    segs = [segment_color(f.image) for f in frames]
    ms = (time.perf_counter() - t0) / max(len(frames), 1) * 1e3
    rows, shown = [], []
    for k, (f, seg) in enumerate(zip(frames, segs)):
        K = f.intrinsics
        shares = {}
        for res in phantom.residues:  # ground truth: the share of each residue's area inside the field
            uv = project_points(np.vstack([res.contour, res.interior]), f.true_world_from_camera, K, distort=False)
            share = float(np.mean(np.hypot(uv[:, 0] - K.cx, uv[:, 1] - K.cy) <= 0.98 * min(K.cx, K.cy)))
            if share > 0:
                shares[res.id] = share
        centre = f.world_from_camera[:3, 3]
        rows.append({"frame": k, "x_mm": centre[0], "y_mm": centre[1], "regions": seg.n_regions,
                     "area_px": int(seg.mask.sum()),
                     "true residues in view": ", ".join(f"#{i} ({s:.0%})" for i, s in shares.items()) or "-",
                     "largest share": max(shares.values(), default=0.0)})
        img = f.image.copy()
        cv2.drawContours(img, [c.astype(np.int32)[:, None, :] for c in seg.contours], -1, (255, 255, 0), 3)
        shown.append(type(f)(img, f.world_from_camera, f.intrinsics, f.timestamp, f.true_world_from_camera))
    table = pd.DataFrame(rows)
    for axis in ("x_mm", "y_mm"):  # snap the believed camera centres to the scan's 4 mm grid
        v = table[axis].to_numpy()
        table[axis] = np.round(v.min() + np.round((v - v.min()) / 4.0) * 4.0, 1)
    seen = table["regions"] > 0
    some = table["largest share"] > 0
    much = table["largest share"] >= 0.05
    print(f"Segmentation (segment_color, §6.1.1): {len(frames)} frames at {ms:.1f} ms per frame; "
          f"residues seen in {int(seen.sum())} frames; a residue is in view in {int(some.sum())} "
          f"({int(much.sum())} with >= 5 % of its area); missed where >= 5 % in view: {int((much & ~seen).sum())}; "
          f"seen with nothing in view: {int((seen & ~some).sum())}")
    grid = table.pivot_table(index="y_mm", columns="x_mm", values="regions", aggfunc="sum")
    print("regions per frame, laid out like the scan (+y up; scan positions x, y in mm):")
    print(grid.sort_index(ascending=False).fillna(0).astype(int).to_string())
    with pd.option_context("display.width", 160, "display.float_format", "{:.1f}".format):
        print(table[seen | some].drop(columns="largest share").to_string(index=False))
    sheet = bb["out"] / f"segmentation_{phantom.name}.png"
    cv2.imwrite(str(sheet), cv2.cvtColor(contact_sheet(shown), cv2.COLOR_RGB2BGR))
    print(f"contact sheet with contours: {sheet}")

    with World(phantom, seed=0, error_model=None) as world:  # one fluorescence frame over each residue
        tb_rows = []
        for res in phantom.residues:
            world.robot.move_to(res.centroid + np.array([0.0, 0.0, 10.0]))
            frame = world.capture(fluorescence=True)
            segment_fluorescence(frame.image)  # the first call loads the compiled kernel; time the second
            t1 = time.perf_counter()
            seg = segment_fluorescence(frame.image)
            tb_rows.append({"residue": res.id, "label": res.label, "regions": seg.n_regions,
                            "area_px": int(seg.mask.sum()),
                            "tb_ratio": max((r.tb_ratio for r in seg.regions), default=float("nan")),
                            "ms": (time.perf_counter() - t1) * 1e3})
    with pd.option_context("display.width", 140, "display.float_format", "{:.2f}".format):
        print("Fluorescence frames 10 mm above each residue (segment_fluorescence, Fig. 4.4; simulated T/B 3, "
              "measured against the 20 px band; neighbours in view count as regions too):")
        print(pd.DataFrame(tb_rows).to_string(index=False))
    print()
    bb["segmentations"] = segs
    bb["segmentation_table"] = table  # per frame: regions seen and the true residues in view
    return True


def _plan_residues(bb) -> bool:
    """Thesis chapter 3: the plans the procedure made for every localized residue (first round), ranked."""
    import pandas as pd

    from .viz import plan_table

    residues, plans = bb["residues"], bb["plans"]
    choice = bb["result"].rounds[0]["choice"]
    tables = []
    for res in residues:
        d = choice.get(res.id)
        print(f"Residue {res.id} ({res.label}, {res.area_mm2:.1f} mm^2, f_circ {res.circularity:.2f}): "
              f"{len(plans.get(res.id, []))} plan(s); surgeon: {d.action if d else '-'}"
              + (f" {d.plan.pattern}" if d is not None and d.plan is not None else ""))
        tables.append(plan_table(plans.get(res.id, []), residue_id=res.id))
    with pd.option_context("display.width", 140, "display.float_format", "{:.3f}".format):
        print(pd.concat(tables, ignore_index=True).to_string(index=False))
    _judge_plans(bb["phantom"], residues, plans)
    return True


def _judge_plans(phantom, residues, plans) -> None:
    """Ground truth, read after planning: how much of each *true* residue each plan would cover
    on the wall if executed exactly as planned (the independent judge, not the planner's figure)."""
    import numpy as np

    from .evaluation import residue_surface_points, surface_coverage

    truth = [(t, residue_surface_points(t.polygon, phantom.height)) for t in phantom.residues]
    print("Coverage of the true residues on the wall, judged against the phantom (plans executed as planned):")
    for res in residues:
        true_res, pts = min(truth, key=lambda tp: np.linalg.norm(tp[0].centroid[:2] - res.centroid[:2]))
        offset = np.linalg.norm(true_res.centroid[:2] - res.centroid[:2])
        judged = [f"{p.pattern} {surface_coverage(p.segments, pts, p.tool_radius):.1%}" for p in plans[res.id]]
        print(f"  residue {res.id} -> true {true_res.label} (centroids {offset:.2f} mm apart): " + ", ".join(judged))
    print("  (the map is built on the tracked scan poses: plans on it are off the true residue by the tracker's"
          " error, and the execution is tracked by the same cameras)")


def _plot_plans(bb) -> bool:
    from .viz.report import plot_plan_grid, point_cloud_figure

    phantom, result = bb["phantom"], bb["result"]
    if "reconstruction" in bb:
        _save(point_cloud_figure(result, phantom), bb["out"] / f"reconstruction_{phantom.name}.png", bb, "point cloud")
    plans = {rid: ps for rnd in result.rounds for rid, ps in rnd["plans"].items()}  # every round's, as the report
    _save(plot_plan_grid(plans), bb["out"] / f"plans_{phantom.name}.png", bb, "plans")
    return True


def _execute_plans(bb) -> bool:
    """Thesis §5.3: the approved plans as the procedure executed them (stereo + SFE feedback), and the
    outcome in ground truth (the simulator's tissue, not the procedure's belief)."""
    import pandas as pd

    world, result = bb["world"], bb["result"]
    rows, executions = [], {}
    for rnd in result.rounds:
        for rid, ex in rnd["execution"].items():
            plan = rnd["choice"][rid].plan
            executions[rid] = ex
            check = rnd["check"].get(rid)
            rows.append({"round": rnd["round"], "residue": rid, "pattern": plan.pattern, "via-points": len(ex.via_points),
                         "moved by SFE": ex.corrected, "path RMS tracked": ex.path_rms_mm,
                         "path RMS true": ex.true_path_rms_mm, "robot s": ex.time_s, "stopped": ex.why,
                         "check": "-" if check is None else ("clean" if check.clean else f"{check.residual_mm2:.2f} mm2 seen")})
    with pd.option_context("display.width", 160, "display.float_format", "{:.3f}".format):
        print("Execution of the top-ranked plans with stereo + SFE feedback (execute_plan, §5.3), and the check:")
        print(pd.DataFrame(rows).to_string(index=False))
    o = world.tissue.outcome()
    out = pd.DataFrame({"true residue": list(o.initial_tumor_mm2), "label": [r.label for r in world.phantom.residues],
                        "area mm2": list(o.initial_tumor_mm2.values()),
                        "left mm2": [o.residual_tumor_mm2[i] for i in o.initial_tumor_mm2]})
    out["left %"] = 100 * out["left mm2"] / out["area mm2"]
    out["cleared (<= 0.5 % left)"] = out["left %"] <= 0.5
    with pd.option_context("display.width", 160, "display.float_format", "{:.2f}".format):
        print("Outcome in ground truth (the simulator's tissue state):")
        print(out.to_string(index=False))
    print(f"  healthy tissue removed {o.healthy_removed_mm2:.2f} mm^2, wall collisions {len(o.collisions)}, "
          f"{o.removed_fraction:.1%} of all tumor removed")
    from .viz.report import plot_execution

    ph = world.phantom
    every = [ex for rnd in result.rounds for ex in rnd["execution"].values()]  # every round's, as the report
    _save(plot_execution(ph, world.tissue, every).figure, bb["out"] / f"execution_{ph.name}.png", bb, "executed paths")
    bb["executions"], bb["outcome"] = executions, o
    judged = result.outcome
    print(f"  procedure success in ground truth (every residue detected and cleared, last check clean, no collision): "
          f"{judged.success}; checks agreeing with the truth: {judged.check_agreement:.0%}")
    return bool(executions) and all(ex.completed for ex in executions.values())


def _report_trials(bb) -> bool:
    """Thesis Table 6.2 at scale: how often the procedure that just ran succeeds, from the stored
    run of randomized trials (``make trials``, ``toolkit.trials``), and why it fails."""
    from .trials import STORED_RESULT, load_stored, summary

    if not STORED_RESULT.exists():
        print(f"Monte-Carlo trials: none stored at {STORED_RESULT} (make trials runs them)\n")
        return True
    s = summary(load_stored())
    bb["trials_summary"] = s
    lo, hi = s["wilson_95"]
    why = ", ".join(f"{k} {v}" for k, v in s["by_reason"].items() if v) or "none"
    print(f"Monte-Carlo trials (the stored run, make trials: {s['n']} randomized phantoms, error models and "
          f"hard cases): {s['successes']} of {s['n']} succeeded (Wilson 95 % {lo:.1%} to {hi:.1%}); failures: {why}; "
          f"the thesis had 7 of 10 (Table 6.2)\n")
    return True


def _write_exports(bb) -> bool:
    """The plans as JSON (``toolkit.planning.load_plans`` reads them back), the point cloud as PLY,
    and ``report.html`` (:func:`toolkit.viz.report.write_report`): one self-contained page with
    every figure embedded."""
    import numpy as np
    import open3d as o3d

    from .planning import save_plans
    from .viz.report import write_report

    out, phantom, result = bb["out"], bb["phantom"], bb["result"]
    name = phantom.name
    plans_path = save_plans({rid: ps for rnd in result.rounds for rid, ps in rnd["plans"].items()},
                            out / f"plans_{name}.json")
    rec = bb["reconstruction"]
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(rec.points, float)))
    if getattr(rec, "colors", None) is not None and len(rec.colors) == len(rec.points):
        cloud.colors = o3d.utility.Vector3dVector(np.clip(np.asarray(rec.colors, float), 0, 1))
    ply_path = out / f"cloud_{name}.ply"
    o3d.io.write_point_cloud(str(ply_path), cloud)
    report = write_report(result, out / "report.html", phantom=phantom, tissue=bb["world"].tissue,
                          figures=bb.get("figures"), files={"plans (toolkit.planning.load_plans)": plans_path.name, "point cloud": ply_path.name,
                                 "tick logs": "procedure_ticks.jsonl, main_job_ticks.jsonl"})
    print(f"exports: {plans_path}, {ply_path}; report: {report}")
    return True


def _save(fig, path, bb, key: str) -> None:
    """Draw ``fig`` once: to ``path``, and kept as PNG bytes for the report (``bb["figures"][key]``)."""
    from .viz.report import png_bytes

    png = png_bytes(fig)  # one rendering for the file and the report
    path.write_bytes(png)
    bb.setdefault("figures", {})[key] = png
    print(f"figure: {path}\n")


def _clean_blackboard(bb) -> bool:
    for key in ("executions", "outcome", "plans", "residues", "segmentations", "segmentation_table", "surface",
                "reconstruction", "frames", "result"):
        if key in bb:
            del bb[key]
    if "world" in bb:
        bb["world"].close()
        del bb["world"]
    return True


def job_tree(*, phantom: str = "default", seed: int | None = None, out="out", interactive: bool = False,
             cell: bool = False, segmentation_options=None):
    """The main job as a behavior tree (steps as actions, a Recovery node over them)."""
    from .bt import Action, Blackboard, BehaviorTree, Recovery, Sequence

    steps = Sequence("main job", [
        Action("build phantom", _timed("build phantom", _build_phantom)),
        Action("report residues", _timed("report residues", _report_residues)),
        Action("run procedure", _timed("run procedure", _run_procedure)),
        Action("report scan", _timed("report scan", _report_scan)),
        Action("report reconstruction", _timed("report reconstruction", _reconstruct)),
        Action("report segmentation", _timed("report segmentation", _segment_frames)),
        Action("report localization", _timed("report localization", _localize)),
        Action("report plans", _timed("report plans", _plan_residues)),
        Action("plot plans", _timed("plot plans", _plot_plans)),
        Action("report execution", _timed("report execution", _execute_plans)),
        Action("report trials", _timed("report trials", _report_trials)),
        Action("write exports", _timed("write exports", _write_exports)),
    ])
    root = Recovery("procedure", steps, Action("clean blackboard", _clean_blackboard), max_retries=0)
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    return BehaviorTree(root, blackboard=Blackboard(phantom_name=phantom, seed=seed, out=out_dir, timings={},
                                                    interactive=bool(interactive), cell=bool(cell),
                                                    segmentation_options=segmentation_options))


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.seed is None:
        from .phantom import phantom_names

        name = Path(args.phantom)
        if not (name.suffix == ".json" and name.is_file()) and args.phantom not in phantom_names():
            parser.error(f"argument --phantom: {args.phantom!r} is neither a phantom in phantoms/ "
                         f"({', '.join(phantom_names())}) nor a .json file")  # one line, exit code 2
        from .phantom import load_phantom

        try:  # a definition with the wrong content: said now, in one line (the load is cached for the job)
            load_phantom(args.phantom)
        except (ValueError, TypeError, KeyError) as exc:
            parser.error(f"argument --phantom: {exc}")
    seg_options = None
    if args.segmentation_options is not None:
        from .imaging import segmentation_options

        try:
            seg_options = segmentation_options(args.segmentation_options)
        except (OSError, ValueError) as exc:
            parser.error(f"argument --segmentation-options: {exc}")  # one line, exit code 2
        print(f"segmentation options from {args.segmentation_options}: {seg_options}")
    import matplotlib

    matplotlib.use("Agg")
    from .bt import Status

    tree = job_tree(phantom=args.phantom, seed=args.seed, out=args.out, interactive=args.interactive, cell=args.cell,
                    segmentation_options=seg_options)
    try:
        status = tree.run()
    finally:
        if "stand_in" in tree.blackboard:
            tree.blackboard["stand_in"].close()
        if "world" in tree.blackboard:
            tree.blackboard["world"].close()
    summarize(tree, args.out)
    return 0 if status is Status.SUCCESS else 1


def summarize(tree, out) -> Path:
    """After the job's tree has run: save its tick log under ``out`` and print the time tables, both
    trees and any step's traceback (to stderr). Returns the tick log's path."""
    log_path = tree.log.save(Path(out) / "main_job_ticks.jsonl")
    timings = tree.blackboard["timings"]
    result = tree.blackboard.get("result")
    if result is not None and result.timings is not None and len(result.timings):
        print("Time per subtask of the procedure (as in thesis Table 6.1; robot time is motion and waiting for "
              "frames, wall time is compute and the simulator's rendering):")
        table = result.time_table()
        for name, row in table.iterrows():
            print(f"  {name:<28} robot {row['robot_s']:7.1f} s   wall {row['wall_s']:6.2f} s")
        print(f"  {'total':<28} robot {table['robot_s'].sum():7.1f} s   wall {table['wall_s'].sum():6.2f} s\n")
        print("The procedure's tree (Fig. 2.4):")
        print(result.tree.to_ascii() + "\n")
    if timings:
        print("Time per step of the job:")
        for name, sec in timings.items():
            print(f"  {name:<20} {sec:7.2f} s")
        print(f"  {'total':<20} {sum(timings.values()):7.2f} s\n")
    print("The job as a behavior tree:")
    print(tree.to_ascii())
    print(f"tick log: {log_path} ({len(tree.log)} status changes over {tree.tick_count} tick(s))")
    for node in tree.nodes:
        if node.error:
            print(f"\nstep {node.name!r} failed:\n{node.error}", file=sys.stderr)
    return log_path


if __name__ == "__main__":
    sys.exit(main())
