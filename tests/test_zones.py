"""Forbidden zones: the planner clips by them and reports what they leave, the executor refuses them."""

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point

from toolkit.geometry import Plane
from toolkit.planning import ForbiddenZone, load_plans, plan_residue, save_plans, zone_clearance
from toolkit.planning.outline import read_outline
from toolkit.sim import World


@pytest.fixture(scope="module")
def dot():
    with World(seed=0, error_model=None) as world:
        res = world.phantom.residues[0]  # the dot, about 6 mm across
        yield res, np.vstack([res.interior, res.contour])


def test_a_zone_measures_distance_across_its_plane():
    z = ForbiddenZone.from_disc([0.0, 0.0], 1.0)
    d = z.distance([[3.0, 0.0, -5.0], [0.5, 0.0, 2.0], [0.0, -2.0, 0.0]])
    np.testing.assert_allclose(d, [2.0, 0.0, 1.0], atol=1e-3)  # a prism along z: height does not matter
    sq = ForbiddenZone.from_polygon([[0, 0], [2, 0], [2, 2], [0, 2]], label="vessel")
    assert sq.label == "vessel" and sq.kind == "polygon" and sq.polygon.area == pytest.approx(4.0)
    np.testing.assert_allclose(zone_clearance([[3.0, 1.0, 0.0]], [z, sq]), [1.0])
    assert np.isinf(zone_clearance([[3.0, 1.0, 0.0]], []))


def test_one_via_point_rule_for_planner_executor_and_tree():
    from toolkit.zones import first_too_close, too_close

    disc = ForbiddenZone.from_disc([0.0, 0.0], 1.0, label="vessel")
    far = ForbiddenZone.from_disc([10.0, 0.0], 1.0)
    segs = [np.array([[4.0, 0.0, -3.0], [3.0, 0.0, -3.0]]),  # 3 and 2 mm from the disc
            np.array([[2.4, 0.0, -3.0], [1.8, 0.0, -3.0], [2.2, 0.0, -3.0]])]  # 1.4, 0.8, 1.2 mm
    bad = too_close(segs, [disc, far], 1.5)
    assert [b.tolist() for b in bad] == [[False, False], [True, True, True]]
    k, i, point, d, zone = first_too_close(segs, [disc, far], 1.5)
    assert (k, i, zone.label) == (1, 1, "vessel") and d == pytest.approx(0.8, abs=1e-3)
    assert point.tolist() == [1.8, 0.0, -3.0]
    assert first_too_close(segs, [disc, far], 0.5) is None  # every via-point at least 0.5 mm away
    assert first_too_close(segs, [], 1.5) is None


def test_bad_zones_are_refused_by_name():
    with pytest.raises(ValueError, match="radius_mm"):
        ForbiddenZone.from_disc([0, 0], -1.0)
    with pytest.raises(ValueError, match="centre"):
        ForbiddenZone.from_disc([0, 0, 0, 0], 1.0)
    with pytest.raises(ValueError, match="vertices must enclose an area"):
        ForbiddenZone.from_polygon([[0, 0], [1, 1], [2, 2]])
    with pytest.raises(TypeError, match="forbidden_zones must hold ForbiddenZone"):
        plan_residue([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 0]], forbidden_zones=[(0, 0, 1)])


@settings(max_examples=40, deadline=None)
@given(tilt=st.floats(0.0, 0.9), az=st.floats(0.0, 6.28), x=st.floats(-2.0, 2.0), y=st.floats(-2.0, 2.0))
def test_the_cross_section_on_another_plane_is_the_prism(tilt, az, x, y):
    """A point of another plane lies in the zone's cross-section with it iff the prism holds it."""
    zone = ForbiddenZone.from_polygon([[-1, -0.5], [1.2, -0.8], [0.9, 1.1], [-0.7, 0.6]])
    n = [np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)]
    plane = Plane.from_point_normal([0.3, -0.2, -4.0], n)
    section = zone.on_plane(plane)
    p3 = plane.world_from_plane([[x, y]])
    inside_prism = zone.distance(p3)[0] == 0.0
    d_edge = shapely.distance(section.exterior, Point(x, y))
    if d_edge > 1e-6:  # away from the edge, both agree exactly
        assert section.contains(Point(x, y)) == inside_prism


def _independent_coverage(plan, points, r):
    """Each point's distance to the tool-down path in 3D (segments as polylines)."""
    d = np.full(len(points), np.inf)
    for seg in plan.segments:
        seg = np.asarray(seg, float)
        if len(seg) == 1:
            d = np.minimum(d, np.linalg.norm(points - seg[0], axis=1))
            continue
        a, b = seg[:-1], seg[1:]
        ab = b - a
        t = np.clip(((points[:, None, :] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0, 1)
        q = a + t[..., None] * ab
        d = np.minimum(d, np.linalg.norm(points[:, None, :] - q, axis=-1).min(axis=1))
    return d <= r


def test_plans_keep_the_tool_out_and_treat_everything_else(dot):
    res, surface = dot
    c = res.contour.mean(axis=0)
    zone = ForbiddenZone.from_disc(c[:2] + [1.5, 0.0], 1.0, label="vessel")
    plans = plan_residue(res.contour, surface, forbidden_zones=[zone])
    assert plans
    free = plan_residue(res.contour, surface)
    region = read_outline(plans[0].plane.plane_from_world(res.contour), ordered=None)
    inside = region.intersection(zone.on_plane(plans[0].plane)).area  # tumor under the zone: untreatable
    for p in plans:
        r = p.tool_radius
        via = np.vstack(p.segments)
        assert zone_clearance(via, [zone]).min() >= r + 0.5  # the disc stays out, with the margin
        assert p.forbidden_zones == (zone,)
        # the tumor left: at least what lies in the zone, and only the margin's band more
        assert inside - 0.05 <= p.metrics.forbidden_untreated_mm2 <= inside + 6.0
        # judged independently on the residue's own surface points: all that is missed lies near the zone
        covered = _independent_coverage(p, res.interior, r + 1e-6)
        assert covered.mean() < free[0].metrics.coverage
        missed = res.interior[~covered]
        assert len(missed) and zone.distance(missed).max() <= 0.5 + 0.6


def test_a_residue_under_a_zone_gets_no_plan(dot):
    res, surface = dot
    zone = ForbiddenZone.from_disc(res.contour.mean(axis=0)[:2], 8.0)
    assert plan_residue(res.contour, surface, forbidden_zones=[zone]) == []


def test_zones_round_trip_with_their_plans(dot, tmp_path):
    res, surface = dot
    zone = ForbiddenZone.from_polygon(res.contour[:40:8, :2].tolist() + [res.contour.mean(axis=0)[:2].tolist()],
                                      label="sulcus")
    plans = plan_residue(res.contour, surface, forbidden_zones=[zone], max_plans=1)
    back = load_plans(save_plans({1: plans}, tmp_path / "p.json"))[1][0]
    z = back.forbidden_zones[0]
    assert z.label == "sulcus" and z.polygon.equals(zone.polygon)
    np.testing.assert_array_equal(z.plane.normal, zone.plane.normal)
    assert back.metrics == plans[0].metrics


def test_the_executor_refuses_a_plan_that_enters_a_zone(dot):
    from toolkit.control import execute_plan

    res, surface = dot
    plan = plan_residue(res.contour, surface, max_plans=1)[0]  # planned without the zone
    with World(seed=0) as world:
        t0 = world.robot.time
        zone = ForbiddenZone.from_disc(plan.segments[0][0], 0.5, label="vessel")
        with pytest.raises(ValueError, match="refuses the plan: via-point 0 of segment 0 .* forbidden zone 'vessel'"):
            execute_plan(world.robot, object(), plan, forbidden_zones=[zone])
        assert world.robot.time == t0  # refused before any motion
