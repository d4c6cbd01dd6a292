"""Tests of the residue outline generators."""

import numpy as np
import pytest
from shapely.geometry import Polygon

from toolkit import shapes
from toolkit.geometry import circularity, is_ccw, polygon_area


@pytest.mark.parametrize("name", sorted(shapes.SHAPES))
def test_every_shape_is_simple_ccw_and_dense(name):
    poly = shapes.make_shape(name)
    assert poly.ndim == 2 and poly.shape[1] == 2 and len(poly) >= 3
    assert is_ccw(poly)
    assert Polygon(poly).is_valid
    edges = np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1)
    assert edges.max() <= 0.1 + 1e-9
    assert not np.array_equal(poly[0], poly[-1])


def test_dot_area_and_circularity():
    d = shapes.dot(6.35, n=2000)
    assert polygon_area(d) == pytest.approx(np.pi * 3.175**2, rel=1e-5)
    assert circularity(d) == pytest.approx(1.0, abs=1e-5)


def test_spot_is_below_the_tool_area():
    assert polygon_area(shapes.spot(2.5)) < 7.07


def test_ellipse_area():
    assert polygon_area(shapes.ellipse(4.0, 2.0, n=4000)) == pytest.approx(np.pi * 8.0, rel=1e-5)


def test_star_keeps_its_sharp_tips():
    s = shapes.star(5, 4.0, 1.5)
    r = np.hypot(s[:, 0], s[:, 1])
    assert r.max() == pytest.approx(4.0) and r.min() == pytest.approx(1.5)


def test_u_shape_by_hand():
    u = shapes.u_shape(6.0, 5.0, 2.0)
    assert polygon_area(u) == pytest.approx(24.0)
    assert not Polygon(u).contains(Polygon(u).centroid)


def test_tendrils_are_narrower_than_the_tool():
    for seed in range(5):
        poly = Polygon(shapes.tendril_blob(2.5, n_tendrils=3, tendril_width_mm=1.2, seed=seed))
        opened = poly.buffer(-1.5).buffer(1.5)  # what a Ø3 mm disc can reach without leaving the shape
        assert poly.difference(opened).area > 1.5


def test_serrated_blob_has_teeth():
    s = shapes.serrated_blob(3.0, teeth=12, depth=0.25, seed=1)
    assert circularity(s) < 0.85


@pytest.mark.parametrize(
    "call, error, message",
    [
        (lambda: shapes.dot(-1.0), ValueError, "diameter_mm must be > 0"),
        (lambda: shapes.star(2), ValueError, "n_points must be an int >= 3"),
        (lambda: shapes.star(5, 2.0, 3.0), ValueError, "r_inner_mm must be < r_outer_mm"),
        (lambda: shapes.u_shape(4.0, 4.0, 2.0), ValueError, "thickness_mm must be < width_mm / 2"),
        (lambda: shapes.make_shape("cube"), ValueError, "shape must be one of"),
        (lambda: shapes.make_shape("dot", radius=1), TypeError, "bad parameters for shape 'dot'"),
        (lambda: shapes.densify([[0, 0], [1, 1]]), ValueError, r"polygon must have shape \(N, 2\)"),
    ],
)
def test_shape_errors(call, error, message):
    with pytest.raises(error, match=message):
        call()
