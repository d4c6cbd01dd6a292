"""Tests of toolkit.geometry: hand-checkable values, OpenCV as an oracle, and invariants."""

import cv2
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from toolkit.geometry import (
    Intrinsics,
    Plane,
    apply_transform,
    circularity,
    distort_normalized,
    fit_plane,
    invert_transform,
    is_ccw,
    look_at,
    orient_ccw,
    pixel_rays,
    polygon_area,
    polygon_centroid,
    polygon_perimeter,
    project_points,
    rigid_transform,
    rotation_about,
    signed_area,
    undistort_normalized,
)
from toolkit.shapes import u_shape

SQUARE_CCW = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
SQUARE_CW = SQUARE_CCW[::-1]


# ------------------------------------------------------------------ polygons


@pytest.mark.parametrize("square", [SQUARE_CCW, SQUARE_CW], ids=["ccw", "cw"])
def test_unit_square_by_hand(square):
    assert polygon_area(square) == 1.0
    assert polygon_perimeter(square) == 4.0
    assert circularity(square) == pytest.approx(np.pi / 4, abs=1e-15)


def test_signed_area_sign_follows_orientation():
    assert signed_area(SQUARE_CCW) == 1.0
    assert signed_area(SQUARE_CW) == -1.0
    assert is_ccw(SQUARE_CCW) and not is_ccw(SQUARE_CW)


def test_repeated_closing_vertex_is_ignored():
    closed = np.vstack([SQUARE_CW, SQUARE_CW[:1]])
    assert polygon_area(closed) == 1.0
    assert polygon_perimeter(closed) == 4.0
    assert orient_ccw(closed).shape == (4, 2)


def test_right_triangle_by_hand():
    tri = [[0, 0], [3, 0], [0, 4]]
    assert polygon_area(tri) == 6.0
    assert polygon_perimeter(tri) == 12.0
    assert circularity(tri) == pytest.approx(4 * np.pi * 6 / 144)


def test_2000_gon_circularity_is_one():
    t = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    ngon = np.column_stack([np.cos(t), np.sin(t)]) * 7.3 + [100.0, -50.0]
    assert abs(circularity(ngon) - 1.0) < 1e-3
    assert polygon_area(ngon) == pytest.approx(np.pi * 7.3**2, rel=1e-5)


def test_area_exact_far_from_origin():
    far = SQUARE_CCW * 1e-3 + 1e6
    assert polygon_area(far) == pytest.approx(1e-6, rel=1e-9)


def test_orient_ccw_reverses_only_clockwise():
    np.testing.assert_array_equal(orient_ccw(SQUARE_CCW), SQUARE_CCW)
    np.testing.assert_array_equal(orient_ccw(SQUARE_CW), SQUARE_CCW)
    assert is_ccw(orient_ccw(SQUARE_CW))


def test_centroid_of_u_shape_lies_outside():
    u = u_shape(6.0, 5.0, 2.0)
    c = polygon_centroid(u)
    # U of width 6, height 5, arms 2 thick, bottom bar 2 thick, centred on the origin
    # moments about y = -2.5: bar 6x2 at y=1 -> 12*1; arms 2 of 2x3 at y=3.5 -> 12*3.5; area 24
    assert c[0] == pytest.approx(0.0, abs=1e-12)
    assert c[1] == pytest.approx(-2.5 + (12 * 1.0 + 12 * 3.5) / 24.0)
    from shapely.geometry import Point, Polygon

    assert not Polygon(u).contains(Point(c))


@pytest.mark.parametrize("func", [polygon_area, polygon_perimeter, circularity, signed_area, orient_ccw])
@pytest.mark.parametrize(
    "bad, message",
    [
        ([[0, 0], [1, 1]], r"points must have shape \(N, 2\) with N >= 3, got \(2, 2\)"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], r"points must have shape \(N, 2\) with N >= 3, got \(3, 3\)"),
        ([0, 1, 2], r"points must have shape \(N, 2\) with N >= 3, got \(3,\)"),
        ([[0, 0], [1, np.nan], [0, 1]], r"points must be finite"),
        ([[0, 0], [1, np.inf], [0, 1]], r"points must be finite"),
    ],
)
def test_polygon_functions_reject_bad_input(func, bad, message):
    with pytest.raises(ValueError, match=message):
        func(bad)


def test_polygon_functions_reject_wrong_type():
    with pytest.raises(TypeError, match="points must be array-like of numbers, got str"):
        polygon_area("square")
    with pytest.raises(TypeError, match="points must be array-like"):
        polygon_area(None)


def test_circularity_of_coincident_points_raises():
    with pytest.raises(ValueError, match="non-zero perimeter"):
        circularity([[1, 1], [1, 1], [1, 1]])


def _star_polygon(radii, centre=(0.0, 0.0)):
    t = np.linspace(0, 2 * np.pi, len(radii), endpoint=False)
    return np.column_stack([radii * np.cos(t), radii * np.sin(t)]) + centre


radii_st = st.lists(st.floats(0.5, 10.0), min_size=3, max_size=60).map(np.array)


@settings(max_examples=150, deadline=None)
@given(radii=radii_st, angle=st.floats(-np.pi, np.pi), shift=st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)),
       flip=st.booleans())
def test_area_and_circularity_invariant_under_rigid_motion(radii, angle, shift, flip):
    poly = _star_polygon(radii)
    c, s = np.cos(angle), np.sin(angle)
    moved = poly @ np.array([[c, s], [-s, c]]) + shift
    if flip:
        moved = moved[::-1]
    assert polygon_area(moved) == pytest.approx(polygon_area(poly), rel=1e-9, abs=1e-9)
    assert circularity(moved) == pytest.approx(circularity(poly), rel=1e-9, abs=1e-12)
    assert 0 < circularity(poly) <= 1.0 + 1e-12


@settings(max_examples=100, deadline=None)
@given(radii=radii_st)
def test_area_agrees_with_shapely(radii):
    from shapely.geometry import Polygon

    poly = _star_polygon(radii)
    shp = Polygon(poly)
    assert polygon_area(poly) == pytest.approx(shp.area, rel=1e-9)
    assert polygon_perimeter(poly) == pytest.approx(shp.length, rel=1e-9)


# ------------------------------------------------------------------ planes


def test_fit_plane_recovers_tilted_plane():
    rng = np.random.default_rng(0)
    normal = np.array([0.3, -0.2, 1.0])
    normal /= np.linalg.norm(normal)
    plane = Plane.from_point_normal([1.0, 2.0, -3.0], normal)
    pts = plane.world_from_plane(rng.uniform(-5, 5, (200, 2)))
    fit = fit_plane(pts)
    assert np.dot(fit.normal, normal) == pytest.approx(1.0, abs=1e-12)
    assert np.abs(fit.signed_distance(pts)).max() < 1e-9


def test_fit_plane_normal_points_up_and_frame_is_right_handed():
    pts = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]]
    fit = fit_plane(pts)
    np.testing.assert_allclose(fit.normal, [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(np.cross(fit.u, fit.v), fit.normal, atol=1e-15)
    assert fit_plane(pts, up=[0, 0, -1]).normal[2] == pytest.approx(-1.0)


def test_plane_round_trip_and_projection():
    plane = Plane.from_point_normal([0, 0, -7], [1.0, 1.0, 2.0])
    uv = np.array([[0.5, -1.0], [3.0, 2.0]])
    world = plane.world_from_plane(uv)
    np.testing.assert_allclose(plane.plane_from_world(world), uv, atol=1e-12)
    lifted = plane.world_from_plane(uv, offset=2.0)
    np.testing.assert_allclose(plane.signed_distance(lifted), [2.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(plane.project(lifted), world, atol=1e-12)


@pytest.mark.parametrize(
    "bad, message",
    [
        ([[0, 0, 0], [1, 1, 1]], r"points must have shape \(N, 3\) with N >= 3, got \(2, 3\)"),
        ([[0, 0, 0], [1, 1, 1], [2, 2, 2]], "must not all lie on one line"),
        ([[0, 0, 0], [1, 0, 0], [0, np.nan, 0]], "points must be finite"),
    ],
)
def test_fit_plane_rejects_bad_input(bad, message):
    with pytest.raises(ValueError, match=message):
        fit_plane(bad)


def test_plane_rejects_zero_normal():
    with pytest.raises(ValueError, match="normal must be non-zero"):
        Plane.from_point_normal([0, 0, 0], [0, 0, 0])


# ------------------------------------------------------------------ transforms


def test_rotation_about_z_by_hand():
    R = rotation_about([0, 0, 2.0], np.pi / 2)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_invert_and_apply_transform():
    T = rigid_transform(rotation_about([1, 2, 3], 0.7), [4.0, -5.0, 6.0])
    pts = np.array([[1.0, 2.0, 3.0], [-1.0, 0.0, 2.0]])
    np.testing.assert_allclose(apply_transform(invert_transform(T), apply_transform(T, pts)), pts, atol=1e-12)
    np.testing.assert_allclose(invert_transform(T) @ T, np.eye(4), atol=1e-12)


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.eye(3), r"transform must have shape \(4, 4\)"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), "rotation"),
        (np.diag([2.0, 1.0, 1.0, 1.0]), "rotation"),
        (np.full((4, 4), np.nan), "finite"),
    ],
)
def test_invert_transform_rejects_non_rigid(bad, message):
    with pytest.raises(ValueError, match=message):
        invert_transform(bad)


def test_look_at_down_is_a_map_view():
    T = look_at([2.0, 3.0, 12.0], [2.0, 3.0, 0.0])
    K = Intrinsics(500.0, 500.0, 300.0, 300.0)
    # a point to the world +x of the target appears right of centre; +y appears above centre
    px = project_points([[3.0, 3.0, 0.0], [2.0, 4.0, 0.0]], T, K)
    assert px[0, 0] > 300 and px[0, 1] == pytest.approx(300)
    assert px[1, 1] < 300 and px[1, 0] == pytest.approx(300)


def test_look_at_oblique_keeps_world_up_up():
    T = look_at([0.0, -10.0, 5.0], [0.0, 0.0, 0.0])
    y_cam = T[:3, 1]
    assert y_cam[2] < 0  # image down points world-down
    np.testing.assert_allclose(T[:3, 2], np.array([0, 10, -5]) / np.sqrt(125))


# ------------------------------------------------------------------ pinhole camera

K_PLAIN = Intrinsics(520.0, 515.0, 301.0, 298.0, width=600, height=600)
K_DIST = Intrinsics(520.0, 515.0, 301.0, 298.0, (-0.21, 0.05, 0.001, -0.0015, 0.01), width=600, height=600)
K_RATIONAL = Intrinsics(520.0, 515.0, 301.0, 298.0, (-0.2, 0.05, 0.001, -0.001, 0.0, 0.02, 0.001, 0.0))


def test_intrinsics_validation_and_round_trip():
    assert Intrinsics.from_dict(K_DIST.to_dict()) == K_DIST
    assert Intrinsics.from_matrix(K_DIST.matrix, K_DIST.distortion, width=600, height=600) == K_DIST
    assert Intrinsics(1, 1, 0, 0, (0, 0, 0, 0)).distortion == ()
    with pytest.raises(ValueError, match="fx must be > 0, got -1.0"):
        Intrinsics(-1, 1, 0, 0)
    with pytest.raises(ValueError, match="distortion must have 0, 4, 5 or 8 coefficients"):
        Intrinsics(1, 1, 0, 0, (0.1, 0.2))
    with pytest.raises(TypeError, match="fy must be a real number"):
        Intrinsics(1, "1", 0, 0)
    with pytest.raises(ValueError, match="data must hold fx, fy, cx and cy"):
        Intrinsics.from_dict({"fx": 1})


def test_projection_by_hand():
    # a point 10 mm in front of the camera, 1 mm right and 2 mm down
    px = project_points([[1.0, 2.0, 10.0]], np.eye(4), K_PLAIN)
    np.testing.assert_allclose(px, [[301.0 + 52.0, 298.0 + 103.0]])


def test_points_behind_camera_are_nan():
    px = project_points([[0, 0, -1.0], [0, 0, 0.0], [0, 0, 1.0]], np.eye(4), K_PLAIN)
    assert np.isnan(px[:2]).all() and np.isfinite(px[2]).all()


@pytest.mark.parametrize("K", [K_PLAIN, K_DIST, K_RATIONAL], ids=["plain", "distortion5", "rational8"])
def test_projection_matches_opencv(K):
    rng = np.random.default_rng(1)
    T = rigid_transform(rotation_about([0.2, 1.0, 0.1], 2.8), [1.0, -2.0, 12.0])
    cam_pts = np.column_stack([rng.uniform(-4, 4, 300), rng.uniform(-4, 4, 300), rng.uniform(5, 15, 300)])
    world = apply_transform(T, cam_pts)
    ours = project_points(world, T, K)
    cam_from_world = invert_transform(T)
    rvec, _ = cv2.Rodrigues(cam_from_world[:3, :3])
    theirs, _ = cv2.projectPoints(world, rvec, cam_from_world[:3, 3], K.matrix, K.dist_coeffs)
    np.testing.assert_allclose(ours, theirs.reshape(-1, 2), atol=1e-8)


@pytest.mark.parametrize("K", [K_DIST, K_RATIONAL], ids=["distortion5", "rational8"])
def test_undistortion_matches_opencv(K):
    rng = np.random.default_rng(2)
    px = rng.uniform(20, 580, (300, 2))
    ours = undistort_normalized((px - [K.cx, K.cy]) / [K.fx, K.fy], K.distortion)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    theirs = cv2.undistortPoints(px.reshape(-1, 1, 2), K.matrix, K.dist_coeffs, None, None, None, criteria)
    np.testing.assert_allclose(ours, theirs.reshape(-1, 2), atol=1e-7)


def test_undistortion_reports_points_it_cannot_invert():
    # k1 = -1 folds the image over at r = 1/sqrt(3): points beyond the fold have no preimage
    out = undistort_normalized([[0.1, 0.0], [5.0, 0.0]], (-1.0, 0.0, 0.0, 0.0))
    assert np.isfinite(out[0]).all() and np.isnan(out[1]).all()


pose_st = st.tuples(
    st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
    st.floats(-np.pi, np.pi),
    st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-20, 20)),
)
dist_st = st.tuples(st.floats(-0.3, 0.3), st.floats(-0.1, 0.1), st.floats(-0.005, 0.005), st.floats(-0.005, 0.005),
                    st.floats(-0.02, 0.02))


@settings(max_examples=150, deadline=None)
@given(pose=pose_st, cam_pt=st.tuples(st.floats(-0.55, 0.55), st.floats(-0.55, 0.55), st.floats(1.0, 40.0)),
       dist=dist_st, use_dist=st.booleans())
def test_ray_through_projected_pixel_passes_through_point(pose, cam_pt, dist, use_dist):
    axis, angle, t = pose
    assume(np.linalg.norm(axis) > 1e-3)
    T = rigid_transform(rotation_about(axis, angle), t)
    K = Intrinsics(520.0, 515.0, 301.0, 298.0, dist if use_dist else ())
    x, y, z = cam_pt
    world = apply_transform(T, [[x * z, y * z, z]])
    px = project_points(world, T, K)
    rays = pixel_rays(px, T, K)
    hit = rays.point_at(np.array([z]))
    np.testing.assert_allclose(hit, world, atol=1e-6 * max(1.0, z))
    # and the distance from the point to the ray line is ~0
    d = rays.unit_directions[0]
    v = world[0] - rays.origins[0]
    assert np.linalg.norm(v - np.dot(v, d) * d) < 1e-6 * max(1.0, z)


@settings(max_examples=200, deadline=None)
@given(xy=st.tuples(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6)), dist=dist_st)
def test_distort_undistort_round_trip(xy, dist):
    p = np.array([xy])
    back = undistort_normalized(distort_normalized(p, dist), dist)
    np.testing.assert_allclose(back, p, atol=1e-9)


def test_camera_functions_reject_bad_input():
    with pytest.raises(TypeError, match="intrinsics must be an Intrinsics"):
        project_points([[0, 0, 1]], np.eye(4), K_PLAIN.matrix)
    with pytest.raises(ValueError, match=r"points must have shape \(N, 3\)"):
        project_points([[0, 0]], np.eye(4), K_PLAIN)
    with pytest.raises(ValueError, match=r"world_from_camera must have shape \(4, 4\)"):
        pixel_rays([[0, 0]], np.eye(3), K_PLAIN)
    with pytest.raises(ValueError, match="pixels must be finite"):
        pixel_rays([[np.nan, 0]], np.eye(4), K_PLAIN)


def test_look_at_views_near_vertical_share_one_orientation():
    """A scan's SFE views, straight down or tilted, all show world +y upwards in the image."""
    K = Intrinsics(500.0, 500.0, 300.0, 300.0)
    for eye in ([0.0, 0.0, 12.0], [2.0, 1.0, 12.0], [-6.0, 4.0, 10.0]):
        T = look_at(eye, [0.0, 0.0, 0.0])
        a, b = project_points([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]], T, K)
        assert b[1] < a[1]  # +y is up (smaller row)
