"""Approvals: the digest of the plan as executed, who and when; a changed plan no longer matches."""

import numpy as np
import pytest

from toolkit.planning import ForbiddenZone, load_plans, plan_residue, save_plans
from toolkit.robot import Approval, plan_digest
from toolkit.sim import World


@pytest.fixture(scope="module")
def plan():
    with World(seed=0, error_model=None) as world:
        res = world.phantom.residues[0]
        return plan_residue(res.contour, np.vstack([res.interior, res.contour]), max_plans=1)[0]


def test_the_digest_survives_a_save_and_load(plan, tmp_path):
    back = load_plans(save_plans({1: [plan]}, tmp_path / "p.json"))[1][0]
    assert plan_digest(back) == plan_digest(plan)
    a = Approval.of(plan, "Dr. Hu")
    assert Approval.load(a.save(tmp_path / "approval.json")) == a and a.matches(back)


def test_any_change_breaks_the_match(plan):
    from dataclasses import replace

    a = Approval.of(plan, "Dr. Hu")
    moved = [g.copy() for g in plan.segments]
    moved[0][0, 2] += 1e-6  # one via-point moved by a nanometre (1e-6 mm)
    assert not a.matches(replace(plan, segments=moved))
    assert not a.matches(replace(plan, tool=replace(plan.tool, radius_mm=plan.tool_radius + 0.1)))
    assert not a.matches(replace(plan, tool=replace(plan.tool, zone_margin_mm=0.2)))  # the executor's margin
    assert not a.matches(replace(plan, tool=replace(plan.tool, spot_tol_mm=0.5)))
    assert not a.matches(replace(plan, forbidden_zones=(ForbiddenZone.from_disc([0, 0], 1.0),)))
    assert a.matches(replace(plan, metrics=plan.metrics))  # what the executor does not use may differ


def test_bad_approvals_are_refused_by_name(tmp_path):
    digest = "0" * 64
    with pytest.raises(ValueError, match="digest must be 64 lowercase hex"):
        Approval("abc", "Dr. Hu", "2026-12-16T12:00:00+00:00")
    with pytest.raises(ValueError, match="approved_by must name"):
        Approval(digest, " ", "2026-12-16T12:00:00+00:00")
    with pytest.raises(ValueError, match="must carry its time zone"):
        Approval(digest, "Dr. Hu", "2026-12-16T12:00:00")
    (tmp_path / "x.json").write_text("{}")
    with pytest.raises(ValueError, match="is not an approval file"):
        Approval.load(tmp_path / "x.json")
    with pytest.raises(TypeError, match="plan must have segments"):
        plan_digest(object())
