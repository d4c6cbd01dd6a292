"""The ray-casting SFE renderer against ground truth."""

import cv2
import numpy as np
import pytest

from toolkit.geometry import Intrinsics, look_at, project_points
from toolkit.phantom import load_phantom
from toolkit.sim.render import HeightField, render_view

K = Intrinsics(520.0, 520.0, 299.5, 299.5, width=600, height=600)


@pytest.fixture(scope="module")
def scene():
    phantom = load_phantom()
    return phantom, HeightField(phantom)


def green_mask(image):
    img = image.astype(int)
    return (img[..., 1] > img[..., 0] + 40) & (img[..., 1] > img[..., 2] + 40)


@pytest.mark.parametrize("offset", [(0.0, 0.0, 12.0), (2.0, 1.0, 12.0), (-3.0, 2.0, 14.0)])
def test_green_pixels_are_where_the_pinhole_model_projects_the_residue(scene, offset):
    phantom, field = scene
    dot = phantom.residues[0]
    T = look_at(dot.centroid + np.array(offset), dot.centroid)
    r = render_view(field, T, K, fov_radius_px=300)
    mask = np.zeros((600, 600), np.uint8)
    for res in phantom.residues:  # every residue in view, the dot and the tendril blob
        px = project_points(res.contour, T, K)
        cv2.fillPoly(mask, [np.round(px * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
    mask[~r.hit] = 0  # outside the circular field
    projected = mask > 0
    green = green_mask(r.image)
    iou = (green & projected).sum() / (green | projected).sum()
    assert iou > 0.93, iou
    # what disagrees lies on the outline: within 2 px of the projected contour
    edge = cv2.dilate(cv2.Canny(mask * 255, 50, 150), np.ones((5, 5), np.uint8)) > 0
    assert np.count_nonzero((green ^ projected) & ~edge) < 0.01 * projected.sum()


def test_hit_points_lie_on_the_surface(scene):
    phantom, field = scene
    T = look_at([4.0, -3.0, 10.0], [1.0, 0.0, -6.0])
    r = render_view(field, T, K)
    pts = r.points[r.hit]
    assert len(pts) > 100_000
    assert np.abs(pts[:, 2] - phantom.height(pts[:, 0], pts[:, 1])).max() < 0.01
    # and each lies on its pixel's ray: projecting it lands on its own pixel
    rows, cols = np.nonzero(r.hit)
    sel = np.linspace(0, len(rows) - 1, 2000).astype(int)
    px = project_points(r.points[rows[sel], cols[sel]].astype(np.float64), T, K)
    np.testing.assert_allclose(px, np.column_stack([cols[sel], rows[sel]]), atol=0.05)


def test_depth_straight_down_by_hand(scene):
    phantom, field = scene
    T = look_at([0.0, 0.0, 13.0], [0.0, 0.0, -7.0])
    r = render_view(field, T, K)
    assert r.depth[300, 300] == pytest.approx(13.0 - float(phantom.height(0.0, 0.0)), abs=0.05)


def test_circular_field_of_view_and_misses(scene):
    _, field = scene
    T = look_at([0.0, 0.0, 12.0], [0.0, 0.0, -7.0])
    r = render_view(field, T, K, fov_radius_px=250)
    u, v = np.meshgrid(np.arange(600), np.arange(600))
    outside = (u - 299.5) ** 2 + (v - 299.5) ** 2 > 250**2
    assert not r.hit[outside].any() and np.all(r.image[outside] == 0)
    up = render_view(field, look_at([0.0, 0.0, 12.0], [0.0, 0.0, 30.0]), K)  # looking away from the cavity
    assert not up.hit.any() and np.isnan(up.depth).all()


def test_wet_surface_has_saturated_highlights_facing_the_sfe(scene):
    _, field = scene
    T = look_at([0.0, 0.0, 12.0], [0.0, 0.0, -7.0])
    dry = render_view(field, T, K, fov_radius_px=300)
    wet = render_view(field, T, K, fov_radius_px=300, wet=True)
    assert dry.specular.max() == 0 and not (dry.image.min(axis=2) >= 250).any()
    saturated = wet.image.min(axis=2) >= 250
    assert 0.001 < saturated.mean() < 0.2  # small glints, not a white-out
    assert np.all(wet.specular[saturated] > 0.25)  # they are where the surface faces the light
    np.testing.assert_array_equal(wet.hit, dry.hit)
