"""Vision-guided execution on the simulated bench, side by side with open loop (thesis Tables 5.1, 5.2, §6.2.2).

Run: ``python benchmarks/control.py [--quick] [--no-ablation] [--no-sfe] [--only moves]``.

1. Tracker noise on a stationary marker (Table 5.1): raw centroid tracker and Kalman-filtered,
   in the left webcam's frame (x right, y down, z along the view), as std and as the
   half-range of 100 frames.
2. Accuracy over 40 random moves (Table 5.2): open loop (the robot's belief) and
   move-check-correct, mean absolute true error per world axis, corrections per move.
3. Executing the dot's contour-parallel plan: path RMS against the plan in ground truth
   (thesis 0.207 mm), and the ablation outcome: open loop, stereo, stereo + SFE.
4. Speed: one webcam pair rendered, ``StereoTracker.update`` on it.
5. SFE correction under a deliberate error, on the dot (contour-parallel plan, as Fig. 5.10):
   the map as it is, the map 10 % too large (``Residue.scaled(1.1)``) and 0.5 mm/min of
   tissue drift, each executed with stereo feedback alone and with stereo + SFE; the
   over-resection is the healthy tissue removed beyond what the same tracked robot removes
   with the plan of the true map.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from toolkit.control import execute_open_loop, execute_plan, move_check_correct
from toolkit.geometry import invert_transform
from toolkit.phantom import load_phantom
from toolkit.planning import plan_residue
from toolkit.sim import World

QUICK = "--quick" in sys.argv
SEED = 0


def tracker_noise(world, tracker, frames=100):
    world.robot.move_to([2.0, -1.0, -3.0])
    tracker.reset()
    poses = [tracker.measure() for _ in range(frames)]
    lost = sum(p is None for p in poses)
    poses = [p for p in poses if p is not None]
    L = invert_transform(world.stereo.rig.poses()[0])  # only to express the noise in the camera frame
    raw = np.array([p.raw_markers @ L[:3, :3].T + L[:3, 3] for p in poses])
    filt = np.array([p.markers @ L[:3, :3].T + L[:3, 3] for p in poses])[20:]  # after the filter settled
    print(f"\n1. Tracker noise on a stationary marker ({len(poses)} frames, {lost} lost), left webcam frame [mm]")
    print(f"{'':<28}{'x':>8}{'y':>8}{'z':>8}")
    for name, a in (("raw centroid, std", raw.std(axis=0).mean(axis=0)),
                    ("raw centroid, half-range", (np.ptp(raw, axis=0) / 2).mean(axis=0)),
                    ("Kalman-filtered, std", filt.std(axis=0).mean(axis=0)),
                    ("Kalman-filtered, half-range", (np.ptp(filt, axis=0) / 2).mean(axis=0)),
                    ("thesis Table 5.1 (+-)", np.array([0.05, 0.05, 0.3]))):
        print(f"{name:<28}" + "".join(f"{v:>8.3f}" for v in a))
    ratio = raw.std(axis=0).mean(axis=0)[2] / filt.std(axis=0).mean(axis=0)[2]
    print(f"filtering divides the z noise by {ratio:.1f} (goal: >= 2)")


def random_moves(world, tracker, n=40, tol_mm=0.5):
    rng = np.random.default_rng(SEED)
    robot = world.robot
    open_loop, closed, corrections = [], [], []
    for _ in range(n):
        target = np.r_[rng.uniform(-9, 9, 2), rng.uniform(-3, 4)]
        robot.move_to(target)
        open_loop.append(robot.true_tip_pose()[:3, 3] - target)
        res = move_check_correct(robot, tracker, target, tol_mm=tol_mm)
        closed.append(robot.true_tip_pose()[:3, 3] - target)
        corrections.append(res.corrections if res.reached else np.nan)
    ol, cl = np.abs(open_loop).mean(axis=0), np.abs(closed).mean(axis=0)
    print(f"\n2. Accuracy over {n} random moves, mean absolute true error [mm] (tolerance sphere {tol_mm} mm)")
    print(f"{'':<30}{'x':>8}{'y':>8}{'z':>8}")
    print(f"{'open loop (robot belief)':<30}" + "".join(f"{v:>8.3f}" for v in ol))
    print(f"{'move-check-correct':<30}" + "".join(f"{v:>8.3f}" for v in cl))
    print(f"{'thesis Table 5.2':<30}" + "".join(f"{v:>8.3f}" for v in (0.248, 0.198, 0.333)))
    print(f"corrections per move: mean {np.nanmean(corrections):.2f}, max {np.nanmax(corrections):.0f}; "
          f"not reached: {int(np.isnan(corrections).sum())}   (goal: <= 0.15 mm on every axis)")


def held_out_moves(seeds=(0, 1, 2), n=100, tol_mm=0.5):
    """Part 6: ``n`` held-out random moves on each of three error-model seeds, with the default
    options: the true error per axis (mean and worst), and how much of it the tracker itself
    carries (its tip against the truth where each move ended)."""
    rows = []
    for seed in seeds:
        with World(seed=seed) as world:
            tracker = world.stereo_tracker()
            rng = np.random.default_rng([seed, 99])  # not the moves of part 2
            for _ in range(n):
                target = np.r_[rng.uniform(-9, 9, 2), rng.uniform(-3, 4)]
                res = move_check_correct(world.robot, tracker, target, tol_mm=tol_mm)
                true = world.robot.true_tip_pose()[:3, 3]
                rows.append({"seed": seed, "reached": res.reached, "corrections": res.corrections,
                             **{f"true {a}": abs(v) for a, v in zip("xyz", true - target)},
                             **{f"tracker {a}": abs(v) for a, v in zip("xyz", (res.tracked if res.tracked is not None
                                                                               else np.nan) - true)}})
    import pandas as pd

    df = pd.DataFrame(rows)
    print(f"\n6. Held-out moves: {n} random moves on each of the error-model seeds {list(seeds)}, default options "
          f"(tolerance sphere {tol_mm} mm), true error per axis [mm]")
    table = pd.DataFrame({"mean": df[[f"true {a}" for a in "xyz"]].mean().to_numpy(),
                          "worst": df[[f"true {a}" for a in "xyz"]].max().to_numpy(),
                          "tracker's own, mean": df[[f"tracker {a}" for a in "xyz"]].mean().to_numpy(),
                          "tracker's own, worst": df[[f"tracker {a}" for a in "xyz"]].max().to_numpy()},
                         index=list("xyz"))
    print(table.to_string(float_format=lambda v: f"{v:.3f}"))
    print(f"reached {int(df['reached'].sum())} of {len(df)}; corrections per move mean {df['corrections'].mean():.2f}, "
          f"max {df['corrections'].max()}   (goal: mean <= 0.12 mm and worst <= 0.35 mm on every axis)")
    return df


def ablation(phantom, plan):
    print("\n3. Executing the dot's contour-parallel plan "
          f"({sum(len(s) for s in plan.segments)} via-points), default error model, ground truth")
    print(f"{'':<30}{'path RMS mm':>12}{'dot left %':>12}{'healthy mm2':>13}{'x perfect':>10}{'collisions':>11}"
          f"{'robot s':>9}{'wall s':>8}")
    perfect = None
    runs = (("perfect robot", None, 0.5, 6), ("open loop", None, 0.5, 6), ("stereo", False, 0.5, 6),
            ("stereo + SFE", True, 0.5, 6), ("stereo, 0.3 mm sphere", False, 0.3, 6),
            ("stereo + SFE, 0.3 mm sphere", True, 0.3, 6), ("stereo, 0.3 mm, 10 frames", False, 0.3, 10))
    for name, sfe, tol, frames in runs:
        with World(phantom, seed=SEED, error_model=None if name == "perfect robot" else "default") as world:
            t0 = time.perf_counter()
            s0 = world.robot.time
            if sfe is None:
                rms = execute_open_loop(world.robot, plan, truth=lambda w=world: w.robot.true_tip_pose()[:3, 3]
                                        ).true_path_rms_mm
            else:
                tracker = world.stereo_tracker()
                ex = execute_plan(world.robot, tracker, plan, sfe=world if sfe else None, tol_mm=tol, frames_per_check=frames,
                                  truth=lambda w=world: w.robot.true_tip_pose()[:3, 3])
                rms = ex.true_path_rms_mm
            o = world.tissue.outcome()
            left = 100 * o.residual_tumor_mm2[1] / o.initial_tumor_mm2[1]
            if perfect is None:
                perfect = o.healthy_removed_mm2
            print(f"{name:<30}{rms:>12.3f}{left:>12.2f}{o.healthy_removed_mm2:>13.2f}"
                  f"{o.healthy_removed_mm2 / perfect:>10.2f}{len(o.collisions):>11}"
                  f"{world.robot.time - s0:>9.0f}{time.perf_counter() - t0:>8.1f}")
    print("goals: path RMS <= 0.15 mm; dot left <= 0.5 %; healthy <= 1.3x the perfect robot's; no collisions. "
          "Path RMS: the true tip against the via-points sent (after any SFE correction)")


def _plan(residue, surface):
    return plan_residue(residue.contour, np.vstack([residue.interior, surface]), patterns=["contour_parallel"])[0]


def _sfe_run(args):
    """One execution of section 5 (in a worker process): (tumor left %, healthy mm2, moved, path RMS, collisions)."""
    case, sfe, seed = args
    phantom = load_phantom()
    truth = phantom.residues[0]
    residue = truth.scaled(1.1, height=phantom.height) if case == "map 10 % too large" else truth
    plan = _plan(residue, phantom.sample_surface(30000, seed=0))
    with World(phantom, seed=seed, tissue_drift_mm_per_min=0.5 if case.startswith("drift") else 0.0) as world:
        tracker = world.stereo_tracker()
        world.drift_from_s = world.robot.time  # the tissue starts to move when the execution starts
        ex = execute_plan(world.robot, tracker, plan, sfe=world, correct_with_sfe=sfe,
                          truth=lambda: world.robot.true_tip_pose()[:3, 3])
        o = world.tissue.outcome()
    left = 100 * o.residual_tumor_mm2[truth.id] / o.initial_tumor_mm2[truth.id]
    return left, o.healthy_removed_mm2, ex.corrected, ex.true_path_rms_mm, len(o.collisions)


def sfe_experiment(phantom, seeds=(0, 1, 2)):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    truth = phantom.residues[0]  # the round 6.35 mm dot, as in the thesis' Fig. 5.10
    cases = ("map as is", "map 10 % too large", "drift 0.5 mm/min")
    jobs = [(case, sfe, seed) for case in cases for sfe in (False, True) for seed in seeds]
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:  # pybullet and numba: no fork
        got = dict(zip(jobs, pool.map(_sfe_run, jobs)))
    print(f"\n5. SFE correction under a deliberate error: the dot ({truth.area_mm2:.1f} mm2), contour-parallel, "
          f"ground truth, mean over error-model seeds {list(seeds)} (min..max)")
    print(f"{'':<20}{'feedback':<14}{'tumor left %':>14}{'healthy mm2':>20}{'over-res. mm2':>15}{'moved':>7}"
          f"{'path RMS':>10}{'collisions':>11}")
    base = np.mean([got[("map as is", False, s)][1] for s in seeds])  # what the tracked robot removes with the true map
    for case in cases:
        over = {}
        for sfe in (False, True):
            r = np.array([got[(case, sfe, s)] for s in seeds])
            over[sfe] = r[:, 1].mean() - base
            print(f"{case if not sfe else '':<20}{'stereo + SFE' if sfe else 'stereo':<14}{r[:, 0].mean():>7.2f} "
                  f"(max {r[:, 0].max():.2f}){r[:, 1].mean():>9.2f} ({r[:, 1].min():.1f}..{r[:, 1].max():.1f})"
                  f"{over[sfe]:>15.2f}{r[:, 2].mean():>7.0f}{r[:, 3].mean():>10.3f}{int(r[:, 4].sum()):>11}")
        if case != "map as is" and over[False] > 0.5:
            print(f"{'':<20}the correction takes the over-resection from {over[False]:.2f} to {over[True]:.2f} mm2"
                  + (f" ({100 * (1 - over[True] / over[False]):.0f} % less)" if over[True] > 0 else " (none left)"))
    print("goal: the correction halves the over-resection without leaving more tumor. Over-resection: healthy tissue "
          "removed beyond the stereo-only run with the true map; 'moved': via-points the SFE moved; path RMS: the "
          "true tip against the via-points sent [mm]")


def speed(world, tracker):
    world.robot.move_to([0.0, 0.0, -2.0])
    pair = world.stereo.render_pair(0)
    t = []
    for k in range(20):
        t0 = time.perf_counter()
        pair = world.stereo.render_pair(k)
        t.append(time.perf_counter() - t0)
    u = []
    for _ in range(20):
        t0 = time.perf_counter()
        tracker.update(*pair, timestamp=0.0)
        u.append(time.perf_counter() - t0)
    m = []
    for _ in range(20):  # a control cycle: capture (render) and track
        t0 = time.perf_counter()
        tracker.measure()
        m.append(time.perf_counter() - t0)
    print(f"\n4. Speed (640x480): one webcam pair rendered in {np.median(t) * 1e3:.1f} ms median (goal <= 60), "
          f"StereoTracker.update {np.median(u) * 1e3:.1f} ms median (goal <= 15); a control cycle (capture + "
          f"track) {np.median(m) * 1e3:.1f} ms: {(np.median(m) - np.median(t) - np.median(u)) * 1e3:.1f} ms beyond "
          f"rendering and tracking (goal <= 5)")


def main():
    if "--only" in sys.argv and sys.argv[sys.argv.index("--only") + 1] == "moves":
        return held_out_moves(n=20 if QUICK else 100)
    phantom = load_phantom()
    with World(phantom, seed=SEED) as world:
        t0 = time.perf_counter()
        tracker = world.stereo_tracker()
        cal = tracker.calibration
        print(f"webcam pair calibrated from {cal.n_views} chessboard views in {time.perf_counter() - t0:.1f} s: "
              f"reprojection RMS {cal.rms_px:.3f} px, baseline {cal.baseline_mm:.2f} mm; registered to the world "
              f"with the rim board (fit RMS {world.stereo_calibration[2]:.3f} mm)")
        print(f"webcam sensor: {world.stereo.sensor}")
        speed(world, tracker)
        tracker_noise(world, tracker, frames=40 if QUICK else 100)
        random_moves(world, tracker, n=10 if QUICK else 40)
    if "--no-ablation" not in sys.argv:
        dot = phantom.residues[0]
        plan = plan_residue(dot.contour, np.vstack([dot.interior, phantom.sample_surface(30000, seed=0)]),
                            patterns=["contour_parallel"])[0]
        ablation(phantom, plan)
    if "--no-sfe" not in sys.argv:
        sfe_experiment(phantom)
    held_out_moves(n=20 if QUICK else 100)


if __name__ == "__main__":
    main()
