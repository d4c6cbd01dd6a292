"""The plan chooser widget, driven from code as a person would drive it."""

import threading
import time

import numpy as np
import pytest

from toolkit.bt import Status
from toolkit.evaluation import judged_procedure
from toolkit.procedure import Instruments, ProcedureOptions, procedure_tree, run_procedure
from toolkit.viz import PlanChooser
from toolkit.sim import World

FAST = ProcedureOptions(tick_hz=200.0)


class Hand(threading.Thread):
    """Clicks the chooser: ``script`` is a list of callables ``(chooser) -> None``, one per decision."""

    def __init__(self, chooser, script):
        super().__init__(daemon=True)
        self.chooser, self.script, self.shown = chooser, list(script), []

    def run(self):
        for step in self.script:
            if not self.chooser.wait_shown(300):
                return
            self.shown.append((self.chooser.header.value, list(self.chooser.plan_picker.options),
                               self.chooser.figure.value, self.chooser.table.value, self.chooser.view3d.value))
            step(self.chooser)
            while self.chooser.pending:  # until choose() has returned
                time.sleep(0.01)


def _zone_then_second(ch):
    ch.add_disc(1.5, 0.0, 1.0, "vessel")
    ch.replan_button.click()


def _second(ch):
    ch.pick(2)
    ch.approve_button.click()


def _first(ch):
    ch.approve_button.click()


def test_the_procedure_goes_on_with_the_plan_the_person_picked():
    chooser = PlanChooser(meshcat=True)
    hand = Hand(chooser, [_zone_then_second, _second, _first, _first, _first])
    hand.start()
    try:
        with World(seed=0) as world, chooser.ui_ticks() as on_tick:
            result = judged_procedure(world, surgeon=chooser, options=FAST, on_tick=on_tick)
            tissue, phantom = world.tissue, world.phantom
    finally:
        chooser.close()
    assert result.status is Status.SUCCESS
    rnd = result.rounds[0]
    d = chooser.decisions
    assert [x.action for x in d[:3]] == ["replan", "approve", "approve"]
    zone = d[0].forbidden_zones[0]
    assert zone.label == "vessel" and result.tree.blackboard["forbidden_zones"] == (zone,)
    first = next(rid for rid, c in rnd["choice"].items() if c is d[1])
    approved = rnd["choice"][first].plan
    # what the person saw the second time: the re-planned plans, and the second of them went on
    header, options, png, table, view = hand.shown[1]
    assert "attempt 2" in header and options[1].startswith("2 ")
    assert approved is rnd["plans"][first][1] and approved.forbidden_zones == (zone,)
    assert d[1].approval.matches(approved) and d[1].approval.approved_by == chooser.surgeon  # for the cell
    assert rnd["execution"][first].completed
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and "left_by_zones_mm2" in table and "<iframe srcdoc=" in view
    assert approved.metrics.forbidden_untreated_mm2 > 2.5  # at least the tumor under the 1 mm disc
    # the simulator's tissue: nothing inside the zone was touched (the wall under each tissue cell)
    x0, _, _, y1 = phantom.texture_extent
    rows, cols = np.mgrid[0:tissue.labels.shape[0], 0:tissue.labels.shape[1]]
    x, y = x0 + (cols.ravel() + 0.5) / tissue.ppm, y1 - (rows.ravel() + 0.5) / tissue.ppm
    inside = (zone.distance(np.column_stack([x, y, phantom.height(x, y)])) == 0).reshape(tissue.labels.shape)
    assert inside.sum() > 100
    assert not tissue.removed_healthy[inside].any()
    assert (tissue.remaining[inside] == (tissue.labels[inside] > 0)).all()
    # the check does not count what the surgeon left: one round, that residue clean, tumor excluded
    check = rnd["check"][first]
    assert check.clean and check.excluded_mm2 > 1.0 and len(result.rounds) == 1
    truth = next(r for r in result.outcome.residues if r["left_mm2"] > 1.0)  # the truth says what is left
    assert not truth["cleared"] and not result.outcome.success
    assert truth["left_in_zones_mm2"] > 0.9 * truth["left_mm2"] and truth["cleared_where_allowed"]
    assert result.outcome.check_agreement == 1.0  # the check and the truth agree on what was left to do


def test_halt_in_the_chooser_ends_the_procedure():
    chooser = PlanChooser(meshcat=False)
    hand = Hand(chooser, [lambda ch: ch.halt_button.click()])
    hand.start()
    with World(seed=0) as world:
        result = run_procedure(world, surgeon=chooser, options=FAST)
    assert result.status is Status.FAILURE and "halted in the plan chooser" in result.halted
    assert chooser.decisions[0].action == "halt"


def test_a_halt_of_the_tree_releases_a_waiting_chooser():
    chooser = PlanChooser(meshcat=False)
    with World(seed=0) as world:
        tree = procedure_tree(world.robot, Instruments.from_world(world), chooser, options=FAST)
        for _ in range(200_000):
            tree.tick()
            if chooser.pending:
                break
            time.sleep(0.002)
        assert chooser.pending and tree.node("select").status is Status.RUNNING
        for _ in range(20):  # the tree keeps ticking while the person thinks
            assert tree.tick() is Status.RUNNING
        t0 = time.perf_counter()
        tree.reset()
        assert time.perf_counter() - t0 < 1.0 and not chooser.pending
        assert not tree.node("select")._thread.is_alive()


def test_bad_zone_input_is_reported_not_added():
    chooser = PlanChooser(meshcat=False)
    assert chooser.add_polygon([[0, 0], [1, 1], [2, 2]]) is None  # no residue shown yet
    assert "zone not added" in chooser.status.value and chooser.zones == []
    with pytest.raises(ValueError, match="rank"):
        chooser.pick(1)
