"""The tool has one home (toolkit.tool.Tool): configured once, it reaches the planner, the
executor, the check and the hardware cell's gate. Judged by what each of them used, and for the
gate by the arm's own path, not by what the caller passed."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from toolkit.planning import plan_residue
from toolkit.tool import DEFAULT_TOOL, Tool, tool_of

TWO_MM = Tool(radius_mm=2.0, zone_margin_mm=0.4, spot_tol_mm=0.15)


def test_the_default_tool_is_the_thesis_disc_and_bad_tools_are_named():
    assert DEFAULT_TOOL.area_mm2 == pytest.approx(7.07)
    assert Tool.from_area(np.pi * 4.0).radius_mm == pytest.approx(2.0)
    assert TWO_MM.area_mm2 == pytest.approx(4 * np.pi) and TWO_MM.out_of_reach_mm == pytest.approx(0.65)
    with pytest.raises(ValueError, match="radius_mm must be > 0"):
        Tool(radius_mm=-1.0)
    with pytest.raises(ValueError, match="zone_margin_mm must be >= 0, got -0.1"):
        Tool(zone_margin_mm=-0.1)
    with pytest.raises(ValueError, match="spot_tol_mm must be > 0"):
        Tool(spot_tol_mm=0.0)
    with pytest.raises(ValueError, match="tool_area must be > 0"):
        Tool.from_area(0.0)
    # the executor's tool is the plan's own; another is refused, none is the default
    plan = SimpleNamespace(tool=TWO_MM)
    assert tool_of(plan) is TWO_MM and tool_of(SimpleNamespace()) is DEFAULT_TOOL
    assert tool_of(SimpleNamespace(tool_radius=1.2)).radius_mm == 1.2  # a plan-like object's radius
    with pytest.raises(ValueError, match="tool must be the plan's own"):
        tool_of(plan, DEFAULT_TOOL)
    with pytest.raises(TypeError, match="tool must be a toolkit.tool.Tool, got float"):
        tool_of(SimpleNamespace(), 2.0)


def _disc(r=3.0, n=60):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    contour = np.column_stack([r * np.cos(a), r * np.sin(a), np.full(n, -5.0)])
    g = np.mgrid[-6:6.01:0.25, -6:6.01:0.25].reshape(2, -1).T
    return contour, np.column_stack([g, np.full(len(g), -5.0)])


def test_the_planner_plans_for_the_tool_and_the_plans_carry_it():
    # a residue of 10.2 mm²: larger than the default disc (7.07 mm²), smaller than a 2 mm one (12.6 mm²)
    contour, surface = _disc(r=1.8)
    plans = plan_residue(contour, surface, tool=TWO_MM)
    assert [p.pattern for p in plans] == ["small_area"] and plans[0].tool == TWO_MM and plans[0].tool_radius == 2.0
    assert len(plans[0].segments) == 1 and len(plans[0].segments[0]) == 1  # one spot covers it
    assert plans[0].metrics.coverage >= 0.995
    default = plan_residue(contour, surface)
    assert {p.pattern for p in default} <= {"zigzag", "contour_parallel", "mixed"}
    assert all(p.tool == DEFAULT_TOOL for p in default)
    # the thesis' notation still works, and a zone margin given to the planner is the plans' tool's
    via_area = plan_residue(contour, surface, tool_area=4 * np.pi, zone_margin_mm=0.4)[0]
    assert via_area.pattern == "small_area" and via_area.tool == TWO_MM.__class__(2.0, 0.4, DEFAULT_TOOL.spot_tol_mm)
    with pytest.raises(TypeError, match="tool must be a toolkit.tool.Tool"):
        plan_residue(contour, surface, tool=2.0)


def test_a_plan_on_disk_keeps_its_tool(tmp_path):
    from toolkit.planning.io import load_plans, plan_from_dict, plan_to_dict, save_plans

    contour, surface = _disc()
    plan = plan_residue(contour, surface, tool=TWO_MM, patterns=["zigzag"])[0]
    assert load_plans(save_plans([plan], tmp_path / "p.json"))[0][0].tool == TWO_MM
    old = plan_to_dict(plan)
    del old["tool"]  # a file written before the tool had a home: its radius alone
    assert plan_from_dict(old).tool == replace(DEFAULT_TOOL, radius_mm=2.0)


def test_a_tool_configured_once_reaches_the_planner_the_executor_and_the_check(monkeypatch):
    """The whole procedure with a 2 mm tool in ``ProcedureOptions`` and nowhere else: what the
    executor and the check actually used is recorded inside them."""
    import toolkit.control.execute as execute
    import toolkit.procedure.tree as tree
    from toolkit.procedure import ProcedureOptions, run_procedure
    from toolkit.sim import World

    used = {"execute": [], "check": []}
    run = execute.PlanExecution.run

    def recording_run(self):
        used["execute"].append((self.tool_radius, self.zone_margin_mm, self.spot_tol_mm))
        return run(self)

    check = tree.check_residue

    def recording_check(*args, **kwargs):
        used["check"].append(kwargs.get("tool"))
        return check(*args, **kwargs)

    monkeypatch.setattr(execute.PlanExecution, "run", recording_run)
    monkeypatch.setattr(tree, "check_residue", recording_check)
    with World(seed=0) as world:
        result = run_procedure(world, options=ProcedureOptions(tick_hz=200.0, max_rounds=1, tool=TWO_MM))
    plans = [p for ps in result.rounds[0]["plans"].values() for p in ps]
    assert plans and all(p.tool == TWO_MM for p in plans)
    assert used["execute"] and all(u == (2.0, 0.4, min(0.15, 0.5)) for u in used["execute"])
    assert used["check"] and all(t == TWO_MM for t in used["check"])


def test_the_gate_keeps_the_plans_disc_out_of_a_zone(tmp_path):
    """A path whose via-points keep 2 mm from a zone, but whose straight line between them comes
    within 1.6 mm of it: the tip never enters the zone, a 1.5 mm disc never does, a 2 mm disc
    would. Sent through the cell, the 2 mm plan stops at the gate; the arm's own path says
    where it went."""
    from toolkit.cell import send_plan
    from toolkit.robot import Approval
    from toolkit.bench import PointBench
    from toolkit.bench.standin import BENCH_WORLD_FROM_BASE
    from toolkit.zones import ForbiddenZone

    zone = ForbiddenZone.from_disc((0.0, 2.6), 1.0)  # a prism along z, forbidden up to 2 mm above z = 0
    points = np.array([[-3.5, 0.0, 1.0], [3.5, 0.0, 1.0]])
    assert zone.distance(points).min() > 2.0  # the via-points themselves keep the 2 mm disc out
    for tool, passes in ((DEFAULT_TOOL, True), (TWO_MM, False)):
        with PointBench(tmp_path / f"{tool.radius_mm}.jsonl", zones=[zone], noise_mm=0.02,
                        world_from_base=BENCH_WORLD_FROM_BASE) as b:
            b.cell.registration = b.exact_registration()
            b.cell.arm()
            plan = SimpleNamespace(pattern="zigzag", segments=[points], plane=None, tool=tool,
                                   tool_radius=tool.radius_mm, forbidden_zones=())
            ex = send_plan(b.cell, plan, Approval.of(plan, "Dr. Test"), tracker=b.tracker, lift_mm=0.0,
                           retract_mm=2.0, truth=b.arm.true_tip)
            b.settle_network()
            low = np.array(b.arm.path)
            low = low[low[:, 2] <= 2.0]
            assert ex.completed is passes, ex.reason
            if passes:
                assert zone.distance(low).min() < 2.0  # it went by within 2 mm: the 2 mm disc would have entered
            else:
                assert ex.reason == "refused" and "disc (radius 2.00 mm) would enter a forbidden zone" in ex.detail
                assert zone.distance(low).min() >= 2.0 - 0.05  # stopped at the disc's edge (tracking noise)
            assert b.cell.gate.tool is None  # the plan's tool was the gate's for that plan only
