"""The whole procedure on the simulated bench (thesis §6.2.3-6.2.4, Table 6.1).

Run: ``python benchmarks/procedure.py``.

The tree of Fig. 2.4 (``toolkit.procedure.run_procedure``) on the default phantom with the
default error model, ``AutoSurgeon`` and the vision-guided executor (stereo + SFE). Judged in
ground truth after the run (``toolkit.evaluation.procedure_outcome``):

- every residue cleared to >= 99.5 % of its area, zero collisions, within at most 2 rounds;
- healthy tissue removed against what the same chosen plans remove with a perfect robot
  (executed as planned, open loop, at the same speed);
- robot time against the thesis' 6 minutes, and the time per subtask against Table 6.1: wall
  time (compute, and rendering for the simulated scan, execution and check) and robot time.
"""

from __future__ import annotations

import time

import numpy as np

from toolkit.control import execute_open_loop
from toolkit.procedure import ProcedureOptions, run_procedure
from toolkit.sim import World

THESIS_TABLE_6_1 = {"scanning": 196, "3D reconstruction": 2, "tumor localization": 3, "planning": 1, "execute": 136,
                    "check": 2}
COMPUTE = ("3D reconstruction", "tumor localization", "contour smoothing", "small area planning", "zigzag planning",
           "contour-parallel planning", "spiral planning", "select")


def perfect_robot(phantom, plans):
    """Healthy tissue the chosen plans remove when a perfect robot follows them as planned."""
    with World(phantom, seed=0, error_model=None) as world:
        for plan in plans:
            execute_open_loop(world.robot, plan)
        return world.tissue.outcome()


def main():
    t0 = time.perf_counter()
    with World(seed=0) as world:
        result = run_procedure(world, options=ProcedureOptions(tick_hz=10.0))
        robot_s = world.robot.time
        phantom = world.phantom
    wall = time.perf_counter() - t0
    o = result.outcome
    print(f"default phantom, default error model, AutoSurgeon, stereo + SFE: {result.status.name} in "
          f"{len(result.rounds)} round(s), {robot_s:.0f} s of robot time (thesis: about 360 s), {wall:.0f} s wall")
    print(f"\n{'true residue':<16}{'area mm2':>10}{'left mm2':>10}{'left %':>8}{'cleared':>9}{'detected':>10}")
    for r in o.residues:
        print(f"{r['id']:<3}{r['label']:<13}{r['area_mm2']:>10.2f}{r['left_mm2']:>10.3f}{r['left_pct']:>8.2f}"
              f"{str(r['cleared']):>9}{str(r['detected']):>10}")
    chosen = [d.plan for rnd in result.rounds for d in rnd["choice"].values() if d.action == "approve"]
    ideal = perfect_robot(phantom, chosen)
    print(f"\nhealthy tissue removed {o.healthy_removed_mm2:.2f} mm2; the same {len(chosen)} plan(s) with a perfect "
          f"robot: {ideal.healthy_removed_mm2:.2f} mm2 ({o.healthy_removed_mm2 / ideal.healthy_removed_mm2:.2f}x, "
          "goal <= 1.3x); collisions "
          f"{o.collisions}; checks agreeing with the truth {o.check_agreement:.0%} of {len(o.checks)}; "
          f"success (all detected and cleared, last check clean, no collision): {o.success}")
    print("patterns chosen: " + ", ".join(f"residue {rid} {d.plan.pattern}" for rnd in result.rounds
                                          for rid, d in rnd["choice"].items() if d.plan is not None))
    t = result.time_table()
    planning = t.loc[[a for a in t.index if "planning" in a or a in ("contour smoothing", "select")]].sum()
    rows = [("scanning", t.loc["scanning"]), ("3D reconstruction", t.loc["3D reconstruction"]),
            ("tumor localization", t.loc["tumor localization"]), ("planning", planning),
            ("execute", t.loc["execute"]), ("check", t.loc["check"])]
    print(f"\n{'subtask (Table 6.1)':<22}{'thesis s':>10}{'robot s':>10}{'wall s':>9}")
    for name, row in rows:
        print(f"{name:<22}{THESIS_TABLE_6_1[name]:>10.0f}{row['robot_s']:>10.1f}{row['wall_s']:>9.2f}")
    compute = t.loc[[a for a in COMPUTE if a in t.index], "wall_s"].sum()
    print(f"compute (reconstruction, localization, planning, select; no rendering): {compute:.2f} s in "
          f"{len(result.rounds)} round(s) (thesis about 8 s; goal <= 5 s per round). Wall time of scanning, execute "
          "and check is mostly the simulator's rendering.")


if __name__ == "__main__":
    main()
