"""Monte-Carlo trials of the whole procedure (issue 15, thesis §6.2.3-6.2.4).

Run: ``python benchmarks/trials.py [--n 100 | --stored [PARQUET]] [--scale 8] [--ablation 20]``.

1. **Success.** ``n`` randomized trials (``TrialSpec.from_seed(0 .. n-1)``) on a local Dask
   cluster (two workers on this machine): successes with the Wilson 95 % interval, failures by
   reason, the per-trial memory peak, trials per minute. (The stored run, ``make trials``, is
   the same with n = 100; ``--stored`` reads it instead of running it again.)
2. **Scale.** The same ``scale`` specs with one worker and with two, each held to one core
   (:func:`toolkit.trials.local_cluster`): trials per minute, the ratio, and whether the runs'
   outcomes are identical; and one worker whose numba and OpenCV pools span the machine, as a
   plain process's do (it uses about 1.25 cores, so it is the harder baseline).
3. **Faithfulness.** The failure modes of the thesis must be reachable: the same ``ablation``
   specs with the SFE correction off, with no feedback at all (open loop, as the robot
   believes) and with the thesis' own segmentation routine (``segment_fluorescence(method=
   "thesis")`` in the check and the SFE correction), against the full procedure.
4. **Through the cell.** ``cell`` trials whose plans go through the hardware cell to the
   stand-in RAVEN (registered by its own probes), each over its seed's fault mix
   (``run_trials(..., through_cell=True)``): successes, and the datagrams the stand-in received
   that the cell never sent through its gate (goal: all succeed, 0). ``--only cell``.
5. **A faster bench, side by side.** The same ``speed`` specs, one trial at a time on one core,
   with the code of ``--before`` (a git revision, checked out in a temporary worktree) and with
   this code, alternating, in the same run: the median wall time per subtask and the bench's
   speed (robot time over wall time), before and after, and whether each trial ended the same
   way. Then the outcomes of the stored runs by reason and by hard case: ``--stored-before``
   (the stored table before the faster bench) against ``--stored`` (``make trials``), with a
   two-sided Fisher test on the success rate. ``--only speed``.
6. **The wall where the cloud has none.** The stored seeds whose hard case is a feature-sparse
   patch (and trial 80, the collision of the run before), run with the thesis' wall model (the
   spline alone: no quadratic trend, no heights from the tumor masks, no clearance) and with
   this one: collisions, how far the deepest planned via-point lies below the true wall (the
   ground truth, ``via_below_wall_mm``), successes, and the healthy tissue removed on the
   feature-sparse seeds and on the rest (goal: trial 80 without a collision, and healthy tissue
   elsewhere no more than 5 % up). ``--only wall``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
from distributed import Client

from toolkit.trials import run_trials, summary
from toolkit.trials.batch import STORED_RESULT, local_cluster

OUTCOME = ["seed", "success", "reason", "rounds", "healthy_removed_mm2", "collisions", "residues", "patterns"]
ROOT = Path(__file__).resolve().parents[1]
#: the last commit before the faster bench (issue 29, part 1): same procedure, same ranking
BEFORE = "6c7f18d"
STORED_BEFORE = ROOT / "data" / "trials" / "before_issue29.parquet"


def cluster(workers: int, *, pinned: bool = True):
    # pinned=False: numba's and OpenCV's pools sized to the whole machine, as in a plain process
    env = None if pinned else {"NUMBA_NUM_THREADS": str(os.cpu_count()), "OPENCV_FOR_THREADS_NUM": str(os.cpu_count())}
    c = local_cluster(workers, dashboard_address=None, memory_limit="4GB", env=env)
    return c, Client(c)


def run(n: int, workers: int, *, seed: int = 0, out=None, overrides=None, pinned: bool = True,
        through_cell: bool = False):
    c, client = cluster(workers, pinned=pinned)
    try:
        t0 = time.perf_counter()
        df = run_trials(n, seed=seed, client=client, out=out, progress=False, overrides=overrides,
                        through_cell=through_cell)
        return df, time.perf_counter() - t0
    finally:
        client.close()
        c.close()


def show(name: str, df: pd.DataFrame, wall: float | None = None) -> dict:
    s = summary(df)
    lo, hi = s["wilson_95"]
    why = ", ".join(f"{k} {v}" for k, v in s["by_reason"].items() if v) or "none"
    failed = df.loc[~df["success"].astype(bool), "seed"].astype(int).tolist() if "seed" in df else []
    if failed:  # which, so that each can be traced
        why += f" (trials {', '.join(map(str, failed))})"
    rate = f"; {60 * len(df) / wall:.2f} trials/min" if wall else ""
    print(f"   {name}: {s['successes']} of {s['n']} succeeded ({s['rate']:.0%}, Wilson 95 % {lo:.0%} to {hi:.0%}); "
          f"failures: {why}{rate}")
    return s


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--n", type=int, default=100, help="trials for the success rate (default 100)")
    p.add_argument("--stored", nargs="?", const=str(STORED_RESULT), default=None, metavar="PARQUET",
                   help="read the success run from a stored result (default: make trials') instead")
    p.add_argument("--scale", type=int, default=8, help="trials for the scaling run (default 8)")
    p.add_argument("--ablation", type=int, default=20, help="trials per ablation arm (default 20)")
    p.add_argument("--cell", type=int, default=50, help="trials through the hardware cell (default 50)")
    p.add_argument("--speed", type=int, default=6, help="specs run before and after, side by side (default 6)")
    p.add_argument("--before", default=BEFORE, help=f"the git revision to compare with (default {BEFORE})")
    p.add_argument("--stored-before", default=str(STORED_BEFORE), help="the stored run before the faster bench")
    p.add_argument("--wall", type=int, default=100, help="seeds 0..N-1 searched for feature-sparse trials (default 100)")
    p.add_argument("--only", choices=("cell", "speed", "wall"), default=None, help="run one part only")
    args = p.parse_args(argv)
    if args.only == "cell":
        return through_the_cell(args.cell)
    if args.only == "speed":
        return speed(args.speed, args.before, args.stored_before, args.stored or str(STORED_RESULT))
    if args.only == "wall":
        return wall_model(args.wall)
    tmp = Path(tempfile.mkdtemp(prefix="bench_trials_"))

    if args.stored:
        df = pd.read_parquet(args.stored)
        print(f"1. success: the stored run {args.stored} ({len(df)} randomized trials on 2 workers)")
        show("full procedure (stereo + SFE)", df)
    else:
        print(f"1. success: {args.n} randomized trials on 2 workers")
        df, wall = run(args.n, 2, out=tmp / "success")
        show("full procedure (stereo + SFE)", df, wall)
    print(f"   per-trial peak memory (worker RSS): median {df['peak_rss_mb'].median():.0f} MB, max "
          f"{df['peak_rss_mb'].max():.0f} MB; robot time per trial median {df['robot_total_s'].median():.0f} s, wall "
          f"{df['wall_total_s'].median():.0f} s")
    table = df.assign(case=df["hard_case"].replace("", "ordinary")).groupby("case")["success"].agg(["size", "mean"])
    print(table.rename(columns={"size": "trials", "mean": "success"}).to_string(float_format=lambda v: f"{v:.2f}"))

    print(f"\n2. scale: the same {args.scale} specs on 1 worker and on 2 (each worker held to one core)")
    one, t1 = run(args.scale, 1, seed=500)
    two, t2 = run(args.scale, 2, seed=500)
    free, t0 = run(args.scale, 1, seed=500, pinned=False)
    same = one[OUTCOME].equals(two[OUTCOME]) and one[OUTCOME].equals(free[OUTCOME])
    print(f"   1 worker {60 * args.scale / t1:.2f} trials/min, 2 workers {60 * args.scale / t2:.2f} trials/min: "
          f"{t1 / t2:.2f}x (goal >= 1.8x); outcomes identical: {same}")
    print(f"   1 worker with numba's and OpenCV's pools over all {os.cpu_count()} cores: {60 * args.scale / t0:.2f} "
          f"trials/min; 2 held workers give {t0 / t2:.2f}x that")
    print(f"   successes {int(two['success'].sum())} of {len(two)}; failures: "
          + (", ".join(f"seed {r.seed} {r.reason}" for r in two[~two["success"]].itertuples()) or "none"))

    print(f"\n3. faithfulness: the same {args.ablation} specs, full and ablated")
    full = df[df["seed"] < args.ablation] if args.ablation <= len(df) else run(args.ablation, 2)[0]
    show("full procedure", full)
    for name, options in [("SFE correction off (stereo only)", {"correct_with_sfe": False}),
                          ("no feedback (open loop)", {"open_loop": True}),
                          ("the thesis' segmentation routine", {"segmentation": "thesis"})]:
        ablated, _ = run(args.ablation, 2, overrides={"options": options})
        show(name, ablated)
    through_the_cell(args.cell)
    speed(args.speed, args.before, args.stored_before, args.stored or str(STORED_RESULT))
    wall_model(args.wall)


def wall_model(n: int, *, extra=(80,)) -> pd.DataFrame:
    """6. The thesis' wall model against this one, on the feature-sparse seeds and on the others."""
    from toolkit.trials import TrialSpec
    from toolkit.trials.ablation import ABLATIONS
    from toolkit.trials.batch import _run_safely
    from toolkit.trials.run import run_trial

    sparse = sorted({s for s in range(n) if TrialSpec.from_seed(s).hard_case == "feature-sparse"} | set(extra))
    others = [s for s in range(n) if s not in sparse][:len(sparse)]
    print(f"\n6. the wall where the cloud has none: the {len(sparse)} feature-sparse seeds of 0-{n - 1} "
          f"({', '.join(map(str, sparse))}) and as many others ({others[0]}-{others[-1]}), with the thesis' wall "
          "model (the spline alone) and with this one, on 2 workers")
    c, client = cluster(2)
    rows = []
    try:
        for arm, overrides in (("thesis' wall", ABLATIONS["the thesis' wall model"]), ("this wall", {})):
            specs = [TrialSpec.from_seed(s, **overrides) for s in sparse + others]
            for r in client.gather(client.map(_run_safely, [run_trial] * len(specs), specs, pure=False)):
                rows.append({"arm": arm, "seed": r.seed, "feature-sparse": r.seed in sparse, "success": r.success,
                             "reason": r.reason, "collisions": r.collisions, "below wall mm": r.via_below_wall_mm,
                             "healthy mm^2": r.healthy_removed_mm2})
    finally:
        client.close()
        c.close()
    df = pd.DataFrame(rows)
    for group, part in df.groupby("feature-sparse"):
        print(f"   {'feature-sparse' if group else 'the others'} ({part['seed'].nunique()} seeds):")
        for arm in ("thesis' wall", "this wall"):
            a = part[part["arm"] == arm]
            print(f"     {arm:13s}: {int(a['success'].sum())} of {len(a)} succeeded; collisions in "
                  f"{int((a['collisions'] > 0).sum())}; deepest planned via-point below the true wall: median "
                  f"{a['below wall mm'].median():.2f} mm, worst {a['below wall mm'].max():.2f} mm, over 0.7 mm in "
                  f"{int((a['below wall mm'] > 0.7).sum())}; healthy tissue removed median {a['healthy mm^2'].median():.1f} "
                  f"mm^2, mean {a['healthy mm^2'].mean():.1f}")
        base = part[part["arm"] == "thesis' wall"]["healthy mm^2"].mean()
        new = part[part["arm"] == "this wall"]["healthy mm^2"].mean()
        print(f"     healthy tissue, this wall over the thesis': {new / base:.3f}x (mean)")
    t80 = df[df["seed"] == 80].set_index("arm")
    if len(t80):
        print("   trial 80: " + "; ".join(f"{arm}: {'success' if r.success else r.reason}, {r.collisions} collision "
                                       f"samples, deepest via {r['below wall mm']:.2f} mm below the wall"
                                       for arm, r in t80.iterrows()))
    print("   goal: trial 80 without a collision; healthy tissue elsewhere no more than 5 % up")
    return df


def through_the_cell(n: int) -> pd.DataFrame:
    """4. The trials' plans sent through the hardware cell, each over its seed's fault mix."""
    import json

    print(f"\n4. through the cell: {n} trials (seeds 0-{n - 1}), each registered by its own probes and executed over "
          "a link with the seed's faults (up to 20 % loss, 20 ms jitter, 5 ms delay, 5 % duplicates, 5 % reordering)")
    df, wall = run(n, 2, through_cell=True)
    show("through the cell", df, wall)
    cell = pd.DataFrame([json.loads(c) for c in df["cell"]])
    print(f"   datagrams the stand-in received that the cell never sent through its gate: {int(cell['unlogged'].sum())} "
          f"(goal 0); packets sent {int(cell['sent'].sum())}, applied {int(cell['applied'].sum())} "
          f"({cell['applied'].sum() / max(cell['sent'].sum(), 1):.0%}); cell faults {int(cell['faults'].sum())}, "
          f"refusals {int(cell['refused'].sum())}; robot time per trial median {df['robot_total_s'].median():.0f} s")
    return df


_ONE_TRIAL = """
import json, sys, time
t0 = time.perf_counter()
from toolkit.trials import TrialSpec, run_trial
r = run_trial(TrialSpec.from_seed(int(sys.argv[1])))
print(json.dumps({"success": bool(r.success), "reason": r.reason, "wall_s": r.wall_s, "robot_s": r.robot_s,
                  "healthy_mm2": r.healthy_removed_mm2, "trial_wall_s": time.perf_counter() - t0}))
"""


def speed(n: int, before: str, stored_before: str, stored_after: str) -> pd.DataFrame:
    """5. The bench before and after, side by side on the same specs; the stored runs by reason and hard case."""
    from scipy.stats import fisher_exact

    print(f"\n5. a faster bench: {n} specs (seeds 0-{n - 1}), one trial at a time on one core, with the code of "
          f"{before} and with this code, alternating")
    tmp = Path(tempfile.mkdtemp(prefix="bench_speed_"))
    tree = tmp / "before"
    subprocess.run(["git", "worktree", "add", "--detach", str(tree), before], cwd=ROOT, check=True,
                   capture_output=True)
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OPENCV_FOR_THREADS_NUM": "1", "TOOLKIT_TEST": ""}
    rows = []
    try:
        for seed in range(n):
            for code, path in (("before", tree), ("after", ROOT)):
                out = subprocess.run([sys.executable, "-c", _ONE_TRIAL, str(seed)], cwd=path, check=True,
                                     capture_output=True, text=True, env={**env, "PYTHONPATH": str(path)})
                r = json.loads(out.stdout.strip().splitlines()[-1])
                rows.append({"code": code, "seed": seed, "success": r["success"], "reason": r["reason"],
                             "healthy mm^2": r["healthy_mm2"], "robot s": sum(r["robot_s"].values()),
                             "wall s": r["trial_wall_s"], **{f"wall {k}": v for k, v in r["wall_s"].items()}})
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, capture_output=True)
    df = pd.DataFrame(rows)
    df["x real time"] = df["robot s"] / df["wall s"]
    cols = [c for c in df.columns if c.startswith("wall ") and c != "wall s"] + ["wall s", "robot s", "x real time"]
    med = df.groupby("code")[cols].median().T[["before", "after"]]
    med["after / before"] = med["after"] / med["before"]
    print(med.to_string(float_format=lambda v: f"{v:.2f}"))
    print("   per trial (the first of each code also compiles its numba kernels, if its cache is cold):")
    print("   " + df[["code", "seed", "success", "wall s", "robot s", "x real time"]].to_string(
        index=False, float_format=lambda v: f"{v:.1f}").replace("\n", "\n   "))
    pair = df.pivot(index="seed", columns="code", values=["success", "reason", "healthy mm^2"])
    same = (pair["success"]["before"] == pair["success"]["after"]) & (pair["reason"]["before"] == pair["reason"]["after"])
    print(f"   the same outcome (success and reason) in {int(same.sum())} of {n}; healthy tissue removed, median "
          f"{pair['healthy mm^2']['before'].median():.1f} mm^2 before, {pair['healthy mm^2']['after'].median():.1f} after")
    print("   goal: the bench >= 15x real time (median robot time over wall time)")

    if Path(stored_before).exists() and Path(stored_after).exists():
        a, b = pd.read_parquet(stored_before), pd.read_parquet(stored_after)
        common = sorted(set(a["seed"]) & set(b["seed"]))
        a, b = a[a["seed"].isin(common)], b[b["seed"].isin(common)]
        print(f"\n   the stored runs on the same {len(common)} seeds: {stored_before} (before) and {stored_after} (after)")
        case = lambda d: d.groupby(d["hard_case"].replace("", "ordinary"))["success"]  # noqa: E731
        by_case = pd.DataFrame({"trials": case(a).size(), "before": case(a).sum(), "after": case(b).sum()})
        print("   successes by hard case:\n     " + by_case.fillna(0).astype(int).to_string().replace("\n", "\n     "))
        reason = lambda d: d["reason"].replace("", "(success)").value_counts()  # noqa: E731
        by_reason = pd.DataFrame({"before": reason(a), "after": reason(b)}).fillna(0).astype(int)
        print("   trials by reason:\n     " + by_reason.to_string().replace("\n", "\n     "))
        sa, sb = int(a["success"].sum()), int(b["success"].sum())
        _, p = fisher_exact([[sa, len(a) - sa], [sb, len(b) - sb]])
        print(f"   success {sa} of {len(a)} before, {sb} of {len(b)} after: Fisher two-sided p = {p:.2f}; "
              f"median robot/wall {(a['robot_total_s'] / a['wall_total_s']).median():.1f}x before, "
              f"{(b['robot_total_s'] / b['wall_total_s']).median():.1f}x after (2 workers); median healthy tissue "
              f"removed {a['healthy_removed_mm2'].median():.1f} mm^2 before, {b['healthy_removed_mm2'].median():.1f} after")
    return df


if __name__ == "__main__":
    main()
