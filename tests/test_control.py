"""Vision-guided execution: Kalman filter, marker detection, stereo calibration, tracking, move-check-correct,
SFE correction and plan execution (thesis §5.3)."""

import threading

import cv2
import numpy as np
import pytest

from toolkit.control import (ExecutionReason, KalmanFilter, StereoCalibration, StereoTracker, calibrate_stereo,
                             correct_target, detect_markers, execute_open_loop, execute_plan, move_check_correct)
from toolkit.control.sfe_view import inside_distance_mm, look_position, plan_insets_mm, register_outline, warp_mask
from toolkit.frames import Frame
from toolkit.geometry import (Intrinsics, Plane, fit_rigid, invert_transform, look_at, project_points, rigid_transform,
                              rotation_about)
from toolkit.sim import World


# ---------------------------------------------------------------- Kalman filter (eq. 5.1-5.2)


def test_kalman_two_steps_by_hand():
    """u and v are independent: work the u channel by hand, state [u, du], A = [[1, 1], [0, 1]]."""
    kf = KalmanFilter(dt=1.0, sigma_p2=1e-4, sigma_m2=0.1, initial_velocity_var=1.0)
    kf.update([10.0, 0.0])  # starts the track: x = [10, 0], P = diag(0.1, 1)
    # step 1: predict P = A P A^T + q I = [[0.1 + 1 + q, 1], [1, 1 + q]]
    kf.predict()
    q = 1e-4
    P = np.array([[1.1 + q, 1.0], [1.0, 1.0 + q]])
    np.testing.assert_allclose(kf.covariance[np.ix_([0, 2], [0, 2])], P)
    # update with u = 11: K = P[:, 0] / (P[0, 0] + r)
    r = 0.1
    K = P[:, 0] / (P[0, 0] + r)
    x = np.array([10.0, 0.0]) + K * (11.0 - 10.0)
    kf.update([11.0, 0.0])
    np.testing.assert_allclose(kf.state[[0, 2]], x)
    P = P - np.outer(K, P[0])
    # step 2: predict then update with u = 12
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    x, P = A @ x, A @ P @ A.T + q * np.eye(2)
    K = P[:, 0] / (P[0, 0] + r)
    x = x + K * (12.0 - x[0])
    kf.predict()
    kf.update([12.0, 0.0])
    np.testing.assert_allclose(kf.state[[0, 2]], x)
    assert kf.state[0] == pytest.approx(11.94, abs=0.05) and 0.8 < kf.state[2] < 1.0


def test_kalman_follows_a_constant_velocity_track_and_smooths_noise():
    rng = np.random.default_rng(0)
    kf = KalmanFilter()
    truth = np.array([100.0, 50.0]) + np.arange(200)[:, None] * np.array([0.5, -0.25])
    meas = truth + rng.normal(0, np.sqrt(0.1), truth.shape)
    est = []
    for y in meas:
        kf.predict()
        est.append(kf.update(y))
    est = np.array(est)
    np.testing.assert_allclose(est[-1, 2:], [0.5, -0.25], atol=0.02)  # velocity learned
    raw_err = np.abs(meas[100:] - truth[100:]).mean()
    filt_err = np.abs(est[100:, :2] - truth[100:]).mean()
    assert filt_err < 0.5 * raw_err  # about 0.41: the steady-state gain of sigma_p2 / sigma_m2 = 1e-3


def test_kalman_predicts_through_missing_measurements():
    kf = KalmanFilter()
    for k in range(50):
        kf.predict()
        kf.update([2.0 * k, 0.0])
    kf.predict()
    kf.update(None)  # no marker this frame: prediction only
    assert kf.state[0] == pytest.approx(100.0, abs=0.2)
    with pytest.raises(ValueError, match="measurement"):
        kf.update([1.0, np.nan])


# ---------------------------------------------------------------- marker detection


def ball_image(centres, radius=7.5, shape=(120, 160), blur=0.8, noise=0.0, seed=0):
    """Anti-aliased shaded balls on grey: lit from the upper left (the binary centroid's trap)."""
    h, w = shape
    img = np.full((h, w, 3), 90.0, np.float32)
    ss = 4
    yy, xx = np.mgrid[0:h * ss, 0:w * ss]
    xx, yy = (xx + 0.5) / ss - 0.5, (yy + 0.5) / ss - 0.5
    acc = np.zeros((h * ss, w * ss, 3), np.float32)
    base = np.full((h * ss, w * ss, 3), 90.0, np.float32)
    for cx, cy in centres:
        d2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / radius**2
        inside = d2 <= 1
        nz = np.sqrt(np.clip(1 - d2, 0, 1))
        lam = np.clip((-(xx - cx) / radius * 0.5 - (yy - cy) / radius * 0.5 + nz * 0.7), 0, 1)
        shade = 0.5 + 0.5 * lam
        base[inside] = np.array([30.0, 70.0, 235.0]) * shade[inside, None]
    acc = base.reshape(h, ss, w, ss, 3).mean(axis=(1, 3))
    img = cv2.GaussianBlur(acc, (0, 0), blur) if blur else acc
    img = img + np.random.default_rng(seed).normal(0, noise, img.shape)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def test_edge_detector_is_not_pulled_to_the_lit_side():
    centres = [(40.3, 60.7), (100.6, 40.2)]
    img = ball_image(centres)
    edge = detect_markers(img)
    binary = detect_markers(img, method="centroid")
    np.testing.assert_allclose(edge, centres, atol=0.1)  # px; a 15 px ball, strongly shaded
    # a centroid weighted by blueness is pulled towards the light (upper left), by far more
    blue = img[..., 2].astype(float) - img[..., :2].max(axis=2)
    weighted = []
    for cx, cy in centres:
        ys, xs = np.mgrid[int(cy) - 10:int(cy) + 11, int(cx) - 10:int(cx) + 11]
        wgt = np.clip(blue[ys, xs] - 40, 0, None)
        weighted.append([(wgt * xs).sum() / wgt.sum(), (wgt * ys).sum() / wgt.sum()])
    pull = np.array(weighted) - centres
    assert np.all(pull < -0.2)  # up and left
    assert np.abs(edge - centres).max() < 0.35 * np.abs(pull).min()
    assert np.abs(binary - centres).max() < 0.3


def test_occluded_or_cut_markers_are_dropped_never_invented():
    centres = [(40.0, 60.0), (100.0, 40.0), (3.0, 100.0)]  # the third is cut by the border
    img = ball_image(centres)
    found = detect_markers(img)
    assert len(found) == 2
    np.testing.assert_allclose(found, centres[:2], atol=0.1)
    # half of the second ball hidden behind a grey bar: it is dropped, not guessed
    img[:, 100:110] = 170
    found = detect_markers(img)
    assert len(found) == 1
    np.testing.assert_allclose(found[0], centres[0], atol=0.1)
    assert detect_markers(np.full((50, 50, 3), 90, np.uint8)).shape == (0, 2)
    with pytest.raises(ValueError, match="color"):
        detect_markers(img, color="purple")
    with pytest.raises(ValueError, match="uint8"):
        detect_markers(np.zeros((10, 10)))


# ---------------------------------------------------------------- calibration and tracking on the bench


@pytest.fixture(scope="module")
def world():
    with World(seed=0) as w:
        yield w


@pytest.fixture(scope="module")
def tracker(world):
    return world.stereo_tracker()


def test_stereo_calibration_recovers_the_rig(world, tracker):
    cal = tracker.calibration
    rig = world.stereo.rig
    K = rig.intrinsics
    assert cal.rms_px < 0.2
    for got in (cal.left, cal.right):
        assert got.fx == pytest.approx(K.fx, rel=5e-3) and got.fy == pytest.approx(K.fy, rel=5e-3)
        assert abs(got.cx - K.cx) < 3 and abs(got.cy - K.cy) < 3
    left, right = rig.poses()
    truth = invert_transform(right) @ left
    np.testing.assert_allclose(cal.right_from_left[:3, 3], truth[:3, 3], atol=1.0)  # 60 mm baseline
    angle = np.degrees(np.arccos(np.clip((np.trace(cal.right_from_left[:3, :3].T @ truth[:3, :3]) - 1) / 2, -1, 1)))
    assert angle < 0.5  # degrees; the registration below absorbs most of it near the workspace
    # calibration and registration together: world points seen by the true cameras triangulate back
    # to within 0.2 mm over the workspace (where the markers move: 30 to 65 mm above the rim; the
    # error grows away from the registration board on the rim, 0.17 mm at 65 mm in this seed)
    probe = np.array([[0.0, 0.0, 0.0], [10.0, -10.0, 30.0], [-10.0, 10.0, 50.0], [5.0, 5.0, 65.0]])
    W = tracker.world_from_stereo
    X = cal.triangulate(project_points(probe, left, K), project_points(probe, right, K))
    np.testing.assert_allclose(X @ W[:3, :3].T + W[:3, 3], probe, atol=0.2)
    again = StereoCalibration.from_dict(cal.to_dict())
    np.testing.assert_allclose(again.P2, cal.P2)
    assert again.left == cal.left


def test_calibration_needs_boards():
    blank = [np.full((480, 640, 3), 90, np.uint8)] * 3
    with pytest.raises(ValueError, match="found in both images of 0 of 3"):
        calibrate_stereo(blank, blank, (8, 5), 6.0)
    with pytest.raises(ValueError, match="pair up"):
        calibrate_stereo(blank, blank[:2], (8, 5), 6.0)


def test_symmetric_marker_layouts_are_refused(tracker):
    class Isosceles:
        markers = np.array([[-6.0, 4, -40], [6.0, 4, -40], [0.0, 4, -52]])
        tool_from_sfe = np.eye(4)

    with pytest.raises(ValueError, match="ambiguous"):
        StereoTracker(tracker.calibration, Isosceles(), world_from_stereo=tracker.world_from_stereo)


def test_tracker_sees_the_true_tip_not_the_believed_one(world, tracker):
    world.robot.move_to([3.0, -2.0, -2.0])
    true = world.robot.true_tip_pose()[:3, 3]
    believed = world.robot.tip_position()
    assert np.linalg.norm(believed - true) > 0.5  # the default error model
    tracker.reset()
    poses = [tracker.measure() for _ in range(8)]
    assert all(p is not None for p in poses)
    assert np.linalg.norm(poses[-1].tip - true) < 0.3
    assert poses[-1].residual_mm < 0.2
    assert poses[-1].frames_filtered == 8
    np.testing.assert_allclose(poses[-1].world_from_sfe, poses[-1].world_from_tool @ world.robot.adapter.tool_from_sfe)
    assert poses[-1].timestamp > poses[0].timestamp


def test_a_frame_window_is_the_whole_frame_there(world):
    left, right = world.stereo.capture()
    h, w = left.shape[:2]
    boxes = [(100, 260, 200, 420), (0, 40, 0, 64), (h - 30, h + 10, w - 50, w), (5, 6, 7, 9)]
    crops = [left.window(*b) for b in boxes]  # rendered window by window, before the whole frame
    whole = left.image  # noise, blur and flicker included
    for (r0, r1, c0, c1), crop in zip(boxes, crops):
        np.testing.assert_array_equal(crop, whole[r0:r1, c0:c1])
    np.testing.assert_array_equal(left.window(*boxes[0]), whole[100:260, 200:420])  # sliced once rendered
    with pytest.raises(ValueError, match="window"):
        right.window(h + 5, h + 9, 0, 10)
    together = right.windows(boxes)  # the scene set up once for all the windows
    right_whole = right.image
    for (r0, r1, c0, c1), crop in zip(boxes, together):
        np.testing.assert_array_equal(crop, right_whole[r0:r1, c0:c1])
    assert [c.shape for c in right.windows(boxes)] == [c.shape for c in together]  # sliced once rendered


@pytest.mark.parametrize("tip", [(0.0, 0.0, 5.0), (9.0, -8.0, 2.0), (-12.0, 10.0, 14.0)])
def test_the_spheres_pixel_boxes_change_no_pixel(world, tip, monkeypatch):
    """Each marker is ray-cast only in its pixel box: the frame is the one cast over every pixel."""
    import toolkit.sim.webcam as webcam

    world.robot.move_to(tip)
    left, right = world.stereo.capture()
    boxed = [f.image for f in (left, right)]
    h, w = boxed[0].shape[:2]
    monkeypatch.setattr(webcam, "_sphere_boxes", lambda s, K, w_, h_: np.tile([0, h, 0, w], (len(s), 1)))
    for cam, img in enumerate(boxed):
        everywhere = world.stereo._render(cam, left.index, *left._scene)
        np.testing.assert_array_equal(img, everywhere)
        assert (np.abs(img.astype(int) - world.stereo._background()[cam][1]).max(axis=2) > 60).sum() > 200  # markers drawn


def test_a_spheres_box_holds_its_silhouette():
    from toolkit.geometry import Intrinsics
    from toolkit.sim.webcam import _sphere_boxes

    K = Intrinsics(fx=500.0, fy=500.0, cx=320.0, cy=240.0, width=640, height=480)
    # 2 mm at 100 mm on the axis: 10 px radius around (320, 240), half a pixel of coverage, a pixel of room
    (r0, r1, c0, c1), = _sphere_boxes(np.array([[0.0, 0.0, 100.0, 2.0]]), K, 640, 480)
    assert r0 <= 240 - 10.5 - 1 and r1 >= 240 + 10.5 + 1 and c0 <= 320 - 10.5 - 1 and c1 >= 320 + 10.5 + 1
    assert r1 - r0 < 2 * 10.5 + 8  # and not much more
    # a sphere reaching behind the camera: the whole frame
    assert _sphere_boxes(np.array([[0.0, 0.0, 1.0, 2.0]]), K, 640, 480).tolist() == [[0, 480, 0, 640]]


def test_region_of_interest_tracking_gives_the_whole_frames_poses(world):
    """The tracker searching windows sees what the whole-frame tracker sees, frame by frame,
    and falls back to the whole frame when the markers are not all in the window."""

    class Tee:  # the same frames to both trackers
        def capture(self):
            self.pair = world.stereo.capture()
            return self.pair

    tee = Tee()
    roi = world.stereo_tracker()
    roi.cameras = tee
    whole = world.stereo_tracker()
    whole.roi = False
    start = world.robot.true_tip_pose()[:3, 3]
    diffs, lost = [], 0
    for k in range(24):
        if k in (8, 16):
            world.robot.move_to(start + [2.0 * (k // 8), -1.5, 1.0])  # a jump: the window must grow or miss
        if k == 12:
            world.stereo.hidden = {2}
        if k == 13:
            world.stereo.hidden = set()
        a = roi.measure()
        b = whole.update(*tee.pair)
        assert (a is None) == (b is None)
        if a is None:
            lost += 1
            continue
        diffs.append(np.abs(a.markers - b.markers).max())
    assert lost == 1 and max(diffs) < 1e-4
    assert roi.roi_stats["window"] >= 18 and roi.roi_stats["whole frame"] >= 1  # the hidden marker's frame
    with pytest.raises(TypeError, match="roi"):
        StereoTracker(roi.calibration, world.robot.adapter, world_from_stereo=np.eye(4), roi="yes")


def test_move_check_correct_converges_with_the_error_model(world, tracker):
    rng = np.random.default_rng(5)
    errors = []
    for _ in range(4):
        target = np.r_[rng.uniform(-8, 8, 2), rng.uniform(-2, 3)]
        res = move_check_correct(world.robot, tracker, target, tol_mm=0.5)
        assert res.reached and res.reason == "reached"
        assert res.iterations[0].error_mm > 0.5  # the first move misses, as open loop does
        assert res.corrections >= 1
        errors.append(np.linalg.norm(world.robot.true_tip_pose()[:3, 3] - target))
    assert max(errors) < 0.6 and np.mean(errors) < 0.4


class _ScriptedArm:
    """A robot whose k-th move lands ``misses[k]`` mm off along x, and a tracker that sees the truth."""

    def __init__(self, misses):
        self.misses, self.moves, self.time, self.tip = list(misses), 0, 0.0, np.zeros(3)
        self.believed = np.zeros(3)

    def move_to(self, point):
        self.believed = np.asarray(point, float)
        self.tip = np.array([0.0, 0.0, 0.0]) + [self.misses[min(self.moves, len(self.misses) - 1)], 0.0, 0.0]
        self.moves += 1
        self.time += 1.0

    def tip_position(self):
        return self.believed.copy()

    def stop(self):
        pass

    # the tracker's side
    def reset(self, *, at_rest=False):
        pass

    def measure(self):
        from types import SimpleNamespace
        return SimpleNamespace(tip=self.tip.copy(), timestamp=self.time)


def test_a_tip_inside_the_sphere_is_corrected_towards_the_aim_by_hand():
    # the target is the origin; the moves land 1.0, then 0.4, then 0.1 mm off
    arm = _ScriptedArm([1.0, 0.4, 0.1])
    thesis = move_check_correct(arm, arm, np.zeros(3), aim_mm=None)  # the sphere alone accepts 0.4 mm
    assert thesis.reached and thesis.corrections == 1 and thesis.error_mm == pytest.approx(0.4)
    arm = _ScriptedArm([1.0, 0.4, 0.1])
    aimed = move_check_correct(arm, arm, np.zeros(3))  # default: 0.4 > 0.25, one more correction
    assert aimed.reached and aimed.corrections == 2 and aimed.error_mm == pytest.approx(0.1)
    arm = _ScriptedArm([1.0, 0.4, 0.3])  # the refinement lands 0.3 off: inside the sphere, accepted
    once = move_check_correct(arm, arm, np.zeros(3))
    assert once.reached and once.corrections == 2 and once.error_mm == pytest.approx(0.3)
    arm = _ScriptedArm([1.0, 0.4, 0.3, 0.05])
    twice = move_check_correct(arm, arm, np.zeros(3), refinements=2)
    assert twice.corrections == 3 and twice.error_mm == pytest.approx(0.05)
    arm = _ScriptedArm([0.45])
    assert move_check_correct(arm, arm, np.zeros(3), max_corrections=0).reached  # no room to refine
    with pytest.raises(ValueError, match="aim_mm"):
        move_check_correct(arm, arm, np.zeros(3), aim_mm=-1.0)


def test_move_check_correct_stops_when_the_markers_vanish(world, tracker):
    world.stereo.hidden = {1}
    try:
        before = world.robot.tip_position()
        res = move_check_correct(world.robot, tracker, before + [1.0, 0.0, 0.0])
    finally:
        world.stereo.hidden = set()
    assert not res.reached and res.reason == "markers lost"
    assert res.tracked is None and np.isnan(res.error_mm) and res.corrections == 0


# ---------------------------------------------------------------- SFE correction (Figs. 5.8-5.10)


def sfe_frame():
    K = Intrinsics(500.0, 500.0, 99.5, 99.5, (), 200, 200)
    pose = look_at([0.0, 0.0, 10.0], [0.0, 0.0, 0.0])  # 10 mm above the z = 0 plane, looking down
    return Frame(np.zeros((200, 200, 3), np.uint8), pose, K)


def test_correct_target_moves_an_outside_target_to_the_tumor_edge():
    frame = sfe_frame()
    mask = np.zeros((200, 200), bool)
    cv2.circle(mask.view(np.uint8), (100, 100), 40, 1, -1)  # a tumor 0.8 mm in radius around the axis
    target = np.array([1.5, 0.0, 0.0])  # 1.5 mm along world x: 75 px right of the centre, outside
    got = correct_target(target, frame, mask, min_tumor_px=100)
    assert got[2] == pytest.approx(0.0, abs=1e-9)  # the same depth
    assert got[1] == pytest.approx(0.0, abs=0.01)  # on the line from the centroid
    assert got[0] == pytest.approx(0.8, abs=0.02)  # at the edge
    inside = np.array([0.3, -0.2, 0.0])
    np.testing.assert_allclose(correct_target(inside, frame, mask, min_tumor_px=100), inside)
    small = np.zeros_like(mask)
    small[100:103, 100:103] = True  # too little tumor visible: leave the plan alone
    np.testing.assert_allclose(correct_target(target, frame, small, min_tumor_px=100), target)
    with pytest.raises(ValueError, match="segmentation"):
        correct_target(target, frame, mask[:50], min_tumor_px=100)
    far = np.array([5.0, 0.0, 0.0])  # 250 px right of the centre: out of the frame, so the SFE cannot judge it
    np.testing.assert_allclose(correct_target(far, frame, mask, min_tumor_px=100), far)


def test_warp_mask_follows_the_plane_between_two_views():
    K = Intrinsics(500.0, 500.0, 99.5, 99.5, (), 200, 200)
    plane = Plane.from_point_normal([0.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    a = look_at([0.0, 0.0, 10.0], [0.0, 0.0, 0.0])
    b = look_at([1.0, 0.5, 12.0], [0.5, 0.0, 0.0])
    disc = np.array([[0.3, -0.2, 0.0]])  # a tumor spot on the plane, seen from both views
    mask = np.zeros((200, 200), np.uint8)
    u, v = project_points(disc, a, K, distort=False)[0]
    cv2.circle(mask, (int(round(u)), int(round(v))), 20, 1, -1)
    got = warp_mask(mask.astype(bool), a, b, K, plane)
    rows, cols = np.nonzero(got)
    ub, vb = project_points(disc, b, K, distort=False)[0]
    assert abs(cols.mean() - ub) < 0.6 and abs(rows.mean() - vb) < 0.6  # where view b sees the spot
    assert got.sum() == pytest.approx(mask.sum() * (10 / np.linalg.norm(b[:3, 3] - [0.5, 0, 0])) ** 2, rel=0.1)
    np.testing.assert_array_equal(warp_mask(mask.astype(bool), a, a, K, plane), mask.astype(bool))


def test_plan_insets_and_inside_distances_by_hand():
    plane = Plane.from_point_normal([0.0, 0.0, -5.0], [0.0, 0.0, 1.0])
    outline = np.array([[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]])  # a 4 mm square
    plan = _Plan([plane.world_from_plane(np.array([[0.0, 0.0], [1.5, 0.0], [0.0, -1.0], [3.0, 0.0]]))])
    plan.plane, plan.outline = plane, outline
    np.testing.assert_allclose(plan_insets_mm(plan), [2.0, 0.5, 1.0, 0.0], atol=1e-5)  # outside counts as 0
    assert not plan_insets_mm(_Plan([np.zeros((3, 3))])).any()  # no outline: nothing held back
    K = Intrinsics(500.0, 500.0, 99.5, 99.5, (), 200, 200)
    mask = np.zeros((200, 200), bool)
    mask[50:150, 50:150] = True
    d = inside_distance_mm(mask, 10.0, K)  # 1 px = 0.02 mm at 10 mm
    assert d[100, 100] == pytest.approx(50 * 0.02, abs=0.021) and d[0, 0] == 0 and d[50, 100] == pytest.approx(0.02)


def test_look_position_centres_the_sfe_on_the_plan():
    world_from_tool = look_at([0.0, 0.0, 20.0], [0.0, 0.0, 0.0])  # the tool pointing straight down
    tool_from_sfe = rigid_transform(translation=(0.0, -2.2, -1.0))
    K = Intrinsics(520.0, 520.0, 299.5, 299.5, (), 600, 600)
    pts = np.array([[-3.0, -2.0, -6.0], [-1.0, -2.0, -6.0], [-2.0, -1.0, -6.0], [-2.0, -3.0, -6.0]])
    tip, d = look_position(pts, world_from_tool, tool_from_sfe, K)
    sfe = rigid_transform(world_from_tool[:3, :3], tip) @ tool_from_sfe
    ray = sfe[:3, 2]
    centre = pts.mean(axis=0)
    assert np.linalg.norm(np.cross(centre - sfe[:3, 3], ray)) < 1e-9  # the optical axis through the centre
    assert np.dot(centre - sfe[:3, 3], ray) == pytest.approx(d)
    uv = project_points(pts, sfe, K, distort=False)
    assert np.all(np.abs(uv - 299.5) < 0.5 * 300)  # the plan, with its margin, within half the field


# ---------------------------------------------------------------- execution


class _Plan:
    def __init__(self, segments):
        self.segments = segments
        self.plane = None


def test_execute_plan_logs_every_via_point_and_can_be_cancelled(world, tracker):
    seg = np.array([[0.0, 0.0, -6.0], [1.0, 0.0, -6.0], [2.0, 0.0, -5.9], [3.0, 0.0, -5.8]])
    plan = _Plan([seg + [0, 0, 3.0], seg + [0, 2.0, 3.0]])
    seen = []
    stopper = threading.Event()

    def on_via_point(vp):
        seen.append(vp)
        if len(seen) == 2:
            stopper.set()  # as a halt from another thread would

    ex = execute_plan(world.robot, tracker, plan, lift_mm=0.0, truth=lambda: world.robot.true_tip_pose()[:3, 3],
                      on_via_point=on_via_point, cancel=stopper)
    assert ex.reason is ExecutionReason.STOPPED and ex.reason == "stopped" and len(ex.via_points) == 2
    assert ex.detail == "" and ex.why == "stopped"
    assert ex.via_points[0].reached and ex.via_points[0].true is not None
    assert ex.true_path_rms_mm < 0.6 and ex.path_rms_mm < 0.6
    full = execute_plan(world.robot, tracker, _Plan([seg[:2] + [0, 0, 3.0]]), lift_mm=0.0,
                        truth=lambda: world.robot.true_tip_pose()[:3, 3])
    assert full.completed and len(full.via_points) == 2 and full.time_s > 0
    with pytest.raises(ValueError, match="segment"):
        execute_plan(world.robot, tracker, _Plan([]))


def test_spots_are_held_to_the_tighter_spot_threshold():
    rng = np.random.default_rng(1)
    spots = [np.array([[x, y, -6.0 + 0.02 * (x * x + y * y)]]) for x, y in rng.uniform(-8, 8, (8, 2))]
    path = np.array([[0.0, 0.0, -6.0], [1.0, 0.0, -6.0], [2.0, 0.0, -5.9]])

    def tracked_errors(ex):
        return np.array([np.linalg.norm(np.subtract(v.tracked, v.target)) for v in ex.via_points])

    with World(seed=0) as world:  # its own bench: the module's world keeps the pose the other tests expect
        tracker = world.stereo_tracker()
        truth = lambda: world.robot.true_tip_pose()[:3, 3]  # noqa: E731
        loose = tracked_errors(execute_plan(world.robot, tracker, _Plan(spots), lift_mm=0.0, spot_tol_mm=0.5,
                                            aim_mm=None, truth=truth))
        assert loose.max() > 0.3  # the thesis' 0.5 mm sphere accepts spots well off (this test can fail)
        ex = execute_plan(world.robot, tracker, _Plan(spots + [path]), lift_mm=0.0, truth=truth)  # default 0.2 mm
        err = tracked_errors(ex)
        assert err[:8].max() <= 0.2 and sum(v.corrections for v in ex.via_points[:8]) >= 1
        assert err[8:].max() <= 0.5  # a path's via-points keep tol_mm
        with pytest.raises(ValueError, match="spot_tol_mm"):
            execute_plan(world.robot, tracker, _Plan(spots), spot_tol_mm=0.0)


def test_fit_rigid_recovers_a_transform():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(5, 3))
    R = rotation_about([1.0, 2.0, 0.5], 0.7)
    T, rms = fit_rigid(a, a @ R.T + [1.0, -2.0, 3.0])
    np.testing.assert_allclose(T[:3, :3], R, atol=1e-12)
    assert rms < 1e-12


def test_sfe_correction_pulls_an_outside_via_point_to_the_dot_and_leaves_the_rest(world, tracker):
    ph = world.phantom
    xs = np.array([-4.0, -2.0, 0.0])  # the dot (centre (-4, -2), radius 3.175) out to 0.8 mm past its edge
    seg = np.column_stack([xs, np.full(3, -2.0), ph.height(xs, np.full(3, -2.0))])
    plan = _Plan([seg])
    plan.plane = Plane.from_point_normal(seg[0], [0.0, 0.0, 1.0])
    ex = execute_plan(world.robot, tracker, plan, sfe=world, truth=lambda: world.robot.true_tip_pose()[:3, 3])
    assert ex.completed and ex.corrected == 1 and len(ex.looks) == 1
    look = ex.looks[0]
    assert look["seen"].sum() > 10_000 and look["distance_mm"] > 4.0
    targets = np.array([v.target for v in ex.via_points])
    np.testing.assert_allclose(targets[:2], np.array([v.planned for v in ex.via_points])[:2])  # on the tumor: kept
    moved = targets[2]
    assert -4.0 < moved[0] < -0.4 and abs(moved[1] + 2.0) < 0.5  # pulled back towards the dot
    assert moved[2] == pytest.approx(ph.height(moved[0], moved[1]) + 0.5, abs=0.1)  # still 0.5 mm above the wall
    # onto the edge of the tumor the SFE saw: on it, and just past it off it
    frame = look["frame"]
    u, v = project_points((moved - [0, 0, 0.5])[None], frame.world_from_camera, frame.intrinsics, distort=False)[0]
    centre = project_points(seg[:1], frame.world_from_camera, frame.intrinsics, distort=False)[0]
    step = np.array([u, v]) - centre
    out = np.round(np.array([u, v]) + 4 * step / np.linalg.norm(step)).astype(int)
    assert look["mask"][int(round(v)), int(round(u))] and not look["mask"][out[1], out[0]]


def test_a_track_started_at_rest_averages_like_the_mean():
    # a still marker measured 6 times: with the velocity known to be zero the filter is as good as
    # the plain mean (std sigma / sqrt(6)); with an unknown velocity it extrapolates the noise
    rng = np.random.default_rng(0)
    at_rest, unknown = [], []
    for _ in range(400):
        a, b = KalmanFilter(initial_velocity_var=1e-4), KalmanFilter()
        for m in 5.0 + rng.normal(0.0, 0.3, (6, 2)):
            for kf in (a, b):
                kf.predict()
                kf.update(m)
        at_rest.append(a.position - 5.0)
        unknown.append(b.position - 5.0)
    assert np.std(at_rest) == pytest.approx(0.3 / np.sqrt(6), rel=0.1)
    assert np.std(unknown) > 1.5 * np.std(at_rest)



def test_open_loop_on_a_perfect_robot_is_the_plan_as_planned():
    seg = np.array([[0.0, 0.0, -4.0], [1.0, 0.0, -4.0], [2.0, 0.5, -4.0]])
    plan = _Plan([seg, seg + [0, 2.0, 0]])
    with World(seed=0, error_model=None) as w:
        ex = execute_open_loop(w.robot, plan, truth=lambda: w.robot.true_tip_pose()[:3, 3])
    assert ex.completed and len(ex.via_points) == 6 and ex.true_path_rms_mm < 1e-6
    np.testing.assert_allclose(ex.via_points[-1].true, seg[-1] + [0, 2.0, 0.5], atol=1e-6)  # 0.5 mm above the wall
    assert np.isnan(ex.path_rms_mm)  # nothing tracked it
    with pytest.raises(ValueError, match="segment"):
        execute_open_loop(w.robot, _Plan([]))


def test_sfe_correction_farther_than_max_correction_mm_is_not_made():
    # a via-point 0.8 mm past the dot's edge is pulled about 0.8 mm back onto it (the test
    # above); with the bound below that, the correction is not made but counted, and the
    # via-point stays as planned (a fresh world: the test above ablated this path)
    with World(seed=0) as world:
        tracker = world.stereo_tracker()
        ph = world.phantom
        xs = np.array([-4.0, -2.0, 0.0])
        seg = np.column_stack([xs, np.full(3, -2.0), ph.height(xs, np.full(3, -2.0))])
        plan = _Plan([seg])
        plan.plane = Plane.from_point_normal(seg[0], [0.0, 0.0, 1.0])
        ex = execute_plan(world.robot, tracker, plan, sfe=world, max_correction_mm=0.3)
        assert ex.completed and ex.corrected == 0 and ex.rejected == 1
        np.testing.assert_allclose([v.target for v in ex.via_points], [v.planned for v in ex.via_points])
        with pytest.raises(ValueError, match="max_correction_mm"):
            execute_plan(world.robot, tracker, plan, sfe=world, max_correction_mm=0.0)


def test_open_loop_follows_the_plans_clearance_above_the_working_height():
    seg = np.array([[0.0, 0.0, -4.0], [1.0, 0.0, -4.0], [2.0, 0.5, -4.0]])
    plan = _Plan([seg])
    plan.clearance_mm = [np.array([0.0, 0.1, 0.3])]
    with World(seed=0, error_model=None) as w:
        ex = execute_open_loop(w.robot, plan, truth=lambda: w.robot.true_tip_pose()[:3, 3])
        heights = [v.true[2] - p[2] for v, p in zip(ex.via_points, seg)]
        assert heights == pytest.approx([0.5, 0.6, 0.8], abs=1e-6)
        plan.clearance_mm = [np.array([0.1])]
        with pytest.raises(ValueError, match=r"clearance_mm\[0\] must have one value per via-point \(3\)"):
            execute_open_loop(w.robot, plan)


def test_the_compiled_dominance_is_numpys():
    """detect_markers' one compiled pass gives the dominance and the mask of the numpy expressions."""
    from toolkit.control.markers import _mk_dominance

    rng = np.random.default_rng(5)
    img = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    img[5:15, 5:15] = (20, 40, 230)  # a blue marker's pixels
    for c in range(3):
        others = [k for k in range(3) if k != c]
        ch = img[..., c].astype(np.int16)
        dominance = ch - np.maximum(img[..., others[0]], img[..., others[1]]).astype(np.int16)
        dom, mask = _mk_dominance(img, c, 40.0, 60.0)
        np.testing.assert_array_equal(dom, dominance.astype(np.float32))
        np.testing.assert_array_equal(mask, ((dominance > 40.0) & (ch > 60.0)).astype(np.uint8))
    assert mask.dtype == np.uint8 and _mk_dominance(img, 2, 40.0, 60.0)[1][5:15, 5:15].all()


# ---------------------------------------------------------------- following the tissue


def _square(shape=(80, 80), rows=(30, 50), cols=(30, 50)):
    m = np.zeros(shape, bool)
    m[rows[0]:rows[1], cols[0]:cols[1]] = True
    return m


SQUARE = [[30, 30], [49, 30], [49, 49], [30, 49]]  # the outline of _square() as planned


def test_register_outline_finds_the_shift_and_the_size_by_hand():
    # the tumor seen 5 px right and 3 px down, and 2 px larger on every side
    seen = _square(rows=(31, 55), cols=(33, 57))
    fit = register_outline(seen, SQUARE, max_shift_px=10)
    assert fit.shift_px.tolist() == [5.0, 3.0]
    assert fit.offset_px == pytest.approx(2.0, abs=1.0) and fit.coverage == 1.0 and fit.rms_px < 1.0
    # without the size, as known, the shift alone would be biased; given, it is found again
    fit = register_outline(seen, SQUARE, max_shift_px=10, offset_px=2.0)
    assert fit.shift_px.tolist() == [5.0, 3.0]


def test_register_outline_ignores_the_burn_another_residue_and_the_field_rim():
    seen = _square(rows=(30, 50), cols=(34, 54))  # 4 px right
    # the left half was ablated: its edge is the burn's, excluded; the right edge alone, with
    # the size known, still gives the shift
    seen_left = seen.copy()
    seen_left[:, :44] = False  # its edge at column 44 is the burn's, inside the old outline
    burnt = np.zeros_like(seen)
    burnt[:, :47] = True  # where the tool was, a little wider
    biased = register_outline(seen_left, SQUARE, max_shift_px=10, offset_px=0.0)  # the burn's edge counted
    assert abs(biased.shift_px[0] - 4.0) >= 1.0 or biased.rms_px > 3.0
    fit = register_outline(seen_left, SQUARE, max_shift_px=10, exclude=burnt, offset_px=0.0)
    assert fit.shift_px[0] == pytest.approx(4.0, abs=1.0) and fit.coverage < 0.6
    # another residue far outside the reach is not this outline's edge
    other = seen.copy()
    other[0:10, 0:60] = True
    assert register_outline(other, SQUARE, max_shift_px=10).shift_px.tolist() == [4.0, 0.0]
    # the field of view's rim is not an edge: a tumor cut by it gives no pull
    field = np.zeros_like(seen)
    field[:, :52] = True
    fit = register_outline(seen & field, SQUARE, max_shift_px=10, field=field, offset_px=0.0)
    assert fit.shift_px.tolist() == [4.0, 0.0]


def test_register_outline_says_nothing_from_too_little_edge_and_refuses_bad_input():
    seen = np.zeros((80, 80), bool)
    seen[30:33, 30:33] = True
    assert register_outline(seen, SQUARE, max_shift_px=10) is None  # 12 edge pixels of a 76 px outline
    assert register_outline(np.zeros((80, 80), bool), SQUARE, max_shift_px=10) is None
    with pytest.raises(ValueError, match="seen must be an"):
        register_outline(np.zeros(80, bool), SQUARE, max_shift_px=10)
    with pytest.raises(ValueError, match="outline_uv must be three or more finite"):
        register_outline(_square(), [[0, 0], [1, 1]], max_shift_px=10)
    with pytest.raises(ValueError, match="max_shift_px must be >= 0"):
        register_outline(_square(), SQUARE, max_shift_px=-1)
    with pytest.raises(ValueError, match="cap_px"):
        register_outline(_square(), SQUARE, max_shift_px=10, cap_px=0)
    with pytest.raises(ValueError, match="min_coverage must be in"):
        register_outline(_square(), SQUARE, max_shift_px=10, min_coverage=1.5)
    with pytest.raises(ValueError, match="offset_px"):
        register_outline(_square(), SQUARE, max_shift_px=10, offset_px=float("nan"))


def _ring_plan(world, centre, radius_mm, tumor_radius_mm):
    """A contour ring ``radius_mm`` around ``centre`` on the wall, planned for a round tumor."""
    ph = world.phantom
    a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    xy = np.asarray(centre, float) + radius_mm * np.column_stack([np.cos(a), np.sin(a)])
    ring = np.column_stack([xy, ph.height(xy[:, 0], xy[:, 1])])
    plan = _Plan([ring, np.array([[centre[0], centre[1], float(ph.height(*centre))]])])
    plan.plane = Plane.from_point_normal([centre[0], centre[1], float(ph.height(*centre))], [0.0, 0.0, 1.0])
    b = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    plan.outline = tumor_radius_mm * np.column_stack([np.cos(b), np.sin(b)])
    plan.tool_radius = 1.5
    return plan


def _drifted_dot_ring(world, drifting_s):
    """The tracker, and a ring on the default dot reaching 0.4 mm past its edge with the 1.5 mm
    tool, on ``world`` whose tissue has drifted for ``drifting_s`` since the plan."""
    world.drift_from_s = world.robot.time - drifting_s
    return world.stereo_tracker(), _ring_plan(world, (-4.0, -2.0), 3.175 + 0.4 - 1.5, 3.175)


@pytest.mark.parametrize("follow", [True, False])
def test_a_ring_follows_a_drifted_tumor_and_clears_it_only_when_it_follows(follow):
    # the default dot (centre (-4, -2), radius 3.175 mm) has drifted 0.6 mm along +x since the
    # plan, and keeps drifting at 0.3 mm/min; the ring (and a spot at the centre) reaches 0.4 mm
    # past its planned edge with the 1.5 mm tool, so the 0.6 mm the tumor moved leaves a sliver
    # on the +x side unless the whole ring follows the tissue
    with World(seed=0, tissue_drift_mm_per_min=(0.3, 0.0)) as world:
        tracker, plan = _drifted_dot_ring(world, 120.0)
        ex = execute_plan(world.robot, tracker, plan, sfe=world, follow_tissue=follow,
                          truth=lambda: world.robot.true_tip_pose()[:3, 3])
        assert ex.completed
        left = world.tissue.outcome().residual_tumor_mm2[1]
        shift = np.median(np.array([v.target for v in ex.via_points]) - [v.planned for v in ex.via_points], axis=0)
        if follow:
            look = ex.looks[0]
            drift = world.tissue_offset_at(look["frame"].timestamp)
            np.testing.assert_allclose(look["shift_mm"][:2], drift[:2], atol=0.15)  # measured, from the SFE alone
            assert ex.followed == 1 and shift[0] == pytest.approx(drift[0], abs=0.15)
            assert left < 0.05
        else:
            assert "shift_mm" not in ex.looks[0] and ex.followed == 0 and abs(shift[0]) < 0.1
            assert left > 0.3


@pytest.mark.parametrize("carried", [True, False])
def test_a_plan_starts_from_the_tissue_shift_another_plan_measured(carried):
    # a tumor too faint for the look frames to fit its edge (the segmentation sees nothing)
    # cannot be followed: the plan starts from the shift the round's last plan measured, or the
    # ring lands where the scan saw the tumor, 0.6 mm from where the tissue has taken it
    with World(seed=0, tissue_drift_mm_per_min=(0.1, 0.0)) as world:
        tracker, plan = _drifted_dot_ring(world, 360.0)
        start = world.tissue_offset_at(world.robot.time)
        assert start[0] == pytest.approx(0.6, abs=0.01)
        ex = execute_plan(world.robot, tracker, plan, sfe=world, follow_tissue=True,
                          segment_fluorescence=lambda image: np.zeros(image.shape[:2], bool),
                          tissue_shift_mm=start if carried else None,
                          truth=lambda: world.robot.true_tip_pose()[:3, 3])
        assert ex.completed and ex.followed == 0  # nothing of the tumor's edge was seen
        left = world.tissue.outcome().residual_tumor_mm2[1]
        moved = np.median(np.array([v.true for v in ex.via_points]) - [v.planned for v in ex.via_points], axis=0)
        if carried:
            np.testing.assert_allclose(ex.tissue_shift_mm, start)  # kept: no look was believed
            assert moved[0] == pytest.approx(start[0], abs=0.2) and left < 0.05
        else:
            assert ex.tissue_shift_mm == (0.0, 0.0, 0.0) and abs(moved[0]) < 0.2 and left > 0.3


def test_a_carried_tissue_shift_is_checked():
    with World(seed=0) as world:
        tracker = world.stereo_tracker()
        plan = _ring_plan(world, (-4.0, -2.0), 2.0, 3.175)
        with pytest.raises(ValueError, match=r"tissue_shift_mm must be a finite \(3,\) shift"):
            execute_plan(world.robot, tracker, plan, sfe=world, tissue_shift_mm=(0.1, 0.2))
        with pytest.raises(ValueError, match="tissue_shift_mm must be within max_correction_mm"):
            execute_plan(world.robot, tracker, plan, sfe=world, tissue_shift_mm=(2.0, 0.0, 0.0))
        # without following the tissue, a carried shift is not used
        ex = execute_plan(world.robot, tracker, plan, sfe=world, follow_tissue=False, tissue_shift_mm=(1.0, 0.0, 0.0))
        assert ex.tissue_shift_mm == (0.0, 0.0, 0.0)
