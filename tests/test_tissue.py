"""Suction ablation: what the tool removes, collisions, and what the SFE then sees."""

import numpy as np
import pytest

from toolkit.geometry import look_at
from toolkit.phantom import load_phantom
from toolkit.planning import plan_residue
from toolkit.sim import ErrorModel, HeightField, SimRaven, render_view
from toolkit.sim.sfe import SfeOptics
from toolkit.sim.tissue import Tissue


@pytest.fixture(scope="module")
def phantom():
    return load_phantom()


@pytest.fixture(scope="module")
def dot_plan(phantom):
    dot = phantom.residues[0]
    surface = np.vstack([dot.interior, phantom.sample_surface(30000, seed=0)])
    return plan_residue(dot.contour, surface, patterns=["contour_parallel"])[0]


def execute(plan, robot, lift_mm=0.5):
    for seg in plan.segments:
        path = seg + plan.plane.normal * lift_mm  # suction works just above the tissue
        robot.move_to(path[0] + [0, 0, 3.0])
        robot.move_to(path[0])
        robot.follow_path(path, speed_mm_s=1.0)
        robot.move_to(path[-1] + [0, 0, 3.0])


def test_a_disc_is_cleared_in_reach_and_nothing_out_of_reach(phantom):
    tissue = Tissue(phantom)
    dot = phantom.residues[0]
    c = dot.centroid
    assert not tissue.apply_tool(c + [0, 0, 2.0])  # 2 mm above: out of reach
    assert tissue.outcome().removed_fraction == 0.0
    assert tissue.apply_tool(c + [0, 0, 0.5])
    cleared = tissue.outcome().initial_tumor_mm2[1] - tissue.outcome().residual_tumor_mm2[1]
    assert cleared == pytest.approx(np.pi * 1.5**2, rel=0.03)  # one Ø3 mm disc of the dot
    assert tissue.outcome().healthy_removed_mm2 == 0.0  # all inside the dot


def test_perfect_robot_executing_a_plan_removes_the_residue(phantom, dot_plan):
    tissue = Tissue(phantom)
    robot = SimRaven()
    robot.listeners.append(tissue.on_robot_step)
    execute(dot_plan, robot)
    o = tissue.outcome()
    assert o.residual_tumor_mm2[1] < 0.01 * o.initial_tumor_mm2[1]
    assert o.residual_tumor_mm2[2] == pytest.approx(o.initial_tumor_mm2[2])  # the other residue untouched
    assert o.healthy_removed_mm2 == pytest.approx(dot_plan.metrics.over_cover_mm2, abs=1.5)
    assert o.collisions == ()


def test_robot_error_leaves_residue_and_hits_the_wall(phantom, dot_plan):
    """Why the thesis needs vision feedback: open-loop execution with 1-2 mm of tip error."""
    tissue = Tissue(phantom)
    robot = SimRaven(error_model=ErrorModel(seed=0))
    robot.listeners.append(tissue.on_robot_step)
    execute(dot_plan, robot)
    o = tissue.outcome()
    assert o.residual_tumor_mm2[1] > 0.02 * o.initial_tumor_mm2[1] or o.healthy_removed_mm2 > 2 * dot_plan.metrics.over_cover_mm2


def test_collision_is_reported_with_its_depth(phantom):
    tissue = Tissue(phantom)
    x, y = 5.0, -6.0
    tissue.apply_tool([x, y, float(phantom.height(x, y)) - 1.0], time=3.5)
    (hit,) = tissue.outcome().collisions
    assert hit.time == 3.5 and hit.depth_mm == pytest.approx(1.0, abs=1e-6)


def test_the_sfe_sees_what_was_removed(phantom, dot_plan):
    tissue = Tissue(phantom)
    robot = SimRaven()
    robot.listeners.append(tissue.on_robot_step)
    field = HeightField(phantom)
    optics = SfeOptics()
    dot = phantom.residues[0]
    T = look_at(dot.centroid + [0, 0, 12.0], dot.centroid)

    import cv2

    from toolkit.geometry import project_points

    dot_mask = np.zeros((600, 600), np.uint8)
    px = project_points(dot.contour, T, optics.intrinsics)
    cv2.fillPoly(dot_mask, [np.round(px * 16).astype(np.int32)], 1, cv2.LINE_8, 4)

    def green_in_dot():
        img = render_view(field, T, optics.intrinsics, fov_radius_px=optics.fov_radius_px).image.astype(int)
        green = (img[..., 1] > img[..., 0] + 40) & (img[..., 1] > img[..., 2] + 40)
        return np.count_nonzero(green & (dot_mask > 0))

    before = green_in_dot()
    execute(dot_plan, robot)
    field.texture = tissue.texture
    after = green_in_dot()
    assert before > 20_000 and after < 0.01 * before
