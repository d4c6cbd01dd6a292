"""3D reconstruction, the TPS surface, ray-surface intersection and tumor localization (§4.1, §4.3)."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.interpolate import RBFInterpolator

from toolkit.frames import Frame
from toolkit.geometry import Intrinsics, look_at
from toolkit.phantom import load_phantom
from toolkit.reconstruction import (fit_surface, intersect_rays, load_ply, localize_residues, reconstruct,
                                    save_ply)


class Sphere:
    """The lower cap of a sphere: z = zc - sqrt(R² - r²); NaN outside."""

    def __init__(self, zc=13.0, R=20.0):
        self.zc, self.R = zc, R

    def height(self, x, y):
        r2 = np.asarray(x) ** 2 + np.asarray(y) ** 2
        return np.where(r2 < self.R**2, self.zc - np.sqrt(np.maximum(self.R**2 - r2, 0)), np.nan)


class Plane:
    def __init__(self, z):
        self.z = z

    def height(self, x, y):
        x = np.asarray(x, float)
        return np.where(np.abs(x) < 50, self.z + 0 * x, np.nan)


# ---------------------------------------------------------------- surface


def test_surface_fits_a_plane_exactly_and_gives_its_normal():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-5, 5, (300, 2))
    s = fit_surface(np.column_stack([xy, 0.2 * xy[:, 0] - 0.1 * xy[:, 1] + 1.0]))
    assert s.height(1.0, 2.0) == pytest.approx(0.2 - 0.2 + 1.0, abs=1e-6)
    n = s.normal(0.0, 0.0)
    assert n == pytest.approx(np.array([-0.2, 0.1, 1.0]) / np.linalg.norm([-0.2, 0.1, 1.0]), abs=1e-5)
    assert np.isnan(s.height(40.0, 0.0))  # outside the fitted rectangle: unknown, not invented


def test_surface_matches_scipy_thin_plate_spline_at_equal_smoothing():
    """scipy's smoothing s is 8πλ in eq. 4.15's units (r² log r / 8π is the Green's function)."""
    phantom = load_phantom()
    pts = phantom.sample_surface(600, seed=2)
    pts[:, 2] += np.random.default_rng(1).normal(0, 0.02, len(pts))
    lam = 1.0
    ours = fit_surface(pts, smoothing=lam, spacing_mm=0.25, trend=None)
    theirs = RBFInterpolator(pts[:, :2], pts[:, 2], kernel="thin_plate_spline", smoothing=8 * np.pi * lam)
    xs = np.linspace(-12, 12, 60)
    X, Y = np.meshgrid(xs, xs)
    q = np.column_stack([X.ravel(), Y.ravel()])
    q = q[np.hypot(q[:, 0], q[:, 1]) < 12]
    diff = ours.height(q[:, 0], q[:, 1]) - theirs(q)
    assert np.sqrt(np.mean(diff**2)) < 0.01 and np.abs(diff).max() < 0.05
    truth = phantom.height(q[:, 0], q[:, 1])
    err_ours = np.sqrt(np.mean((ours.height(q[:, 0], q[:, 1]) - truth) ** 2))
    err_theirs = np.sqrt(np.mean((theirs(q) - truth) ** 2))
    assert err_ours <= 1.1 * err_theirs  # no worse than scipy's TPS


def _cap_with_a_hole():
    """The default phantom's dome sampled densely (with 0.03 mm of noise), less a washed-out
    sector that reaches the rim: no point between -150° and -60° beyond 7 mm of the axis."""
    phantom = load_phantom()
    pts = phantom.sample_surface(8000, seed=3)
    pts[:, 2] += np.random.default_rng(0).normal(0, 0.03, len(pts))
    r, ang = np.hypot(pts[:, 0], pts[:, 1]), np.degrees(np.arctan2(pts[:, 1], pts[:, 0]))
    return phantom, pts[~((ang > -150) & (ang < -60) & (r > 7))]


def test_the_quadratic_trend_follows_the_dome_across_a_hole_as_scipys_degree_2_spline_does():
    """Across a hole that reaches the rim, the spline alone tends to a plane and sinks below the
    steep wall (0.8 mm at 12.5 mm from the axis); with the quadric taken out it follows the
    curvature, as scipy's thin-plate spline with a degree-2 polynomial does."""
    phantom, pts = _cap_with_a_hole()
    a = np.radians(np.arange(-140, -70, 10))
    q = np.vstack([np.column_stack([r * np.cos(a), r * np.sin(a)]) for r in (11.0, 12.5)])
    truth = phantom.height(q[:, 0], q[:, 1])
    plain = fit_surface(pts, trend=None).height(q[:, 0], q[:, 1]) - truth
    drift = fit_surface(pts).height(q[:, 0], q[:, 1]) - truth
    theirs = RBFInterpolator(pts[:, :2], pts[:, 2], kernel="thin_plate_spline", smoothing=8 * np.pi,
                             degree=2, neighbors=300)(q) - truth
    assert np.abs(plain).max() > 0.6  # the failure the trend is for
    assert np.abs(drift).max() < 0.25
    assert np.abs(drift).max() < 1.5 * np.abs(theirs).max() + 0.05
    # a quadric itself is reproduced exactly, whatever the smoothing
    xy = np.random.default_rng(0).uniform(-8, 8, (300, 2))
    z = 0.02 * xy[:, 0] ** 2 - 0.01 * xy[:, 0] * xy[:, 1] + 0.03 * xy[:, 1] ** 2 + 0.1 * xy[:, 1] - 5.0
    s = fit_surface(np.column_stack([xy, z]), smoothing=100.0)
    assert s.trend == "quadratic"
    assert s.height(xy[:, 0], xy[:, 1]) == pytest.approx(z, abs=1e-6)


def test_support_is_the_distance_within_which_ten_fitted_points_lie():
    from scipy.spatial import cKDTree

    phantom, pts = _cap_with_a_hole()
    nearest = fit_surface(pts, support_count=1)
    # by hand: a point is at 0; inside the sector, 12 mm out on its bisector (-105°), the nearest
    # points are on its edges or at 7 mm from the axis
    x, y = 12 * np.cos(np.radians(-105)), 12 * np.sin(np.radians(-105))
    assert float(nearest.support_mm(x, y)) == pytest.approx(min(12 * np.sin(np.radians(45)), 5.0), abs=0.3)
    assert float(nearest.support_mm(*pts[0, :2])) == pytest.approx(0.0, abs=0.2)
    s = fit_surface(pts)
    assert np.isnan(s.support_mm(40.0, 0.0))
    q = np.random.default_rng(1).uniform(-10, 10, (200, 2))
    d, _ = cKDTree(pts[:, :2]).query(q, k=[10])
    assert s.support_mm(q[:, 0], q[:, 1]) == pytest.approx(d[:, 0], abs=0.25)  # to within a node
    # an island of five points in the hole does not make the model there certain
    island = np.column_stack([x + 0.1 * np.arange(5), np.full(5, y), np.full(5, -3.0)])
    with_island = fit_surface(np.vstack([pts, island]))
    assert float(with_island.support_mm(x, y)) > 4.0
    assert float(fit_surface(np.vstack([pts, island]), support_count=1).support_mm(x, y)) < 0.3


def test_support_can_be_kept_to_the_measured_cloud():
    """Less certain points can fill a hole in the fit without filling it in the support."""
    phantom, pts = _cap_with_a_hole()
    x, y = 12 * np.cos(np.radians(-105)), 12 * np.sin(np.radians(-105))
    filler = np.column_stack([x + 0.05 * np.arange(12), np.full(12, y), phantom.height(x + 0.05 * np.arange(12), y)])
    both = fit_surface(np.vstack([pts, filler]))
    kept = fit_surface(np.vstack([pts, filler]), support_points=pts)
    assert float(both.support_mm(x, y)) < 0.5
    assert float(kept.support_mm(x, y)) > 4.5
    assert kept.height(x, y) == pytest.approx(both.height(x, y))
    with pytest.raises(ValueError, match="support_points must be finite"):
        fit_surface(pts, support_points=np.full((3, 3), np.nan))


def test_surface_bad_input():
    with pytest.raises(ValueError, match="trend must be one of"):
        fit_surface(np.random.default_rng(0).random((20, 3)), trend="cubic")
    with pytest.raises(ValueError, match=r"points must have shape \(N, 3\) with N >= 3"):
        fit_surface(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="smoothing must be >= 0"):
        fit_surface(np.random.default_rng(0).random((10, 3)), smoothing=-1.0)
    with pytest.raises(ValueError, match="points must be finite"):
        fit_surface(np.full((10, 3), np.nan))


# ---------------------------------------------------------------- intersection


def _down_rays(n, seed=0, z=8.0):
    rng = np.random.default_rng(seed)
    o = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-3, 3, n), np.full(n, z)])
    d = np.column_stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n), -np.ones(n)])
    return o, d


@pytest.mark.parametrize("method", ["false_position", "bisection"])
def test_rays_hit_an_analytic_sphere_case_b(method):
    """The cavity lies below the rim plane: p2 (on z = 0) is above the surface, case B."""
    o, d = _down_rays(2000)
    p = intersect_rays(Sphere(), o, d, method=method)
    assert np.isfinite(p).all()
    assert np.abs(np.linalg.norm(p - [0, 0, 13.0], axis=1) - 20.0).max() < 1e-5
    t = (p - o) / d  # on the ray, in front of the camera
    assert np.allclose(t[:, 0], t[:, 2], atol=1e-6) and (t[:, 2] > 0).all()


@pytest.mark.parametrize("method", ["false_position", "bisection"])
def test_rays_hit_a_plane_above_the_rim_case_a(method):
    """A surface above z = 0: p1 is above and p2 below it, case A from the start."""
    o, d = _down_rays(500, seed=1)
    p = intersect_rays(Plane(1.5), o, d, method=method)
    assert np.abs(p[:, 2] - 1.5).max() < 1e-6
    t = (1.5 - o[:, 2]) / d[:, 2]
    assert np.allclose(p, o + t[:, None] * d, atol=1e-5)


def test_misses_are_reported_not_invented():
    o = np.array([[0.0, 0.0, 8.0], [0.0, 0.0, 8.0], [30.0, 0.0, 8.0], [0.0, 0.0, -30.0]])
    d = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, -1.0], [1.0, 0.0, -0.01], [0.0, 0.0, -1.0]])
    p = intersect_rays(Sphere(), o, d)
    assert np.isnan(p[0]).all()        # points up
    assert np.isfinite(p[1]).all()     # hits
    assert np.isnan(p[2]).all()        # leaves the surface's domain
    assert np.isnan(p[3]).all()        # starts below the surface
    with pytest.raises(ValueError, match="origins and directions must have the same shape"):
        intersect_rays(Sphere(), o, d[:2])
    with pytest.raises(ValueError, match="method must be 'false_position' or 'bisection'"):
        intersect_rays(Sphere(), o, d, method="newton")


def test_intersection_on_a_fitted_surface():
    phantom = load_phantom()
    s = fit_surface(phantom.sample_surface(8000, seed=0), smoothing=0.01)
    o, d = _down_rays(1000, seed=3)
    p = intersect_rays(s, o, d)
    assert np.isfinite(p).all()
    assert np.abs(p[:, 2] - s.height(p[:, 0], p[:, 1])).max() < 1e-5  # on the model
    assert np.abs(p[:, 2] - phantom.height(p[:, 0], p[:, 1])).max() < 0.05  # and near the truth


# ---------------------------------------------------------------- localization


def _camera_over(x, y, z=10.0):
    return look_at([x, y, z], [x, y, -5.0])


def test_overlapping_patches_cluster_into_one_residue_and_false_detections_are_outvoted():
    """Three frames see one disc of radius 2 mm on the plane z = -5; one frame also 'sees' a
    false spot that the other two, looking at the same place, do not."""
    K = Intrinsics(300.0, 300.0, 199.5, 199.5, width=400, height=400)
    plane_pts = np.column_stack([np.random.default_rng(0).uniform(-12, 12, (3000, 2)), np.full(3000, -5.0)])
    surface = fit_surface(plane_pts)
    frames, segs = [], []
    u, v = np.meshgrid(np.arange(400), np.arange(400))
    for k, (cx, cy) in enumerate(((-1.5, 0.0), (1.5, 0.0), (0.0, 1.5))):
        T = _camera_over(cx, cy)
        frame = Frame(np.full((400, 400, 3), 120, np.uint8), T, K)
        # pixels whose ray meets the plane inside the disc
        from toolkit.geometry import pixel_rays

        rays = pixel_rays(np.column_stack([u.ravel(), v.ravel()]).astype(float), T, K)
        hit = rays.origins + ((-5.0 - rays.origins[:, 2]) / rays.directions[:, 2])[:, None] * rays.directions
        mask = (np.hypot(hit[:, 0], hit[:, 1]) <= 2.0).reshape(400, 400)
        if k == 0:  # a false detection at (-3, 3), which frames 1 and 2 also see and call healthy
            mask |= (np.hypot(hit[:, 0] + 3.0, hit[:, 1] - 3.0) <= 0.6).reshape(400, 400)
        frames.append(frame)
        segs.append(SimpleNamespace(mask=mask, field=np.ones((400, 400), bool)))
    found = localize_residues(frames, segs, surface, min_share=0.5)
    assert len(found) == 1
    r = found[0]
    assert r.area_mm2 == pytest.approx(np.pi * 4.0, rel=0.03)
    assert r.centroid[:2] == pytest.approx([0.0, 0.0], abs=0.05)
    assert np.abs(r.contour[:, 2] + 5.0).max() < 1e-3 and np.abs(r.interior[:, 2] + 5.0).max() < 1e-3
    union = localize_residues(frames, segs, surface, min_share=0.0)  # the thesis' plain union
    assert len(union) == 2


def test_localize_checks_its_input():
    K = Intrinsics(300.0, 300.0, 199.5, 199.5)
    f = Frame(np.zeros((400, 400, 3), np.uint8), _camera_over(0, 0), K)
    s = fit_surface(np.column_stack([np.random.default_rng(0).uniform(-5, 5, (100, 2)), np.zeros(100)]))
    with pytest.raises(ValueError, match="one entry per frame"):
        localize_residues([f], [], s)
    with pytest.raises(ValueError, match=r"mask of shape \(400, 400\)"):
        localize_residues([f], [SimpleNamespace(mask=np.zeros((10, 10), bool))], s)
    with pytest.raises(TypeError, match="surface must be a Surface"):
        localize_residues([f], [SimpleNamespace(mask=np.zeros((400, 400), bool))], object())
    assert localize_residues([f], [SimpleNamespace(mask=np.zeros((400, 400), bool))], s) == []


# ---------------------------------------------------------------- reconstruction


@pytest.fixture(scope="module")
def scan3():
    from toolkit.sim import World

    with World(seed=0, error_model=None) as w:
        frames = w.scan(n=3)
        yield frames, w.phantom


def test_reconstruct_a_perfect_scan_to_a_tenth_of_a_millimetre(scan3):
    frames, phantom = scan3
    r = reconstruct(frames)
    assert len(r.points) > 3000 and r.is_dense.sum() > 0 and (~r.is_dense).sum() > 0
    d = phantom.surface_distance(r.points)
    assert np.sqrt(np.mean(d**2)) <= 0.1
    assert np.median(r.errors) < 2.0 and r.colors.shape == r.points.shape and r.colors.dtype == np.uint8
    assert sorted(r.order) == list(range(len(frames)))
    moved = [np.linalg.norm(T[:3, 3] - f.true_world_from_camera[:3, 3]) for T, f in zip(r.poses, frames)]
    assert max(moved) < 0.15  # a perfect robot's poses stay where they were
    assert len(r.matches) > 0 and all(m.shape[1:] == (2, 2) for m in r.matches.values())


def test_reconstruct_checks_its_input(scan3):
    frames, _ = scan3
    with pytest.raises(ValueError, match="frames must hold at least 2 frames, got 1"):
        reconstruct(frames[:1])
    with pytest.raises(TypeError, match=r"frames\[1\] must be a Frame, got str"):
        reconstruct([frames[0], "frame"])
    raw = Frame(frames[0].image, frames[0].world_from_camera, Intrinsics(520.0, 520.0, 299.5, 299.5,
                                                                          (-0.2, 0.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match="frames must share one camera"):
        reconstruct([frames[0], raw])
    blank = [Frame(np.zeros_like(f.image), f.world_from_camera, f.intrinsics) for f in frames[:3]]
    with pytest.raises(ValueError, match="frames share no validated feature matches"):
        reconstruct(blank)


def test_reconstruct_options_are_checked_not_truncated(scan3):
    from toolkit.reconstruction import DenseOptions, FeatureOptions, SparseOptions

    frames, _ = scan3
    with pytest.raises(TypeError, match="n_features must be an int, got float"):
        reconstruct(frames, n_features=999.7)  # int() used to truncate it silently
    with pytest.raises(ValueError, match="dense_block must be odd, got 4"):
        reconstruct(frames, dense_block=4)
    with pytest.raises(ValueError, match=r"ratio must be in \(0, 1\], got 1.5"):
        FeatureOptions(ratio=1.5)
    with pytest.raises(TypeError, match="dense must be True or False, got str"):
        DenseOptions(dense="yes")
    with pytest.raises(ValueError, match="outlier_mm must be > 0"):
        reconstruct(frames, outlier_mm=0.0)
    with pytest.raises(ValueError, match="registration_sigmas must be > 0, got -1.0"):
        reconstruct(frames, registration_sigmas=-1.0)
    with pytest.raises(ValueError, match="max_turn_deg must be finite, got inf"):
        SparseOptions(max_turn_deg=float("inf"))


def test_reconstruction_stages_with_typed_results():
    """The stages reconstruct chains, called one by one on a scan with the bench's robot error:
    the sparse model's tracks are its keypoints, bundle adjustment brings the believed camera
    centres towards the true ones, and the dense stage adds fused points on the wall."""
    from toolkit.reconstruction import (BundleAdjustment, DenseOptions, DensePoints, SparseModel, SparseOptions,
                                        SparsePoints, dense_points, refine_sparse, sparse_model)
    from toolkit.sim import World

    with World(seed=0, error_model="default") as w:
        frames = w.scan(n=3)
        phantom = w.phantom
    model = sparse_model(frames)
    assert isinstance(model, SparseModel) and sorted(model.order) == list(range(len(frames)))
    for f in np.unique(model.frame):  # every observation is a keypoint of its frame
        sel = model.frame == f
        assert np.isin(model.uv[sel].view([("u", float), ("v", float)]),
                       model.keypoints[f].view([("u", float), ("v", float)])).all()
    assert all(i < j for i, j in model.matches) and set(model.timings) == {"features", "matching", "triangulation"}

    sparse = refine_sparse(model, frames)
    assert isinstance(sparse, SparsePoints) and isinstance(sparse.bundle, BundleAdjustment)
    assert sparse.bundle.final_cost < sparse.bundle.initial_cost
    # the robot's error is mostly a common offset, which no image can see (the priors fix the
    # frame); what the images fix is the cameras' placement relative to each other. The last
    # frame's PnP lands 11 degrees off its prior, which the registration refuses (a 3-sigma
    # event for 1-degree priors): it goes into the adjustment from its prior and ends 0.35 mm
    # from the others' placement, against 0.21 believed; the rest halve theirs
    true_c = np.array([f.true_world_from_camera[:3, 3] for f in frames])
    believed = np.array([f.world_from_camera[:3, 3] for f in frames]) - true_c
    refined = np.array([np.linalg.inv(T)[:3, 3] for T in sparse.poses_cw]) - true_c
    spread = [np.linalg.norm(e - e.mean(axis=0), axis=1) for e in (believed, refined)]
    assert np.median(spread[1]) < 0.6 * np.median(spread[0]) and spread[1].max() < 0.4
    moved = [np.linalg.norm(np.linalg.inv(T)[:3, 3] - f.world_from_camera[:3, 3]) for T, f in zip(model.poses_cw, frames)]
    assert max(moved) <= SparseOptions().max_move_mm  # no registration beyond the gate
    assert len(sparse.points) == int(sparse.good.sum()) and (sparse.errors <= 2.0).all()

    dense = dense_points(model, sparse, frames)
    assert isinstance(dense, DensePoints) and len(dense.points) > 1000 and dense.raw_count > len(dense.points)
    assert (dense.errors <= 2.0).all() and dense.colors.dtype == np.uint8
    # on the wall, in the frame the priors set: shifted by the cameras' common offset
    assert np.median(np.abs(phantom.surface_distance(dense.points))) > 0.5
    assert np.median(np.abs(phantom.surface_distance(dense.points - refined.mean(axis=0)))) < 0.1
    off = dense_points(model, sparse, frames, options=DenseOptions(dense=False))
    assert len(off.points) == 0


def test_ply_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    pts = rng.uniform(-10, 10, (500, 3))
    cols = rng.integers(0, 256, (500, 3)).astype(np.uint8)
    path = save_ply(tmp_path / "cloud.ply", pts, cols)
    p2, c2 = load_ply(path)
    assert np.allclose(p2, pts, atol=1e-6) and np.array_equal(c2, cols)
    with pytest.raises(ValueError, match="holds no points"):
        load_ply(tmp_path / "missing.ply")


def test_the_sample_cloud_in_data_lies_on_the_default_phantom():
    from pathlib import Path

    pts, cols = load_ply(Path(__file__).resolve().parents[1] / "data" / "cavity_default.ply")
    phantom = load_phantom()
    assert len(pts) >= 20_000 and cols is not None and cols.shape == pts.shape
    d = phantom.surface_distance(pts)
    assert np.sqrt(np.mean(d**2)) <= 0.1
    surface = fit_surface(pts)
    dot = phantom.residues[0]
    assert np.abs(surface.height(dot.interior[:, 0], dot.interior[:, 1]) - dot.interior[:, 2]).max() < 0.15


def test_bundle_adjustment_matches_scipy_least_squares():
    """Our Schur-complement Levenberg-Marquardt against scipy's least_squares on the same problem
    (reprojection residuals plus pose priors; small noise, so the robust weights stay at 1)."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    from toolkit.geometry import Intrinsics, project_points
    from toolkit.reconstruction import BundleAdjustment, bundle_adjust

    rng = np.random.default_rng(4)
    K = np.array([[520.0, 0, 299.5], [0, 520.0, 299.5], [0, 0, 1]])
    X = np.column_stack([rng.uniform(-4, 4, 80), rng.uniform(-4, 4, 80), rng.uniform(-7, -4, 80)])
    true_cw = [np.linalg.inv(look_at([x, y, 6.0], [x, y, -6.0])) for x, y in ((-2, -2), (2, -2), (-2, 2), (2, 2))]
    track, frame, uv = [], [], []
    for c, T in enumerate(true_cw):
        p = project_points(X, np.linalg.inv(T), Intrinsics(520.0, 520.0, 299.5, 299.5), distort=False)
        p = p + rng.normal(0, 0.2, (80, 2))
        track += list(range(80))
        frame += [c] * 80
        uv.append(p)
    track, frame, uv = np.array(track), np.array(frame), np.vstack(uv)

    def perturbed(T, s):
        P = T.copy()
        P[:3, :3] = Rotation.from_rotvec(rng.normal(0, 0.004, 3)).as_matrix() @ T[:3, :3]
        P[:3, 3] += rng.normal(0, s, 3)
        return P

    priors = [perturbed(T, 0.3) for T in true_cw]
    X0 = X + rng.normal(0, 0.05, X.shape)
    sig_mm, sig_rad = 1.0, np.radians(1.0)
    result = bundle_adjust(X0, track, frame, uv, priors, priors, K, sigma_mm=sig_mm, sigma_rad=sig_rad,
                           f_scale_px=100.0, max_iter=50)
    assert isinstance(result, BundleAdjustment) and result.final_cost < result.initial_cost
    poses = result.poses_cw
    R0 = Rotation.from_matrix(np.array([T[:3, :3] for T in priors]))
    C0 = np.array([-T[:3, :3].T @ T[:3, 3] for T in priors])

    def residuals(x):
        cams, P = x[:24].reshape(4, 6), x[24:].reshape(80, 3)
        R = Rotation.from_rotvec(cams[:, :3])
        Xc = R[frame].apply(P[track]) + cams[frame, 3:]
        r = np.column_stack([520 * Xc[:, 0] / Xc[:, 2] + 299.5, 520 * Xc[:, 1] / Xc[:, 2] + 299.5]) - uv
        C = -R.inv().apply(cams[:, 3:])
        return np.concatenate([r.ravel(), ((C - C0) / sig_mm).ravel(), ((R * R0.inv()).as_rotvec() / sig_rad).ravel()])

    x0 = np.concatenate([np.hstack([Rotation.from_matrix(T[:3, :3]).as_rotvec(), T[:3, 3]]) for T in priors] + [X0.ravel()])
    ref = least_squares(residuals, x0, method="lm", xtol=1e-12, ftol=1e-12)
    cams = ref.x[:24].reshape(4, 6)
    C_ref = -Rotation.from_rotvec(cams[:, :3]).inv().apply(cams[:, 3:])
    C_ours = np.array([-T[:3, :3].T @ T[:3, 3] for T in poses])
    assert np.abs(C_ours - C_ref).max() < 1e-3
    assert result.final_cost == pytest.approx(ref.cost, rel=1e-3)


# ---------------------------------------------------------------- what segmentation saw is never lost (issue 11)


def test_a_one_square_millimetre_spot_on_a_wet_phantom_is_localized():
    """Seen in every frame that looks at it, a 1 mm^2 spot must come out however small (the old
    1 mm^2 floor on the XY area dropped it: the tilted wall foreshortens it to less)."""
    from toolkit.imaging import segment_color
    from toolkit.phantom import Phantom
    from toolkit.reconstruction import smallest_residue_mm2
    from toolkit.sim import World

    d = 2 * np.sqrt(1.0 / np.pi)  # a 1 mm^2 disc on the wall
    spec = {"name": "one-spot", "seed": 5, "cavity": {"curvature_radius_mm": 20.0, "depth_mm": 7.0, "roughness_mm": 0.06},
            "texture": {"px_per_mm": 40.0, "half_extent_mm": 18.0},
            "residues": [{"shape": "spot", "params": {"diameter_mm": d}, "center_mm": [4.5, 1.5], "angle_rad": 0.0}]}
    phantom = Phantom(spec)
    with World(phantom, seed=0, error_model=None, wet=True) as w:
        frames = w.scan(n=3, spacing_mm=3.0)
    rec = reconstruct(frames)
    surface = fit_surface(rec.points)
    segs = [segment_color(f.image) for f in frames]
    assert sum(s.mask.any() for s in segs) >= 2  # segmentation saw it in several frames
    assert smallest_residue_mm2(rec.refined_frames(frames), surface) < 0.1
    found = localize_residues(rec.refined_frames(frames), segs, surface)
    assert len(found) == 1
    res = found[0]
    centre = res.interior[:, :2].mean(axis=0)
    assert np.linalg.norm(centre - [4.5, 1.5]) < 0.3
    assert 0.6 < len(res.interior) * 0.01 < 1.4  # ~1 mm^2 of 0.1 mm cells on the XY plane (foreshortened)


def test_reject_outliers_drops_planted_outliers():
    """Far, lone and off-footprint points go; the wall stays, however sparse at its rim."""
    from shapely.geometry import Point as _Point

    from toolkit.reconstruction import reject_outliers

    phantom = load_phantom()
    wall = phantom.sample_surface(20000, seed=4)
    wall = wall[np.hypot(wall[:, 0], wall[:, 1]) < 13]
    sparse_rim = phantom.sample_surface(4000, seed=5)
    sparse_rim = sparse_rim[np.hypot(sparse_rim[:, 0], sparse_rim[:, 1]) > 13.5][::2]  # ~2.7 points per mm^2
    planted = np.array([
        [49.7 * np.cos(0.3), 49.7 * np.sin(0.3), 30.0],  # seed 11's point: 37.7 mm off, far outside the cavity
        [2.0, 1.0, float(phantom.height(2.0, 1.0)) + 3.0],  # lone, 3 mm above the wall
        [-5.0, 4.0, float(phantom.height(-5.0, 4.0)) - 1.5],  # lone, behind the wall
        [0.0, 14.9, 8.0],  # inside the footprint's rim but far above
    ])
    cloud = np.vstack([wall, sparse_rim, planted])
    keep = reject_outliers(cloud, footprint=_Point(0, 0).buffer(16.0))  # the rim is at 15.2 mm
    assert not keep[-len(planted):].any()
    assert keep[:len(wall)].mean() > 0.995 and keep[len(wall):-len(planted)].mean() > 0.95
    d = phantom.surface_distance(cloud[keep])
    assert np.sqrt(np.mean(d**2)) < 0.07
    # without the footprint, the lone far point still goes: no neighbour supports it
    assert not reject_outliers(cloud)[-4]
    with pytest.raises(ValueError, match=r"points must have shape \(N, 3\)"):
        reject_outliers(np.zeros((5, 2)))


def _disc_views(radius_mm=2.0, height_mm=10.0, size=200, f=200.0, centres=None, misregistered_mm=0.0):
    """Straight-down pinhole views (nine on a 3 mm grid, or at ``centres``) of a flat wall at
    z = 0 with a tumor disc at the origin, masks drawn by hand: each pixel's ray meets the wall,
    inside the disc or not (the disc moved ``misregistered_mm`` in a direction of its own in each
    frame's mask: pose and segmentation errors)."""
    from types import SimpleNamespace

    from toolkit.frames import Frame
    from toolkit.geometry import Intrinsics

    K = Intrinsics(f, f, (size - 1) / 2, (size - 1) / 2)
    v, u = np.mgrid[0:size, 0:size].astype(float)
    if centres is None:
        centres = [(cx, cy) for cx in (-3.0, 0.0, 3.0) for cy in (-3.0, 0.0, 3.0)]
    frames, segs = [], []
    for k, (cx, cy) in enumerate(centres):
        pose = np.diag([1.0, -1.0, -1.0, 1.0])  # camera z (forward) is world -z
        pose[:3, 3] = (cx, cy, height_mm)
        # a ray (x, y, 1) in the camera is (x, -y, -1) in the world: it meets z = 0 at t = height
        wx = cx + height_mm * (u - K.cx) / f
        wy = cy - height_mm * (v - K.cy) / f
        a = 2 * np.pi * k / len(centres)
        dx, dy = misregistered_mm * np.cos(a), misregistered_mm * np.sin(a)
        frames.append(Frame(np.zeros((size, size, 3), np.uint8), pose, K))
        segs.append(SimpleNamespace(mask=np.hypot(wx - dx, wy - dy) <= radius_mm))
    return frames, segs


def test_tumor_heights_finds_the_wall_at_the_tumors_edge_and_decides_nothing_without_one():
    from toolkit.reconstruction import tumor_heights

    frames, segs = _disc_views()
    g = np.mgrid[-6:6.1:0.5, -6:6.1:0.5].reshape(2, -1).T
    wrong = fit_surface(np.column_stack([g, np.full(len(g), -0.6)]))  # the model 0.6 mm below the wall
    q = np.array([[2.0, 0.0], [0.0, -2.0], [1.4, 1.4], [0.0, 0.0], [4.5, 0.0]])
    found = tumor_heights(frames, segs, wrong, q, window_mm=1.0)
    # on the edge: the wall is 0.6 mm above the model
    assert found.offset_mm[:3] == pytest.approx([0.6, 0.6, 0.6], abs=0.05)
    assert found.points(wrong)[:, 2] == pytest.approx([0.0, 0.0, 0.0], abs=0.05)
    # no edge within the window (the disc's middle, bare wall): no cue, and no guess
    assert not found.decided[3] and not found.decided[4]
    assert found.contrast[:3].min() > 0.4
    # a right model is left where it is
    right = fit_surface(np.column_stack([g, np.zeros(len(g))]))
    assert tumor_heights(frames, segs, right, q[:3], window_mm=1.0).offset_mm == pytest.approx([0, 0, 0], abs=0.05)


def test_tumor_heights_decides_nothing_where_the_frames_agree_only_on_bare_tissue():
    """Seed 238: a small residue at the rim, seen by a few frames all from one side. Beside it,
    at a height 2 mm off, every frame's rays leave the tumor and read bare tissue: they agree
    perfectly, while at the true height the frames' masks (a little misregistered, as real ones
    are) disagree a little. That agreement is no cue; the place is left undecided."""
    from toolkit.reconstruction import tumor_heights

    centres = [(2.0, -1.5), (2.0, 0.0), (2.0, 1.5), (3.5, -1.0), (3.5, 1.0)]  # all on the +x side
    frames, segs = _disc_views(radius_mm=0.5, height_mm=8.0, size=300, centres=centres, misregistered_mm=0.1)
    g = np.mgrid[-8:8.1:0.5, -8:8.1:0.5].reshape(2, -1).T
    right = fit_surface(np.column_stack([g, np.zeros(len(g))]))  # the model is right: the wall at z = 0
    q = np.array([[0.5, 0.0], [0.0, 0.5], [0.0, -0.5], [-1.0, 0.0]])  # on the edge; beside it, away from the views
    blind = tumor_heights(frames, segs, right, q, window_mm=1.0, min_tumor=0.0)
    assert blind.offset_mm[3] > 1.5  # agreeing on bare tissue 2 mm above the wall
    found = tumor_heights(frames, segs, right, q, window_mm=1.0)
    assert not found.decided[3]
    # on the edge the tumor stays in view: the same heights, the wall within 0.1 mm
    assert found.offset_mm[:3] == pytest.approx(blind.offset_mm[:3], abs=1e-12)
    assert np.abs(found.offset_mm[:3]).max() < 0.1
    with pytest.raises(ValueError, match="min_tumor must be in"):
        tumor_heights(frames, segs, right, q, min_tumor=1.0)


def test_tumor_heights_checks_its_input():
    from toolkit.reconstruction import tumor_heights

    frames, segs = _disc_views(size=40)
    g = np.mgrid[-6:6.1:1.0, -6:6.1:1.0].reshape(2, -1).T
    wall = fit_surface(np.column_stack([g, np.zeros(len(g))]))
    with pytest.raises(ValueError, match="one entry per frame"):
        tumor_heights(frames, segs[:-1], wall, [[0.0, 0.0]])
    with pytest.raises(TypeError, match="surface must be a Surface"):
        tumor_heights(frames, segs, "wall", [[0.0, 0.0]])
    with pytest.raises(ValueError, match="xy must be finite"):
        tumor_heights(frames, segs, wall, [[np.nan, 0.0]])
    with pytest.raises(ValueError, match="window_mm"):
        tumor_heights(frames, segs, wall, [[0.0, 0.0]], window_mm=0.0)
    assert len(tumor_heights(frames, segs, wall, np.zeros((0, 2))).offset_mm) == 0


def test_the_masks_heights_replace_the_clouds_island_and_count_as_support():
    from toolkit.reconstruction import TumorHeights, wall_with_heights

    phantom, pts = _cap_with_a_hole()
    x, y = 12 * np.cos(np.radians(-105)), 12 * np.sin(np.radians(-105))
    island = np.column_stack([x + 0.1 * np.arange(5), np.full(5, y), phantom.height(x, y) - 1.5 + np.zeros(5)])
    cloud = np.vstack([pts, island])
    model = fit_surface(cloud)
    assert model.height(x, y) < phantom.height(x, y) - 0.5  # the island pulls the model down
    g = np.mgrid[-1:1.01:0.5, -1:1.01:0.5].reshape(2, -1).T + [x, y]
    offset = phantom.height(g[:, 0], g[:, 1]) - model.height(g[:, 0], g[:, 1])  # a perfect measurement
    found = TumorHeights(g, offset, np.ones(len(g)), np.full(len(g), 5.0))
    wall, points = wall_with_heights(cloud, found, model)
    assert len(points) == len(g)
    assert float(wall.height(x, y)) == pytest.approx(float(phantom.height(x, y)), abs=0.1)
    assert float(wall.support_mm(x, y)) < 1.0  # measured now
    # and the planner lifts via-points onto the measured wall there, not onto the island
    from types import SimpleNamespace

    from toolkit.procedure.tree import _wall
    from toolkit.reconstruction.heights import cloud_beside

    kept = cloud_beside(cloud, points)
    assert len(kept) == len(cloud) - len(island) + (len(pts) - len(cloud_beside(pts, points)))
    lifted = _wall({"model": SimpleNamespace(points=cloud), "wall_points": points}, SimpleNamespace(interior=np.zeros((0, 3))))
    assert not (np.abs(lifted[:, None, :] - island[None]).max(axis=2) < 1e-9).any()
    assert len(lifted) == len(kept) + len(points)


def _opencv_ratio_matches(a, b, ratio):
    import cv2

    knn = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(a, b, k=2)
    return [[m.queryIdx, m.trainIdx] for m, *rest in knn if rest and m.distance < ratio * rest[0].distance]


@pytest.mark.parametrize("seed", range(4))
def test_the_ratio_matcher_gives_opencvs_pairs(seed):
    from toolkit.reconstruction.sfm import ratio_matches

    rng = np.random.default_rng(seed)
    b = rng.integers(0, 256, (300, 32), dtype=np.uint8)
    # half of a are b's rows with a few bits flipped (true matches); some b rows repeated (ties)
    b[::25] = b[1::25]
    a = np.vstack([b[rng.permutation(300)[:150]], rng.integers(0, 256, (150, 32), dtype=np.uint8)])
    flips = rng.integers(0, 256, a.shape, dtype=np.uint8) & (rng.random(a.shape) < 0.05).astype(np.uint8) * 255
    a ^= flips
    got = ratio_matches(a, b, 0.8).tolist()
    assert got == _opencv_ratio_matches(a, b, 0.8)
    assert 100 < len(got) < 150  # the true matches, less the tied ones


def test_the_ratio_matcher_checks_its_descriptors():
    from toolkit.reconstruction.sfm import ratio_matches

    with pytest.raises(ValueError, match="des_i and des_j"):
        ratio_matches(np.zeros((3, 32), np.uint8), np.zeros((3, 16), np.uint8), 0.8)
    assert ratio_matches(np.zeros((0, 32), np.uint8), np.zeros((3, 32), np.uint8), 0.8).shape == (0, 2)
    # descriptors that are not whole 64-bit words
    a = np.array([[1, 2, 3]], np.uint8)
    b = np.array([[1, 2, 3], [255, 255, 255]], np.uint8)
    assert ratio_matches(a, b, 0.8).tolist() == [[0, 0]]


def test_the_neighbour_test_keeps_what_counting_the_ball_keeps():
    """reject_outliers asks only for the third-nearest point within the radius: the same points
    as counting every neighbour in the ball (duplicates, lone points, points at the radius)."""
    from scipy.spatial import cKDTree

    from toolkit.reconstruction.reconstruct import _supported

    rng = np.random.default_rng(4)
    pts = rng.normal(0.0, 2.0, (3000, 3)) * [1.0, 1.0, 0.02]
    pts = np.vstack([pts, pts[:20], rng.uniform(-40, 40, (60, 3)), [[50.0, 50.0, 0.0], [51.0, 50.0, 0.0],
                                                                      [52.0, 50.0, 0.0]]])
    for radius, support in ((1.0, 2), (0.3, 1), (2.0, 5)):
        by_ball = cKDTree(pts).query_ball_point(pts, radius, return_length=True) - 1 >= support
        assert np.array_equal(_supported(pts, radius, support), by_ball)
    kept = _supported(pts, 1.0, 2)
    assert kept[-2] and not kept[-3] and not kept[-1]  # the middle one of three 1 mm apart has two at the radius
    assert not kept[3020:3080].any() and kept[:20].all()  # lone points go; a duplicated point is supported


def test_a_registration_far_from_its_tracked_prior_is_refused():
    """Trial 535's first scan (a tendril blob on a feature-sparse patch): PnP-RANSAC on a few
    coplanar points put a camera 10 mm and 43 degrees from its tracked pose, bundle adjustment,
    started there, did not come back, and the wall came out 0.75 mm off at its 95th percentile
    (the run's collision came from such a scan). With registrations held within three of the
    priors' sigmas, the cameras and the wall stay where they are. Judged against the simulator's
    true poses and the phantom's own wall."""
    from toolkit.procedure import ProcedureOptions
    from toolkit.reconstruction import BundleAdjustOptions, SparseOptions, dense_points, refine_sparse, sparse_model
    from toolkit.trials import TrialSpec

    with TrialSpec.from_seed(535).world() as w:
        frames = w.scan(tracker=w.stereo_tracker())
        phantom = w.phantom
    options = ProcedureOptions()
    bundle = BundleAdjustOptions(prior_sigma_mm=options.pose_sigma_mm, prior_sigma_deg=options.pose_sigma_deg)

    def judged(sparse_options):
        model = sparse_model(frames, sparse=sparse_options)
        refined = refine_sparse(model, frames, bundle, sparse_options)
        dense = dense_points(model, refined, frames, max_error_px=sparse_options.max_error_px)
        moved = max(np.linalg.norm(np.linalg.inv(T)[:3, 3] - f.world_from_camera[:3, 3])
                    for T, f in zip(model.poses_cw, frames))
        camera = max(np.linalg.norm(np.linalg.inv(T)[:3, 3] - f.true_world_from_camera[:3, 3])
                     for T, f in zip(refined.poses_cw, frames))
        return moved, camera, np.percentile(np.abs(phantom.surface_distance(dense.points)), 95)

    gate = dict(max_move_mm=3 * bundle.prior_sigma_mm, max_turn_deg=3 * bundle.prior_sigma_deg)
    moved, camera, wall = judged(SparseOptions(**gate))
    assert moved <= gate["max_move_mm"] and camera < 0.4 and wall < 0.15
    moved, camera, wall = judged(SparseOptions(max_move_mm=1e3, max_turn_deg=180.0))  # no gate
    assert moved > 5.0 and camera > 0.6 and wall > 0.5
    # and the priors' weight still matters: as loose as a kinematic belief's, the adjustment
    # drags a camera 2 mm over the patch even from gated registrations
    for sigmas, worst in (((options.pose_sigma_mm, options.pose_sigma_deg), (0.0, 0.4)), ((1.0, 1.0), (1.0, np.inf))):
        rec = reconstruct(frames, prior_sigma_mm=sigmas[0], prior_sigma_deg=sigmas[1])
        assert np.percentile(np.abs(rec.points[:, 2] - phantom.height(rec.points[:, 0], rec.points[:, 1])), 95) < 0.15
        camera = max(np.linalg.norm(P[:3, 3] - f.true_world_from_camera[:3, 3]) for P, f in zip(rec.poses, frames))
        assert worst[0] < camera < worst[1], (sigmas, camera)


def test_tracked_poses_keep_the_wall_on_a_feature_sparse_patch():
    """Trial 380 of the 1000-trial run (a spot on a feature-sparse patch): with priors as loose
    as a kinematic belief's (1 mm, 1 degree), bundle adjustment dragged 11 of the scan's 49
    tracked cameras 1.1-3.1 mm, and the wall came out up to 2 mm off. It had started from a PnP
    registration 9 mm and 36 degrees from a tracked pose; held within three sigmas of the
    priors, the registration leaves the cameras and the wall where they are with either the
    tracker's spread, as the procedure passes it, or the kinematic defaults. Judged against the
    simulator's true poses and the phantom's own wall."""
    from toolkit.procedure import ProcedureOptions
    from toolkit.trials import TrialSpec

    with TrialSpec.from_seed(380).world() as w:
        frames = w.scan(tracker=w.stereo_tracker())
        phantom = w.phantom
    options = ProcedureOptions()

    def judged(**kw):
        rec = reconstruct(frames, **kw)
        wall = np.abs(rec.points[:, 2] - phantom.height(rec.points[:, 0], rec.points[:, 1]))
        cameras = [np.linalg.norm(P[:3, 3] - f.true_world_from_camera[:3, 3]) for P, f in zip(rec.poses, frames)]
        return np.percentile(wall, 95), max(cameras)

    wall, camera = judged(prior_sigma_mm=options.pose_sigma_mm, prior_sigma_deg=options.pose_sigma_deg)
    assert wall < 0.15 and camera < 0.3
    believed = max(f.pose_error_mm for f in frames)
    assert believed < 0.3  # the tracker's poses were good: what went wrong was the adjustment
    loose_wall, loose_camera = judged()  # reconstruct's defaults, for a kinematic belief
    assert loose_wall < 0.15 and loose_camera < 0.3


def test_only_heights_above_the_model_are_raised_into_it():
    from toolkit.reconstruction.heights import TumorHeights

    found = TumorHeights(np.zeros((4, 2)), np.array([0.5, -0.4, np.nan, 0.0]), np.ones(4), np.full(4, 9.0))
    up = found.raising()
    assert up.decided.tolist() == [True, False, False, False]
    assert up.offset_mm[0] == 0.5 and found.decided.tolist() == [True, True, False, True]  # the original is kept


def test_heights_the_masks_put_below_the_model_are_not_taken_on_trial_662():
    """Trial 662's first scan (three residues; a star on a feature-sparse patch, with no cloud
    point under it): the spline there is right within 0.1 mm in the median, and the masks'
    heights put the wall 0.9 mm below it; refitted with them, the wall sank 0.8 mm under the
    star and the tool ran into it. Only the heights above the model are taken: the wall there
    stays the spline's. Judged against the phantom's own wall."""
    from toolkit.imaging import segment_color
    from toolkit.procedure import ProcedureOptions
    from toolkit.reconstruction import localize_residues, poorly_supported, tumor_heights, wall_with_heights
    from toolkit.trials import TrialSpec

    with TrialSpec.from_seed(662).world() as w:
        frames = w.scan(tracker=w.stereo_tracker())
        phantom = w.phantom
    o = ProcedureOptions()
    rec = reconstruct(frames, prior_sigma_mm=o.pose_sigma_mm, prior_sigma_deg=o.pose_sigma_deg)
    surface = fit_surface(rec.points, smoothing=1.0, trend=o.surface_trend, margin_mm=o.surface_margin_mm)
    refined = rec.refined_frames(frames)
    segs = [segment_color(f.image) for f in frames]
    star = [r for r in localize_residues(refined, segs, surface) if np.hypot(*(r.centroid[:2] - [6.8, 8.0])) < 1.0]
    assert len(star) == 1
    where = poorly_supported(star, surface)
    found = tumor_heights(refined, segs, surface, where)
    xy = where[found.decided]
    truth = phantom.height(xy[:, 0], xy[:, 1])
    assert len(xy) > 10 and np.median(surface.height(xy[:, 0], xy[:, 1]) - truth) > -0.15  # the spline is right
    assert np.median(found.points(surface)[:, 2] - truth) < -0.5  # the masks' heights are not
    box = np.array([[x, y] for x in np.linspace(6.0, 8.5, 11) for y in np.linspace(7.5, 9.8, 11)])
    for heights, low in ((found, True), (found.raising(), False)):
        wall, _ = wall_with_heights(rec.points, heights, surface, trend=o.surface_trend, margin_mm=o.surface_margin_mm)
        below = np.median(wall.height(box[:, 0], box[:, 1]) - phantom.height(box[:, 0], box[:, 1]))
        assert (below < -0.5) if low else (abs(below) < 0.15), (low, below)
