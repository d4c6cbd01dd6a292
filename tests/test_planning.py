"""Tests of the coverage planner (thesis chapter 3).

Coverage is checked independently of the planner's own bookkeeping: shapely buffers of the
segments at shapely's default resolution, intersected with the outline.
"""

import math

import cv2
import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point, Polygon

from toolkit import shapes
from toolkit.geometry import Plane, polygon_area
from toolkit.planning import (
    Plan,
    PlanMetrics,
    TimeModel,
    centroid_coverage,
    contour_parallel,
    mixed,
    plan_residue,
    small_area,
    zigzag,
)
from toolkit.planning.coverage import cells_enclosing_circle, edge_offset
from toolkit.planning.offset import offset
from toolkit.planning.outline import outline_region
from toolkit.planning.projection import interpolate_on_surface, reproject
from toolkit.planning.zigzag import chain_intersections, min_width_angle, monotone_chains

R_TOOL = math.sqrt(7.07 / math.pi)  # 1.5 mm: the Ø3 mm suction disc
PATTERNS = [zigzag, contour_parallel, mixed, small_area]


def swept(segments, r):
    """Independent oracle: union of shapely buffers (default resolution) of the segments."""
    geoms = [Point(s[0]).buffer(r) if len(s) == 1 else LineString(s).buffer(r) for s in segments]
    return shapely.union_all(geoms)


def coverage(segments, polygon, r):
    target = Polygon(polygon)
    if not target.is_valid:
        target = shapely.make_valid(target)
    return swept(segments, r).intersection(target).area / target.area


def assert_segments(segments):
    assert isinstance(segments, list) and segments
    for s in segments:
        assert isinstance(s, np.ndarray) and s.ndim == 2 and s.shape[1] == 2 and len(s) >= 1
        assert np.all(np.isfinite(s))


# ------------------------------------------------------------------ zigzag (Algorithm 3)


def test_monotone_chains_of_a_square():
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])
    chains = monotone_chains(square)
    assert len(chains) == 2
    for ys, _ in chains:
        assert np.all(np.diff(ys) >= 0)


def test_intersections_by_hand():
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])
    rows = chain_intersections(monotone_chains(square), np.array([0.25, 0.5]))
    np.testing.assert_allclose(rows[0], [0.0, 2.0])
    np.testing.assert_allclose(rows[1], [0.0, 2.0])


def test_zigzag_rectangle_by_hand():
    segs = zigzag([[0, 0], [6, 0], [6, 4], [0, 4]], 1.5, complete=False)
    assert len(segs) == 1  # one boustrophedon path, no retraction
    path = segs[0]
    # lines along the long side (minimum width 4 along y), ends half a radius inside
    np.testing.assert_allclose(path[:, 0].min(), 0.75)
    np.testing.assert_allclose(path[:, 0].max(), 5.25)
    ys = np.unique(path[:, 1].round(9))
    np.testing.assert_allclose(ys, [1.5, 2.5])  # within one tool radius of both far boundaries
    assert coverage(zigzag([[0, 0], [6, 0], [6, 4], [0, 4]], 1.5), [[0, 0], [6, 0], [6, 4], [0, 4]], 1.5) == 1.0


def test_zigzag_thesis_mode_runs_to_the_outline():
    segs = zigzag([[0, 0], [6, 0], [6, 4], [0, 4]], 1.5, boundary_offset=0.0, complete=False)
    np.testing.assert_allclose([segs[0][:, 0].min(), segs[0][:, 0].max()], [0.0, 6.0])


@pytest.mark.parametrize("angle", [0.0, 0.5, 1.2, 2.6])
def test_zigzag_sweeps_along_the_minimum_width(angle):
    rect = np.array([[-5.0, -1.5], [5.0, -1.5], [5.0, 1.5], [-5.0, 1.5]])
    c, s = np.cos(angle), np.sin(angle)
    poly = rect @ np.array([[c, s], [-s, c]])
    assert abs(np.sin(min_width_angle(Polygon(poly)) - angle)) < 1e-9
    path = zigzag(poly, 1.5, complete=False)[0]
    d = np.diff(path, axis=0)
    long_moves = d[np.linalg.norm(d, axis=1) > 5]
    directions = np.arctan2(long_moves[:, 1], long_moves[:, 0])
    # along the long side (to Clipper's 10 nm integer grid of the inset region)
    assert np.allclose(np.abs(np.sin(directions - angle)), 0.0, atol=1e-5)


def test_zigzag_sorts_u_shape_into_two_subpaths():
    u = shapes.u_shape(8.0, 7.0, 2.5)  # arms point up: upper rows have two intervals
    segs = zigzag(u, 1.0, angle=0.0, complete=False)
    assert len(segs) == 2  # steps 1-5: one path through the base and one arm, one for the other arm
    for seg in segs:  # tool-down moves never leave the U
        assert Polygon(u).buffer(0.03).covers(LineString(seg))


def test_zigzag_scanline_through_vertices_is_valid():
    # an L whose inner step lies exactly on a scanline, and a diamond with vertices on lines
    ell = [[0, 0], [6, 0], [6, 2.5], [3, 2.5], [3, 5], [0, 5]]
    diamond = [[0, -3], [3, 0], [0, 3], [-3, 0]]
    for poly in (ell, diamond):
        segs = zigzag(poly, 1.0, stepover=1.0, boundary_offset=0.0, angle=0.0)
        assert_segments(segs)
        assert coverage(segs, poly, 1.0) >= 0.995


def test_bare_zigzag_under_covers_and_complete_does_not():
    """The thesis' zigzag leaves residue untreated at tendrils (Fig. 3.4); ours does not."""
    poly = shapes.tendril_blob(2.5, n_tendrils=3, tendril_width_mm=1.0, seed=3)
    bare = zigzag(poly, R_TOOL, boundary_offset=0.0, complete=False)
    assert coverage(bare, poly, R_TOOL) < 0.99
    assert coverage(zigzag(poly, R_TOOL), poly, R_TOOL) >= 0.995


# ------------------------------------------------------------------ contour-parallel (Algorithm 4)


def test_contour_parallel_rings_on_a_disc():
    disc = shapes.dot(12.0, n=720)  # radius 6
    segs = contour_parallel(disc, 1.0, complete=False)
    assert len(segs) == 1  # nested rings linked into one tool-down segment
    radii = np.hypot(segs[0][:, 0], segs[0][:, 1])
    first = 6.0 - edge_offset(1.0)
    for k in range(5):  # rings at first, first + 1, ..., while inside
        expect = first - k
        if expect > 0.05:
            assert np.any(np.abs(radii - expect) < 0.01), expect
    assert radii.max() == pytest.approx(first, abs=0.01)  # the disc reaches the outline, no further


def test_contour_parallel_follows_the_outline_exactly():
    """Little healthy tissue: the first ring keeps the disc on the outline (Fig. 3.4)."""
    disc = shapes.dot(8.0)
    segs = contour_parallel(disc, R_TOOL)
    over = swept(segs, R_TOOL).difference(Polygon(disc)).area
    assert over < 0.2 * Polygon(disc).length  # a thin safety band, under 0.2 mm wide
    assert coverage(segs, disc, R_TOOL) >= 0.995


def test_offset_uses_integer_clipper_and_round_joins():
    square = Polygon([[0, 0], [4, 0], [4, 4], [0, 4]])
    grown = offset(square, 1.0)[0]
    assert grown.area == pytest.approx(16 + 4 * 4 + math.pi, rel=1e-3)  # rounded corners
    assert len(grown.exterior.coords) < 200  # explicit arc tolerance: no vertex explosion
    assert offset(square, -2.0) == []  # deflated away


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1), st.integers(1, 40), st.floats(0.02, 0.9))
def test_rest_spot_circle_is_the_smallest_enclosing_circle(seed, size, fill):
    """The compiled hull-and-Welzl circle of the rest spots holds every cell and is no larger
    than OpenCV's minimum enclosing circle of the same points."""
    import cv2

    rng = np.random.default_rng(seed)
    mask = rng.random((size, rng.integers(1, 40))) < fill
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        rows, cols = np.array([0]), np.array([0])
    order = rng.permutation(len(rows))  # any order in
    centre, radius = cells_enclosing_circle(rows[order], cols[order], px=0.03, origin=(1.0, -2.0))
    xy = np.column_stack([1.0 + (cols + 0.5) * 0.03, -2.0 + (rows + 0.5) * 0.03])
    assert np.hypot(*(xy - centre).T).max() <= radius + 1e-9
    (cx, cy), _ = cv2.minEnclosingCircle(xy.astype(np.float32))
    assert radius <= np.hypot(xy[:, 0] - cx, xy[:, 1] - cy).max() + 1e-6


@given(st.integers(0, 2**32 - 1), st.floats(0.05, 0.7))
@settings(max_examples=60, deadline=None)
def test_missed_cells_are_labelled_as_opencv_labels_them(seed, fill):
    from toolkit.planning.coverage import _label_cells

    rng = np.random.default_rng(seed)
    h, w = (int(v) for v in rng.integers(1, 50, 2))
    img = (rng.random((h, w)) < fill).astype(np.uint8)
    img[0, 0] = 1
    n, labels, stats, _ = cv2.connectedComponentsWithStats(img, connectivity=8)
    cells = cv2.findNonZero(img).reshape(-1, 2)
    rows, cols = cells[:, 1].astype(np.int64), cells[:, 0].astype(np.int64)
    lab, area, width, height = _label_cells(rows, cols, h, w)
    theirs = labels[rows, cols]
    pairs = dict(zip(lab.tolist(), theirs.tolist()))
    assert len(pairs) == len(set(pairs.values())) == n - 1 == len(area)  # the same regions
    for ours, cv in pairs.items():
        assert (area[ours], width[ours], height[ours]) == tuple(stats[cv, [cv2.CC_STAT_AREA, 2, 3]])
    assert lab[0] == 0 and np.all(np.diff(np.maximum.accumulate(lab)) <= 1)  # numbered in raster order


def test_batched_link_checks_agree_with_single_ones():
    from toolkit.planning.segments import link_checker, links_inside

    u = Polygon(shapes.u_shape(8.0, 6.0, 2.0))
    rng = np.random.default_rng(3)
    a, b = rng.uniform(-1, 9, (300, 2)), rng.uniform(-1, 9, (300, 2))
    b[:20] = a[:20]  # zero-length moves: the point itself
    single = link_checker(u, 0.05)
    expected = np.array([single(p, q) for p, q in zip(a, b)])
    assert 0 < expected.sum() < len(expected)
    np.testing.assert_array_equal(links_inside(u, 0.05, a, b), expected)


def test_surface_samples_coverage_is_the_exact_3d_distance_to_the_path():
    from toolkit.planning.surface_coverage import SurfaceSamples

    plane = Plane.from_point_normal([1.0, -2.0, -5.0], [0.3, -0.2, 1.0])

    def lift(uv):  # a curved wall over a tilted plane: planar and 3D distances differ
        uv = np.asarray(uv, float).reshape(-1, 2)
        return plane.world_from_plane(uv) + (0.15 * uv[:, 0] ** 2 - 0.1 * uv[:, 0] * uv[:, 1])[:, None] * plane.normal

    region = Polygon(shapes.u_shape(8.0, 6.0, 2.0)).buffer(0)
    near, everywhere = SurfaceSamples(region, lift, plane), SurfaceSamples(region, lift)
    rng = np.random.default_rng(5)
    segments = [lift(rng.uniform(-1, 9, (k, 2))) for k in (1, 2, 5, 1)]
    cov, missed = near.coverage(segments, 1.5)
    # by hand: every sample's distance to every edge, in 3D
    p = near.points
    best = np.full(len(p), np.inf)
    for g in segments:
        for a, b in zip(g[:-1] if len(g) > 1 else g, g[1:] if len(g) > 1 else g):
            e = b - a
            t = np.clip(((p - a) @ e) / max(e @ e, 1e-300), 0, 1) if e @ e > 0 else np.zeros(len(p))
            best = np.minimum(best, np.linalg.norm(p - (a + t[:, None] * e), axis=1))
    expected = best > 1.5
    assert 0.05 < expected.mean() < 0.95  # a test with both outcomes
    np.testing.assert_array_equal(missed, expected)
    assert cov == pytest.approx(1 - expected.mean())
    np.testing.assert_array_equal(everywhere.coverage(segments, 1.5)[1], expected)
    assert near.coverage([], 1.5)[0] == 0.0


def test_contour_parallel_links_split_offsets():
    # a dumbbell: two discs joined by a neck thinner than the tool; the offset splits in two
    dumbbell = shapely.union_all([Point(-4, 0).buffer(3.0), Point(4, 0).buffer(3.0),
                                  Polygon([[-4, -0.6], [4, -0.6], [4, 0.6], [-4, 0.6]])])
    poly = np.asarray(dumbbell.exterior.coords)[:-1]
    segs = contour_parallel(poly, 1.0, complete=False)
    for seg in segs:
        assert dumbbell.buffer(0.03).covers(LineString(seg) if len(seg) > 1 else Point(seg[0]))
    assert coverage(contour_parallel(poly, 1.0), poly, 1.0) >= 0.995


# ------------------------------------------------------------------ mixed (Algorithm 5)


def test_mixed_on_a_star_rings_then_fills():
    star = shapes.star(6, 7.0, 4.0)
    segs = mixed(star, 1.0, complete=False)
    assert_segments(segs)
    cp = contour_parallel(star, 1.0, complete=False)
    length = lambda ss: sum(np.linalg.norm(np.diff(s, axis=0), axis=1).sum() for s in ss)  # noqa: E731
    assert length(segs) != pytest.approx(length(cp))  # not all rings: the inside is zigzag
    assert coverage(mixed(star, 1.0), star, 1.0) >= 0.995


def test_mixed_fallback_for_long_shapes():
    """A long ellipse gets no rounder as it is offset; mixed stops ringing and fills."""
    ellipse = shapes.ellipse(10.0, 3.0)
    segs = mixed(ellipse, 1.0, min_circularity=0.99, complete=False)
    cp = contour_parallel(ellipse, 1.0, complete=False)
    n_vertices = lambda ss: sum(len(s) for s in ss)  # noqa: E731
    assert n_vertices(segs) < n_vertices(cp)
    assert coverage(mixed(ellipse, 1.0, min_circularity=0.99), ellipse, 1.0) >= 0.995


def test_mixed_on_a_round_dot_is_one_ring_and_a_fill():
    segs = mixed(shapes.dot(10.0), 1.0, complete=False)
    assert len(segs) == 1  # ring linked to the zigzag inside
    assert coverage(mixed(shapes.dot(10.0), 1.0), shapes.dot(10.0), 1.0) >= 0.995


# ------------------------------------------------------------------ small area (Algorithm 2)


def test_small_area_centroid_spot():
    spot = shapes.dot(2.5)  # 4.9 mm^2 <= 7.07
    assert centroid_coverage(spot, R_TOOL) == pytest.approx(1.0)
    segs = small_area(spot, R_TOOL)
    assert len(segs) == 1 and segs[0].shape == (1, 2)
    np.testing.assert_allclose(segs[0][0], [0.0, 0.0], atol=1e-9)


def test_small_area_spots_along_the_outline():
    crescent = Point(0, 0).buffer(1.6).difference(Point(0.9, 0).buffer(1.4))  # small, centroid-poor
    poly = np.asarray(crescent.exterior.coords)[:-1]
    assert polygon_area(poly) <= 7.07
    assert centroid_coverage(poly, 1.0) < 0.95
    segs = small_area(poly, 1.0)
    assert len(segs) >= 2
    assert coverage(segs, poly, 1.0) >= 0.995


# ------------------------------------------------------------------ complete coverage, every pattern


HARD_SHAPES = {
    "tendrils narrower than the tool": shapes.tendril_blob(2.5, n_tendrils=4, tendril_width_mm=0.8, seed=5),
    "sharp convex corners": shapes.star(5, 5.0, 1.2),
    "U with centroid outside": shapes.u_shape(8.0, 7.0, 2.0),
    "larger than 20 mm": shapes.blob(11.0, irregularity=0.3, seed=2),
    "serrated": shapes.serrated_blob(4.0, teeth=18, depth=0.3, seed=4),
    "thin sliver": shapes.ellipse(6.0, 0.4),
}


@pytest.mark.parametrize("name", list(HARD_SHAPES))
@pytest.mark.parametrize("pattern", PATTERNS, ids=lambda f: f.__name__)
def test_every_pattern_covers_hard_shapes(pattern, name):
    poly = HARD_SHAPES[name]
    segs = pattern(poly, R_TOOL)
    assert_segments(segs)
    assert coverage(segs, poly, R_TOOL) >= 0.995


@pytest.mark.parametrize("pattern", PATTERNS, ids=lambda f: f.__name__)
def test_orientation_does_not_matter(pattern):
    poly = shapes.serrated_blob(3.5, seed=2)
    a = coverage(pattern(poly, R_TOOL), poly, R_TOOL)
    b = coverage(pattern(poly[::-1], R_TOOL), poly, R_TOOL)
    assert a >= 0.995 and b >= 0.995


def test_self_intersecting_outline_is_repaired_and_covered():
    bowtie = np.array([[0, 0], [6, 4], [6, 0], [0, 4]], float)  # two triangles meeting at (3, 2)
    for pattern in PATTERNS:
        segs = pattern(bowtie, 1.0)
        lobes = shapely.make_valid(Polygon(bowtie))
        assert swept(segs, 1.0).intersection(lobes).area / lobes.area >= 0.995


# ------------------------------------------------------------------ bad input


@pytest.mark.parametrize("pattern", PATTERNS, ids=lambda f: f.__name__)
@pytest.mark.parametrize(
    "polygon, radius, error, message",
    [
        ([[0, 0], [1, 1]], 1.0, ValueError, r"polygon must have shape \(N, 2\) with N >= 3, got \(2, 2\)"),
        ([[0, 0], [1, 0], [1, 0], [0, 0]], 1.0, ValueError, "at least 3 distinct points"),
        ([[0, 0], [1, np.nan], [0, 1]], 1.0, ValueError, "polygon must be finite"),
        ([[0, 0], [1, np.inf], [0, 1]], 1.0, ValueError, "polygon must be finite"),
        ([[0, 0], [1, 1], [2, 2]], 1.0, ValueError, "non-zero area"),
        ([[0, 0], [1, 0], [0, 1]], 0.0, ValueError, "tool_radius must be > 0, got 0.0"),
        ([[0, 0], [1, 0], [0, 1]], -1.0, ValueError, "tool_radius must be > 0"),
        ([[0, 0], [1, 0], [0, 1]], "1", TypeError, "tool_radius must be a real number"),
        ("square", 1.0, TypeError, "polygon must be array-like"),
    ],
)
def test_patterns_reject_bad_input(pattern, polygon, radius, error, message):
    with pytest.raises(error, match=message):
        pattern(polygon, radius)


def test_stepover_and_options_are_checked():
    square = [[0, 0], [4, 0], [4, 4], [0, 4]]
    with pytest.raises(ValueError, match=r"stepover must be <= 2 \* tool_radius"):
        zigzag(square, 1.0, stepover=2.5)
    with pytest.raises(ValueError, match="boundary_offset must be >= 0"):
        zigzag(square, 1.0, boundary_offset=-1.0)
    with pytest.raises(ValueError, match=r"min_circularity must be in \(0, 1\]"):
        mixed(square, 1.0, min_circularity=1.5)
    with pytest.raises(TypeError):
        zigzag(square, 1.0, 0.5)  # options are keyword-only


# ------------------------------------------------------------------ plan_residue


def cap_height(x, y, R=20.0, depth=7.0):
    with np.errstate(invalid="ignore"):  # NaN beyond the sphere
        return (R - depth) - np.sqrt(R**2 - x**2 - y**2)


def residue_on_cap(poly, centre=(3.0, -2.0), spacing=0.2, margin=4.0, noise=0.0, seed=0):
    """Contour and surface points of a 2D outline draped (top-down) on a spherical cap."""
    rng = np.random.default_rng(seed)
    xy = np.asarray(poly) + centre
    contour = np.column_stack([xy, cap_height(xy[:, 0], xy[:, 1])])
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], spacing), np.arange(lo[1], hi[1], spacing))
    surface = np.column_stack([gx.ravel(), gy.ravel(), cap_height(gx, gy).ravel()])
    surface = surface[np.isfinite(surface[:, 2])]  # the sphere ends 20 mm from the axis
    if noise:
        contour = contour + rng.normal(0, noise, contour.shape)
        surface = surface + rng.normal(0, noise, surface.shape)
    return contour, surface


def check_plan_geometry(plan, spacing=1.0, tol=0.05):
    for seg in plan.segments:
        assert seg.ndim == 2 and seg.shape[1] == 3
        z = cap_height(seg[:, 0], seg[:, 1])
        assert np.abs(seg[:, 2] - z).max() <= tol
        if len(seg) > 1:
            assert np.linalg.norm(np.diff(seg, axis=0), axis=1).max() <= spacing + 1e-9


def test_plan_residue_big_area_gives_three_ranked_plans():
    contour, surface = residue_on_cap(shapes.tendril_blob(3.0, n_tendrils=3, seed=11))
    plans = plan_residue(contour, surface)
    # a big, irregular residue gets all three big-area patterns, each once
    assert sorted(p.pattern for p in plans) == ["contour_parallel", "mixed", "zigzag"]
    # healthy tissue first: the first plan sweeps at most 1.1x the least of the complete plans
    healthy = [p.metrics.over_cover_mm2 for p in plans]
    assert healthy[0] <= 1.10 * min(healthy) + 1e-9
    # a weight ranks by the weighted sum instead
    weighted = plan_residue(contour, surface, healthy_weight_s_per_mm2=2.0)
    costs = [p.metrics.est_time_s + 2.0 * p.metrics.over_cover_mm2 for p in weighted]
    assert costs == sorted(costs)
    for plan in plans:
        assert isinstance(plan, Plan) and isinstance(plan.metrics, PlanMetrics)
        m = plan.metrics
        assert m.coverage >= 0.995
        assert m.n_retractions == len(plan.segments) - 1
        assert m.n_via == sum(len(s) for s in plan.segments)
        length = sum(np.linalg.norm(np.diff(s, axis=0), axis=1).sum() for s in plan.segments)
        assert m.length_mm == pytest.approx(length)
        check_plan_geometry(plan)
        # independent coverage on the guidance plane
        assert coverage(plan.segments_2d, plan.outline, plan.tool_radius) >= 0.995


def test_plan_residue_small_area_gives_one_spot_plan():
    contour, surface = residue_on_cap(shapes.spot(2.0))
    plans = plan_residue(contour, surface)
    assert [p.pattern for p in plans] == ["small_area"]
    assert len(plans[0].segments) == 1 and len(plans[0].segments[0]) == 1
    check_plan_geometry(plans[0])


@pytest.mark.parametrize("shape", [shapes.spot(2.8), shapes.tendril_blob(3.0, n_tendrils=3, seed=11)])
def test_plan_residue_margin_covers_the_residue_grown_by_it(shape):
    contour, surface = residue_on_cap(shape)
    bare = plan_residue(contour, surface)
    grown = plan_residue(contour, surface, margin_mm=0.8)
    # the patterns go by the residue's area (identical plans merge, so some may be one)
    assert grown and {p.pattern for p in grown} <= {p.pattern for p in bare}
    by_pattern = {p.pattern: p for p in bare}
    for b in grown:
        a = by_pattern[b.pattern]
        np.testing.assert_allclose(b.outline, a.outline)  # the outline reported is the residue's
        # independent: the tool's discs cover the outline grown by 0.8 mm; without it they do not
        ring = Polygon(a.outline).buffer(0.8)
        assert coverage(b.segments_2d, ring.exterior.coords, b.tool_radius) >= 0.995
        assert coverage(a.segments_2d, ring.exterior.coords, a.tool_radius) < 0.995
        assert b.metrics.coverage >= a.metrics.coverage >= 0.995


def test_plan_residue_max_plans_and_patterns():
    contour, surface = residue_on_cap(shapes.ellipse(4.0, 2.5))
    assert len(plan_residue(contour, surface, max_plans=1)) == 1
    only = plan_residue(contour, surface, patterns=["contour_parallel"])
    assert [p.pattern for p in only] == ["contour_parallel"]


def test_guidance_plane_is_perpendicular_to_the_mean_normal():
    contour, surface = residue_on_cap(shapes.dot(5.0), centre=(8.0, 0.0))
    plan = plan_residue(contour, surface, max_plans=1)[0]
    x, y = 8.0, 0.0  # the cap's normal at the residue centre
    n = np.array([-x, -y, np.sqrt(20.0**2 - x**2 - y**2)])
    n /= np.linalg.norm(n)
    assert np.degrees(np.arccos(np.dot(plan.plane.normal, n))) < 2.0
    # the dot keeps its size on the guidance plane (the XY shadow would be foreshortened)
    assert Polygon(plan.outline).area == pytest.approx(np.pi * 2.5**2 / n[2], rel=0.03)


def test_unordered_noisy_contour_plans_like_the_ordered_one():
    poly = shapes.serrated_blob(3.0, seed=6)
    contour, surface = residue_on_cap(poly, noise=0.03, seed=1)
    shuffled = contour[np.random.default_rng(0).permutation(len(contour))]
    a = plan_residue(contour, surface, max_plans=1)[0]
    b = plan_residue(shuffled, surface, max_plans=1)[0]
    # without the order the outline is read conservatively: it contains the ordered one, and is
    # wider by about half the largest gap between neighbouring points (0.17 mm here)
    assert Polygon(b.outline).buffer(1e-6).contains(Polygon(a.outline))
    assert Polygon(a.outline).area < Polygon(b.outline).area < 1.2 * Polygon(a.outline).area
    assert b.metrics.coverage >= 0.995


def test_smoothing_does_not_erode_tumor():
    poly = shapes.dot(6.0)
    contour, surface = residue_on_cap(poly, noise=0.08, seed=2)
    plan = plan_residue(contour, surface, max_plans=1)[0]
    pts = plan.plane.plane_from_world(contour)
    outline = Polygon(plan.outline).buffer(0.011)  # the 0.01 mm simplification
    assert shapely.contains_xy(outline, pts[:, 0], pts[:, 1]).all()


def test_outline_region_closing_is_extensive():
    rng = np.random.default_rng(3)
    pts = shapes.star(5, 4.0, 2.0) + rng.normal(0, 0.05, (len(shapes.star(5, 4.0, 2.0)), 2))
    region = outline_region(pts, 0.5)
    # closing never cuts a point off, to within the 5 um simplification of the smoothed outline
    assert shapely.contains_xy(region.buffer(0.01), pts[:, 0], pts[:, 1]).all()
    assert region.geom_type == "Polygon" and region.area > 0.9 * Polygon(shapes.star(5, 4.0, 2.0)).area


def test_reproject_weighted_average_and_nearest_fallback():
    plane = Plane.from_point_normal([0, 0, 0], [0, 0, 1])
    from scipy.spatial import cKDTree

    surf2d = np.array([[0.0, 0.0], [0.25, 0.0], [5.0, 5.0]])
    depth = np.array([1.0, 3.0, -2.0])
    tree = cKDTree(surf2d)
    out = reproject(np.array([[0.125, 0.0], [4.0, 4.0]]), tree, depth, plane, radius=0.5)
    # equidistant from the first two points: equal weights -> mean depth 2
    np.testing.assert_allclose(out[0], [0.125, 0.0, 2.0])
    # nothing within 0.5 mm: the nearest point's depth
    np.testing.assert_allclose(out[1], [4.0, 4.0, -2.0])


def test_interpolation_keeps_via_points_close():
    seg = np.array([[0.0, 0.0], [5.0, 0.0]])
    uv, pts = interpolate_on_surface(seg, lambda q: np.column_stack([q, 0.5 * q[:, 0]]), 1.0)
    assert np.linalg.norm(np.diff(pts, axis=0), axis=1).max() <= 1.0
    np.testing.assert_allclose(uv[[0, -1]], seg)


def test_plane_figures_agree_with_the_exact_swept_area():
    from toolkit.planning.coverage import plane_figures

    region = Point(5, 5).buffer(3, quad_segs=64)
    rng = np.random.default_rng(1)
    for _ in range(20):
        segs = [rng.uniform(2, 8, (int(rng.integers(1, 6)), 2)) for _ in range(3)]
        swept = shapely.union_all([LineString(g).buffer(1.5, quad_segs=64) if len(g) > 1
                                   else Point(g[0]).buffer(1.5, quad_segs=64) for g in segs])
        share, healthy = plane_figures(segs, region, 1.5)
        assert share == pytest.approx(swept.intersection(region).area / region.area, abs=0.006)
        # the filled region keeps the pixels its outline touches: a little less counts as outside
        assert healthy == pytest.approx(swept.difference(region).area, abs=0.5)
    assert plane_figures([np.array([[5.0, 5.0]])], region, 1.5)[0] == pytest.approx(1.5**2 / 9, abs=0.006)


def test_batched_lift_interpolates_each_segment_as_alone():
    from toolkit.planning.plan import _lift

    rng = np.random.default_rng(0)

    def project(uv):
        return np.column_stack([uv, 2 * np.sin(uv[:, 0]) + 0.3 * uv[:, 1] ** 2])

    for _ in range(50):
        segs = [rng.uniform(-5, 5, (int(rng.integers(1, 6)), 2)) for _ in range(int(rng.integers(1, 6)))]
        batched = _lift(segs, project, 1.0)
        alone = [interpolate_on_surface(g, project, 1.0)[1] for g in segs]
        assert len(batched) == len(alone)
        for x, y in zip(batched, alone):
            np.testing.assert_array_equal(x, y)


def test_batched_simplification_is_each_segment_simplified_alone():
    from toolkit.planning.plan import _simplify_all

    rng = np.random.default_rng(0)
    segs = [np.cumsum(rng.normal(0, 0.02, (n, 2)), axis=0) for n in (1, 2, 3, 25, 40)]
    segs[4][-1] = segs[4][0]  # a closed ring stays closed
    out = _simplify_all(segs, 0.01)
    for g, simple in zip(segs, out):
        alone = np.asarray(LineString(g).simplify(0.01, preserve_topology=False).coords) if len(g) >= 3 else g
        np.testing.assert_array_equal(simple, alone)
    assert len(out[3]) < 25 and np.array_equal(out[4][0], out[4][-1])


def test_time_model_by_hand():
    tm = TimeModel(speed_mm_s=0.5, via_dwell_s=1.0, retraction_s=4.0, spot_dwell_s=2.0, approach_s=3.0)
    assert tm.estimate(length_mm=10.0, n_via=5, n_retractions=2, n_spots=1) == 3 + 20 + 5 + 8 + 2


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"contour": [[0, 0, 0], [1, 1, 1]]}, ValueError, r"contour must have shape \(N, 3\) with N >= 3"),
        ({"contour": [[0, 0, 0], [1, 0, np.nan], [0, 1, 0]]}, ValueError, "contour must be finite"),
        ({"contour": [[0, 0, 0], [0, 0, 0], [0, 0, 0]]}, ValueError, "at least 3 distinct points"),
        ({"surface": np.zeros((0, 3))}, ValueError, r"surface must have shape \(N, 3\) with N >= 1"),
        ({"tool_area": 0.0}, ValueError, "tool_area must be > 0, got 0.0"),
        ({"tool_area": -7.07}, ValueError, "tool_area must be > 0"),
        ({"max_plans": 0}, ValueError, "max_plans must be an int >= 1"),
        ({"patterns": ["spiral"]}, ValueError, "patterns must be drawn from"),
        ({"time_model": "fast"}, TypeError, "time_model must be a TimeModel"),
        ({"margin_mm": -0.1}, ValueError, "margin_mm must be >= 0, got -0.1"),
    ],
)
def test_plan_residue_rejects_bad_input(kwargs, error, message):
    contour, surface = residue_on_cap(shapes.dot(5.0))
    args = {"contour": contour, "surface": surface, **kwargs}
    with pytest.raises(error, match=message):
        plan_residue(args.pop("contour"), args.pop("surface"), **args)


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"spacing_mm": 1.0}, TypeError, r"plan_residue got unknown option\(s\) \['spacing_mm'\]"),
        ({"options": {"max_plans": 2}}, TypeError, "options must be a PlannerOptions, got dict"),
        ({"stepover": 5.0}, ValueError, "stepover must be <= 2 \\* tool_radius"),
        ({"ordered": "yes"}, TypeError, "ordered must be True, False or None, got str"),
        ({"patterns": "zigzag"}, TypeError, "patterns must be a sequence of pattern names"),
        ({"min_circularity": 0.0}, ValueError, r"min_circularity must be in \(0, 1\]"),
    ],
)
def test_planner_options_are_checked_by_name(kwargs, error, message):
    contour, surface = residue_on_cap(shapes.dot(5.0))
    with pytest.raises(error, match=message):
        plan_residue(contour, surface, **kwargs)


def test_planner_options_object_plans_as_its_keywords():
    from toolkit.planning import PlannerOptions
    from toolkit.robot.approval import plan_digest

    contour, surface = residue_on_cap(shapes.ellipse(9.0, 5.0))
    by_keyword = plan_residue(contour, surface, max_plans=2, margin_mm=0.2, tool_area=5.0)
    options = PlannerOptions(max_plans=2, margin_mm=0.2, tool_area=5.0)
    by_object = plan_residue(contour, surface, options=options)
    assert [plan_digest(p) for p in by_object] == [plan_digest(p) for p in by_keyword]
    assert len(by_object) == 2 and by_object[0].tool_radius == pytest.approx(np.sqrt(5.0 / np.pi))
    # a keyword overrides the options' field, checked again: the default radius comes back
    default = plan_residue(contour, surface, options=options, tool_area=None, max_plans=1)
    assert len(default) == 1 and default[0].tool_radius == pytest.approx(np.sqrt(7.07 / np.pi))


def test_plan_residue_rejects_collinear_contour():
    line = np.column_stack([np.linspace(0, 5, 20), np.zeros(20), np.zeros(20)])
    with pytest.raises(ValueError, match="contour"):
        plan_residue(line, line)


def test_plans_on_the_default_phantom():
    from toolkit.phantom import load_phantom

    phantom = load_phantom()
    surface = phantom.sample_surface(30000, seed=0)
    for res in phantom.residues:
        plans = plan_residue(res.contour, np.vstack([res.interior, surface]))
        # identical plans are merged: on the small tendril blob, mixed rings once and is contour-parallel
        assert 2 <= len(plans) <= 3 and len({p.pattern for p in plans}) == len(plans)
        for plan in plans:
            assert plan.metrics.coverage >= 0.995
            for seg in plan.segments:
                assert np.abs(seg[:, 2] - phantom.height(seg[:, 0], seg[:, 1])).max() <= 0.05


# ------------------------------------------------------------------ properties (hypothesis)


@st.composite
def star_polygons(draw):
    n = draw(st.integers(5, 40))
    radii = np.array(draw(st.lists(st.floats(1.0, 7.0), min_size=n, max_size=n)))
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([radii * np.cos(t), radii * np.sin(t)])


@st.composite
def tendril_polygons(draw):
    return shapes.tendril_blob(draw(st.floats(1.5, 3.5)), n_tendrils=draw(st.integers(1, 5)),
                               tendril_length_mm=draw(st.floats(1.0, 6.0)), tendril_width_mm=draw(st.floats(0.4, 2.0)),
                               seed=draw(st.integers(0, 10_000)))


@st.composite
def u_polygons(draw):
    w = draw(st.floats(4.0, 14.0))
    h = draw(st.floats(3.0, 12.0))
    t = draw(st.floats(0.5, min(w / 2, h) * 0.9))
    poly = shapes.u_shape(w, h, t)
    a = draw(st.floats(0, 2 * np.pi))
    c, s = np.cos(a), np.sin(a)
    return poly @ np.array([[c, s], [-s, c]])


any_polygon = st.one_of(star_polygons(), tendril_polygons(), u_polygons())


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(poly=any_polygon, pattern=st.sampled_from(PATTERNS), radius=st.sampled_from([1.0, R_TOOL]))
def test_property_every_pattern_covers_random_shapes(poly, pattern, radius):
    segs = pattern(poly, radius)
    assert_segments(segs)
    assert coverage(segs, poly, radius) >= 0.995


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(poly=any_polygon, shuffle=st.booleans())
def test_property_plan_residue_on_random_residues(poly, shuffle):
    # unordered, a few sparse vertices read as a wider region (by half their largest gap): the
    # surface points must reach past it, or reverse projection falls back to the nearest point
    contour, surface = residue_on_cap(poly, centre=(2.0, 1.0), margin=7.0)
    if shuffle:
        contour = contour[np.random.default_rng(0).permutation(len(contour))]
    plans = plan_residue(contour, surface)
    assert 1 <= len(plans) <= 3
    for plan in plans:
        assert plan.metrics.coverage >= 0.995
        check_plan_geometry(plan)


# ------------------------------------------------------------------ the outline never loses input (issue 11)

from toolkit.evaluation import planner_case, residue_surface_points, surface_coverage  # noqa: E402
from toolkit.phantom import load_phantom  # noqa: E402
from toolkit.planning.outline import is_ordered_contour, read_outline, spanning_gap  # noqa: E402


def dome_case(poly_xy, phantom=None):
    """The contour, surface and truth points of an XY outline draped on the default dome."""
    ph = phantom or load_phantom()
    xy = np.asarray(poly_xy, float)
    contour = np.column_stack([xy, ph.height(*xy.T)])
    lo, hi = xy.min(axis=0) - 4, xy.max(axis=0) + 4
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], 0.2), np.arange(lo[1], hi[1], 0.2))
    surface = np.column_stack([gx.ravel(), gy.ravel(), ph.height(gx, gy).ravel()])
    return contour, surface, residue_surface_points(xy, ph.height)


def input_on_plane(plan, xy, phantom=None):
    """The input XY polygon, its edges followed on the wall, on the plan's guidance plane."""
    ph = phantom or load_phantom()
    dense = np.asarray(shapely.segmentize(Polygon(xy), 0.02).exterior.coords)[:-1]
    return Polygon(plan.plane.plane_from_world(np.column_stack([dense, ph.height(*dense.T)])))


def assert_outline_contains(plan, xy):
    # 20 um: the planner reads the wall's height between contour vertices from the surface
    # points (0.2 mm apart, 0.06 mm roughness), and a height error moves a point on the tilted plane
    lost = input_on_plane(plan, xy).difference(Polygon(plan.outline).buffer(0.02))
    assert lost.area <= 1e-6, lost.area


def uneven_star():
    """Spikes joined by long straight edges, with one dense arc: the spacing fooled the old reader."""
    t = np.array([0.0, 0.7, 1.1, 2.0, 2.6, 3.3, 4.1, 4.6, 5.5])
    r = np.array([5.0, 1.5, 4.8, 1.8, 5.2, 1.2, 4.5, 2.0, 4.9])
    pts = np.column_stack([r * np.cos(t), r * np.sin(t)])
    arc_t = np.linspace(5.6, 6.2, 120)
    arc = np.column_stack([2.2 * np.cos(arc_t), 2.2 * np.sin(arc_t)])
    return np.vstack([pts, arc]) + [2.0, -1.0]


def necked_blobs():
    """Two blobs joined by a 0.4 mm neck, vertices where the shapes meet only."""
    a = Point(-3.5, 0).buffer(2.5, quad_segs=4)
    b = Point(3.5, 0).buffer(2.0, quad_segs=4)
    neck = shapely.box(-1.5, -0.2, 1.8, 0.2)
    return np.asarray(shapely.union_all([a, b, neck]).exterior.coords)[:-1] + [1.0, 2.0]


@pytest.mark.parametrize("make", [uneven_star, necked_blobs], ids=["uneven_star", "necked_blobs"])
def test_plans_cover_the_input_residue_on_the_surface(make):
    poly = make()
    assert Polygon(poly).is_valid
    contour, surface, truth = dome_case(poly)
    plans = plan_residue(contour, surface)
    assert plans
    for plan in plans:
        judged = surface_coverage(plan.segments, truth, plan.tool_radius)
        assert judged >= 0.995, (plan.pattern, judged)
        assert plan.metrics.coverage == pytest.approx(judged, abs=0.003)
        assert_outline_contains(plan, poly)  # the outline the patterns cover contains the input


def test_ordered_flag():
    poly = uneven_star()
    contour, surface, truth = dome_case(poly)
    auto = plan_residue(contour, surface, max_plans=1)[0]
    told = plan_residue(contour, surface, max_plans=1, ordered=True)[0]
    assert Polygon(auto.outline).area == pytest.approx(Polygon(told.outline).area)
    # read as unordered points, the 9 spikes and an arc are only a cloud: a region that
    # contains every point, which here is not the star (the caller said so)
    cloud = plan_residue(contour, surface, max_plans=1, ordered=False)[0]
    pts = cloud.plane.plane_from_world(contour)
    assert shapely.contains_xy(Polygon(cloud.outline).buffer(1e-6), pts[:, 0], pts[:, 1]).all()
    with pytest.raises(TypeError, match="ordered must be True, False or None, got str"):
        plan_residue(contour, surface, ordered="yes")


def test_eight_vertex_u_shape_is_read_not_refused():
    """A valid 8-vertex polygon with long edges (the old reader refused some as zero-area)."""
    poly = shapes.u_shape(8.0, 6.0, 2.0, max_edge_mm=50.0)
    assert len(poly) == 8
    contour, surface, truth = dome_case(poly + [-3.0, 2.0])
    for plan in plan_residue(contour, surface):
        assert surface_coverage(plan.segments, truth, plan.tool_radius) >= 0.995


def test_is_ordered_contour_by_hand():
    star = uneven_star()
    assert is_ordered_contour(star)
    rng = np.random.default_rng(0)
    assert not is_ordered_contour(star[rng.permutation(len(star))])
    # noise that makes an ordered ring cross itself keeps it ordered
    ring = shapes.dot(6.0) + rng.normal(0, 0.03, (len(shapes.dot(6.0)), 2))
    assert not Polygon(ring).is_valid and is_ordered_contour(ring)


def test_contour_that_is_no_region_is_refused():
    with pytest.raises(ValueError, match="contour must enclose a non-zero area on its guidance plane, read as an ordered"):
        read_outline([[0, 0], [1, 0], [2, 0], [1, 0]], ordered=True)
    with pytest.raises(ValueError, match=r"points must have shape \(N, 2\) with N >= 3"):
        read_outline([[0, 0], [1, 0]])
    with pytest.raises(TypeError, match="ordered must be True, False or None, got int"):
        read_outline([[0, 0], [1, 0], [0, 1]], ordered=1)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(poly=st.sampled_from(list(shapes.RANDOM_KINDS)).flatmap(
    lambda k: st.integers(0, 10_000).map(lambda s: shapes.random_outline(k, s))),
       step=st.floats(0.05, 0.6), seed=st.integers(0, 1000))
def test_property_unordered_reading_keeps_its_guarantee(poly, step, seed):
    """Unordered points: the region contains every point, and the polygon through them when no
    consecutive gap exceeds the spanning-tree bottleneck (an evenly sampled outline)."""
    ring = Polygon(poly).exterior
    n = max(4, int(np.ceil(ring.length / step)))
    pts = shapely.get_coordinates(shapely.line_interpolate_point(ring, np.linspace(0, ring.length, n, endpoint=False)))
    through = Polygon(pts)
    region = read_outline(pts[np.random.default_rng(seed).permutation(len(pts))], ordered=False)
    assert shapely.contains_xy(region, pts[:, 0], pts[:, 1]).all()
    chords = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1)
    if through.is_valid and chords.max() <= spanning_gap(pts) + 1e-9:
        assert through.difference(region).area <= 1e-9 * through.area


@settings(max_examples=16, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(list(shapes.RANDOM_KINDS)), seed=st.integers(0, 2**31 - 1))
def test_property_fuzz_every_plan_covers_the_input_on_the_surface(kind, seed):
    """A small version of benchmarks/planner_fuzz.py: the outline contains the input, and every
    plan covers >= 99.5 % of the residue's own surface points (an independent judge)."""
    case = planner_case(kind, seed)
    plans = plan_residue(case.contour, case.surface)
    assert 1 <= len(plans) <= 3
    for plan in plans:
        assert_outline_contains(plan, case.outline_xy)
        assert case.coverage(plan) >= 0.995


def test_smoothing_a_noisy_self_crossing_ring_gives_one_region_containing_it():
    """Noise loops of a repaired ring that touch the rest at a point are joined, not left apart."""
    from toolkit.planning.outline import smooth_outline

    ring = shapes.tendril_blob(2.6, n_tendrils=3, tendril_length_mm=3.5, tendril_width_mm=1.1, seed=11)
    noisy = ring + np.random.default_rng(3).normal(0, 0.06, ring.shape)  # seeds 3 and 5 left a loop apart
    region = read_outline(noisy)
    assert not Polygon(noisy).is_valid and is_ordered_contour(noisy)
    smooth = smooth_outline(region, 0.5)
    assert smooth.geom_type == "Polygon"
    assert smooth.buffer(1e-9).contains(region)


def test_offset_survives_a_simplification_that_splits_the_ring():
    """Fuzz case 975 (seed 20261216): an inner ring whose 5 um simplification is a MultiPolygon."""
    from pathlib import Path

    ring = np.load(Path(__file__).parent / "data" / "fuzz975_deflated_ring.npy")
    poly = Polygon(ring)
    assert poly.is_valid and shapely.simplify(poly, 0.005, preserve_topology=False).geom_type == "MultiPolygon"
    inner = offset(poly, -1.0)
    assert inner and all(p.is_valid for p in inner)
    assert sum(p.area for p in inner) < poly.area


def test_plans_round_trip_through_json(tmp_path):
    from toolkit.phantom import load_phantom
    from toolkit.planning import load_plans, save_plans

    ph = load_phantom()
    dot = ph.residues[0]
    plans = plan_residue(dot.contour, np.vstack([dot.interior, ph.sample_surface(20000, seed=0)]))
    path = save_plans({dot.id: plans}, tmp_path / "plans.json")
    back = load_plans(path)
    assert list(back) == [dot.id] and len(back[dot.id]) == len(plans)
    for a, b in zip(plans, back[dot.id]):
        assert a.pattern == b.pattern and a.metrics == b.metrics and a.tool_radius == b.tool_radius
        for sa, sb in zip(a.segments + a.segments_2d, b.segments + b.segments_2d):
            np.testing.assert_array_equal(sa, sb)
        np.testing.assert_array_equal(a.outline, b.outline)
        np.testing.assert_array_equal(a.plane.u, b.plane.u)
    (tmp_path / "other.json").write_text('{"format": "x"}')
    with pytest.raises(ValueError, match="not a plans file"):
        load_plans(tmp_path / "other.json")


def _ranked(coverage, healthy, time, pattern="p"):
    from types import SimpleNamespace
    return SimpleNamespace(pattern=pattern, metrics=SimpleNamespace(coverage=coverage, over_cover_mm2=healthy,
                                                                    est_time_s=time))


def test_rank_plans_by_hand():
    from toolkit.planning import rank_plans
    zigzag = _ranked(0.999, 23.1, 178.0, "zigzag")  # the default dot before: first by the weighted sum
    mixed = _ranked(0.998, 11.2, 219.0, "mixed")
    cp = _ranked(0.999, 11.9, 200.0, "contour_parallel")  # within 10 % of the least: the faster wins
    partial = _ranked(0.90, 1.0, 10.0, "partial")  # incomplete: last, however little it sweeps
    assert [p.pattern for p in rank_plans([zigzag, mixed, cp, partial])] == ["contour_parallel", "mixed", "zigzag",
                                                                              "partial"]
    assert [p.pattern for p in rank_plans([zigzag, mixed], healthy_weight_s_per_mm2=2.0)] == ["zigzag", "mixed"]
    assert [p.pattern for p in rank_plans([zigzag, mixed], healthy_weight_s_per_mm2=4.0)] == ["mixed", "zigzag"]
    assert rank_plans([]) == []
    with pytest.raises(ValueError, match="healthy_tolerance"):
        rank_plans([mixed], healthy_tolerance=-0.1)
    with pytest.raises(ValueError, match="coverage_tolerance"):
        rank_plans([mixed], coverage_tolerance=1.5)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(0.99, 1.0), st.floats(0.0, 50.0), st.floats(1.0, 500.0)), min_size=1, max_size=6))
def test_rank_plans_first_sweeps_least_healthy_tissue(rows):
    from toolkit.planning import rank_plans
    plans = [_ranked(*r) for r in rows]
    ranked = rank_plans(plans)
    assert sorted(map(id, ranked)) == sorted(map(id, plans))  # a permutation: nothing lost
    best = max(c for c, _, _ in rows)
    complete = [h for c, h, _ in rows if c >= best - 0.005]
    assert ranked[0].metrics.over_cover_mm2 <= 1.10 * min(complete) + 1e-12
    assert ranked[0].metrics.coverage >= best - 0.005


def test_via_points_where_the_wall_model_only_guesses_are_held_higher():
    """A wall model fitted to the cap less a 3.5 mm hole over the residue's east side: the via-points
    there get the clearance of the distance within which ten fitted points lie, the others none; the
    clearance survives a save and load, and the executor follows it."""
    from toolkit.planning import clearance_mm, load_plans, save_plans
    from toolkit.reconstruction import fit_surface

    contour, surface = residue_on_cap(shapes.tendril_blob(3.0, n_tendrils=3, seed=11))
    hole = np.array([5.0, -2.0])
    cloud = surface[np.hypot(*(surface[:, :2] - hole).T) > 3.5]
    wall = fit_surface(cloud)
    plans = plan_residue(contour, surface, wall=wall)
    assert plans
    for plan in plans:
        assert len(plan.clearance_mm) == len(plan.segments)
        vias, clear = np.vstack(plan.segments), np.concatenate(plan.clearance_mm)
        d = np.sort(np.linalg.norm(vias[:, None, :2] - cloud[None, :, :2], axis=2), axis=1)[:, 9]  # by brute force:
        # the distance within which ten of the cloud's points lie
        np.testing.assert_allclose(clear, clearance_mm(d), atol=0.15 * 0.25)  # the support is on a 0.25 mm grid
        assert clear[d < 0.9].max(initial=0.0) == 0.0 and (d > 2.5).any() and clear[d > 2.5].min() >= 0.2
        assert clear.max() <= 0.3
    # without a wall model, none; the same plans otherwise
    bare = plan_residue(contour, surface)
    assert all(p.clearance_mm == [] for p in bare)
    assert [p.metrics for p in bare] == [p.metrics for p in plans]
    with pytest.raises(TypeError, match="wall must be a Surface"):
        plan_residue(contour, surface, wall=cloud)


def test_clearance_survives_a_save_and_load(tmp_path):
    from toolkit.planning import load_plans, save_plans
    from toolkit.reconstruction import fit_surface

    contour, surface = residue_on_cap(shapes.spot(2.8))
    wall = fit_surface(surface[np.hypot(*(surface[:, :2] - [3.0, -2.0]).T) > 2.5])
    plans = plan_residue(contour, surface, wall=wall)
    back = load_plans(save_plans(plans, tmp_path / "plans.json"))[0]
    for a, b in zip(plans, back):
        assert len(a.clearance_mm) == len(b.clearance_mm) and np.concatenate(a.clearance_mm).max() > 0
        for x, y in zip(a.clearance_mm, b.clearance_mm):
            np.testing.assert_array_equal(x, y)
