"""The whole procedure on the simulated bench (thesis §6.2.3-6.2.4, Table 6.1).

Run: ``python benchmarks/procedure.py``.

The tree of Fig. 2.4 (``toolkit.procedure.run_procedure``) on the default phantom with the
default error model, ``AutoSurgeon`` and the vision-guided executor (stereo + SFE). Judged in
ground truth after the run (``toolkit.evaluation.procedure_outcome``):

- every residue cleared to >= 99.5 % of its area, zero collisions, within at most 2 rounds;
- healthy tissue removed against what the same chosen plans remove with a perfect robot
  (executed as planned, open loop, at the same speed);
- robot time against the thesis' 6 minutes, and the time per subtask against Table 6.1: wall
  time (compute, and rendering for the simulated scan, execution and check) and robot time;
- with a forbidden zone marked by the surgeon: the tumor the plan leaves, the clearance kept,
  and whether the simulator's tissue inside the zone was touched.
"""

from __future__ import annotations

import time

import numpy as np

from toolkit.control import execute_open_loop
from toolkit.evaluation import judged_procedure
from toolkit.procedure import ProcedureOptions
from toolkit.sim import World

THESIS_TABLE_6_1 = {"scanning": 196, "3D reconstruction": 2, "tumor localization": 3, "planning": 1, "execute": 136,
                    "check": 2}
COMPUTE = ("3D reconstruction", "tumor localization", "contour smoothing", "small area planning", "zigzag planning",
           "contour-parallel planning", "mixed planning", "select")


def perfect_robot(phantom, plans):
    """Healthy tissue the chosen plans remove when a perfect robot follows them as planned."""
    with World(phantom, seed=0, error_model=None) as world:
        for plan in plans:
            execute_open_loop(world.robot, plan)
        return world.tissue.outcome()


def main():
    t0 = time.perf_counter()
    with World(seed=0) as world:
        result = judged_procedure(world, options=ProcedureOptions(tick_hz=10.0))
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
    forbidden_zone()


class _MarksAVessel:
    """A surgeon who marks a 1 mm vessel beside the centre of the first residue, re-plans, and
    approves the best plan of every residue."""

    def __init__(self):
        self.zone = None

    def choose(self, residue, plans, context):
        from toolkit.procedure import Decision
        from toolkit.zones import ForbiddenZone

        if self.zone is None:
            self.zone = ForbiddenZone.from_disc(residue.centroid[:2] + [1.5, 0.0], 1.0, label="vessel")
            return Decision.replan("a vessel", forbidden_zones=[self.zone])
        return Decision.approve(plans[0])


def forbidden_zone():
    """The same procedure with a forbidden zone: what the plans leave, and whether the tissue in
    the zone was touched (ground truth)."""
    from toolkit.planning.outline import read_outline
    from toolkit.zones import zone_clearance

    surgeon = _MarksAVessel()
    with World(seed=0) as world:
        result = judged_procedure(world, surgeon=surgeon, options=ProcedureOptions(tick_hz=10.0))
        zone, t = surgeon.zone, world.tissue
        x0, _, _, y1 = world.phantom.texture_extent
        rows, cols = np.mgrid[0:t.labels.shape[0], 0:t.labels.shape[1]]
        x, y = x0 + (cols.ravel() + 0.5) / t.ppm, y1 - (rows.ravel() + 0.5) / t.ppm
        inside = (zone.distance(np.column_stack([x, y, world.phantom.height(x, y)])) == 0).reshape(t.labels.shape)
        touched = int(np.count_nonzero(t.removed_healthy[inside] | ((t.labels[inside] > 0) & ~t.remaining[inside])))
        rnd = result.rounds[0]
        rid = next(r for r, d in rnd["choice"].items() if d.plan is not None and d.plan.forbidden_zones)
        plan, residue = rnd["choice"][rid].plan, next(r for r in rnd["residues"] if r.id == rid)
        region = read_outline(plan.plane.plane_from_world(residue.contour), ordered=None)
        under = region.intersection(zone.on_plane(plan.plane)).area
        via = zone_clearance(np.vstack(plan.segments), [zone]).min()
        true = zone_clearance(np.array([v.true for v in rnd["execution"][rid].via_points]), [zone]).min()
        o = result.outcome
        left = next(r for r in o.residues if r["left_mm2"] > 0.5)
    print(f"\nwith a 1 mm forbidden zone on residue {rid} ({residue.area_mm2:.1f} mm2): the plan leaves "
          f"{plan.metrics.forbidden_untreated_mm2:.2f} mm2 ({under:.2f} mm2 under the zone itself), via-points >= "
          f"{via:.2f} mm from it (tool radius {plan.tool_radius:.2f} + 0.5 margin), the true tip >= {true:.2f} mm; "
          f"tissue cells in the zone touched: {touched} of {int(inside.sum())}; true tumor left {left['left_mm2']:.2f} "
          f"mm2, {left['left_in_zones_mm2']:.2f} of it by the zone; cleared where allowed: "
          f"{all(r.get('cleared_where_allowed', r['cleared']) for r in o.residues)}; rounds {len(result.rounds)}; "
          f"checks agreeing {o.check_agreement:.0%}")


if __name__ == "__main__":
    main()
