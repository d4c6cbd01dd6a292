"""toolkit.sensors: the real devices' code, fed from files the simulator renders (issue 28).

The recordings go through OpenCV's own back-ends (its image-sequence reader and FFMPEG), so
these tests run the code a lab runs with its cameras; only the source differs.
"""

import time

import cv2
import numpy as np
import pytest

from toolkit.sensors import CameraError, StereoPair, VideoStereo, load_image, load_images
from toolkit.sim import World


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """Six stereo pairs of the simulated bench, the tool at a known place in each, written as a
    lab's recorder would: PNG sequences, BGR on disk."""
    d = tmp_path_factory.mktemp("rec")
    world = World(seed=0, error_model=None)
    tracker = world.stereo_tracker()
    pairs, tips = [], []
    for k in range(6):
        world.robot.move_to((1.5 * k - 4.0, 2.0 - 0.5 * k, -6.0))
        left, right = world.stereo.render_pair(k)
        pairs.append((left, right))
        tips.append(world.robot.true_tip_pose()[:3, 3].copy())
    for side, i in (("left", 0), ("right", 1)):
        (d / side).mkdir()
        for k, pair in enumerate(pairs):
            cv2.imwrite(str(d / side / f"frame_{k:04d}.png"), pair[i][..., ::-1])
    yield d, pairs, np.array(tips), tracker
    world.close()


def _index(pairs, image, side):
    hits = [k for k, p in enumerate(pairs) if np.array_equal(p[side], image)]
    assert len(hits) == 1, "each replayed image is exactly one rendered image"
    return hits[0]


def test_an_image_sequence_replays_in_rgb_in_step_and_in_order(recording):
    d, pairs, _, _ = recording
    seen = []
    with VideoStereo(str(d / "left" / "frame_%04d.png"), str(d / "right" / "frame_%04d.png"), fps=50) as cams:
        assert cams.fps == 50
        while True:
            try:
                pair = cams.capture()
            except CameraError as exc:
                assert "recording ended after 6 frames" in str(exc) and "left camera" in str(exc)
                break
            assert isinstance(pair, StereoPair) and pair.left.dtype == np.uint8
            k = _index(pairs, pair.left, 0)
            assert np.array_equal(pair.right, pairs[k][1])  # the pair is one instant of both cameras
            seen.append((k, pair.timestamp, pair.skew_s))
    ks = [k for k, _, _ in seen]
    assert ks == sorted(set(ks)) and len(ks) >= 3  # newer each time (a slow reader may skip, never repeat)
    stamps = [t for _, t, _ in seen]
    # each pair's skew (how far apart its two grabs were) is reported; its size is the machine's
    # load, not the code's (20 ms was exceeded on a loaded 2-core machine), so no bound on it here
    assert np.all(np.diff(stamps) > 0) and all(np.isfinite(s) and s >= 0 for _, _, s in seen)


def test_replayed_pairs_track_the_tool_where_the_simulator_put_it(recording):
    """The same recording, through VideoStereo into the bench's own StereoTracker."""
    d, pairs, tips, tracker = recording
    tracker.reset()
    with VideoStereo(str(d / "left" / "frame_%04d.png"), str(d / "right" / "frame_%04d.png"), fps=10) as cams:
        errors = []
        for _ in range(3):
            pair = cams.capture()
            k = _index(pairs, pair.left, 0)
            left, right = pair  # WebcamFrames stamped with the pair's time
            assert left.timestamp == right.timestamp == pair.timestamp
            tracker.reset()
            pose = tracker.update(left, right)
            assert pose is not None and pose.timestamp == pytest.approx(pair.timestamp)
            errors.append(np.linalg.norm(np.asarray(pose.world_from_tool)[:3, 3] - tips[k]))
    assert max(errors) < 1.0, errors  # the bench's tracker is good to about a millimetre


def test_a_video_file_replays_through_ffmpeg(tmp_path, recording):
    _, pairs, _, _ = recording
    h, w = pairs[0][0].shape[:2]
    paths = []
    for side in (0, 1):
        path = tmp_path / f"{('left', 'right')[side]}.avi"
        out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 25.0, (w, h))
        assert out.isOpened()
        for p in pairs:
            out.write(np.ascontiguousarray(p[side][..., ::-1]))
        out.release()
        paths.append(path)
    with VideoStereo(paths[0], paths[1], size=(w, h)) as cams:
        assert cams.fps == pytest.approx(25.0)  # the file's own rate
        for _ in range(2):
            pair = cams.capture()  # FFV1 is lossless: the very frames, in RGB, in step
            k = _index(pairs, pair.left, 0)
            assert np.array_equal(pair.right, pairs[k][1])
    frames = load_images(paths[0])
    assert len(frames) == 6 and frames[0].shape == (h, w, 3)


def test_missing_wrong_and_stopped_cameras_say_which_and_why(tmp_path, recording):
    d, pairs, _, _ = recording
    left = str(d / "left" / "frame_%04d.png")
    with pytest.raises(CameraError, match="right camera: no image sequence"):
        VideoStereo(left, str(tmp_path / "none_%04d.png"))
    with pytest.raises(CameraError, match="left camera: no such video file"):
        VideoStereo(tmp_path / "nope.mp4", left)
    with pytest.raises(TypeError, match="left must be a device index"):
        VideoStereo(1.5, left)
    with pytest.raises(ValueError, match="fps"):
        VideoStereo(left, left, fps=0)
    with pytest.raises(TypeError, match="size"):
        VideoStereo(left, left, size=5)
    h, w = pairs[0][0].shape[:2]
    with VideoStereo(left, left, size=(w + 2, h)) as cams:  # a calibration holds for one resolution
        with pytest.raises(CameraError, match=f"delivers {w}x{h} frames, size asks {w + 2}x{h}"):
            cams.capture()
    with VideoStereo(left, left, fps=200, timeout_s=0.5) as cams:
        t0 = time.monotonic()
        with pytest.raises(CameraError, match="recording ended"):
            for _ in range(20):
                cams.capture()
        assert time.monotonic() - t0 < 5.0


def test_images_load_in_rgb_at_their_depth_with_pages(tmp_path):
    rgb = np.zeros((5, 7, 3), np.uint8)
    rgb[..., 0], rgb[..., 2] = 210, 30  # red, a little blue
    cv2.imwrite(str(tmp_path / "a.png"), rgb[..., ::-1])
    cv2.imwrite(str(tmp_path / "b.jpg"), rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 100])
    deep = (np.arange(5 * 7 * 3, dtype=np.uint16).reshape(5, 7, 3) * 500)
    cv2.imwrite(str(tmp_path / "c.tif"), deep[..., ::-1])
    cv2.imwritemulti(str(tmp_path / "d.tiff"), [rgb[..., ::-1], np.zeros_like(rgb), deep[..., ::-1]])
    a = load_image(tmp_path / "a.png")
    assert a.dtype == np.uint8 and a[0, 0].tolist() == [210, 0, 30]
    assert np.abs(load_image(tmp_path / "b.jpg").astype(int) - rgb).max() <= 2
    c = load_image(tmp_path / "c.tif")
    assert c.dtype == np.uint16 and np.array_equal(c, deep)  # 16 bit kept, channels in RGB
    pages = load_images(tmp_path / "d.tiff")
    assert len(pages) == 3 and np.array_equal(pages[0], rgb) and np.array_equal(pages[2], deep)
    assert np.array_equal(load_image(tmp_path / "d.tiff", page=2), deep)
    assert len(load_images(str(tmp_path / "*.png"))) == 1 and len(load_images(tmp_path)) == 1 + 1 + 1 + 3
    with pytest.raises(ValueError, match="page must be below 3"):
        load_image(tmp_path / "d.tiff", page=3)
    with pytest.raises(FileNotFoundError, match="no such file"):
        load_image(tmp_path / "missing.png")
    with pytest.raises(FileNotFoundError, match="no image or video matches"):
        load_images(str(tmp_path / "*.bmp"))
    (tmp_path / "junk.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="cannot decode"):
        load_image(tmp_path / "junk.png")
    with pytest.raises(TypeError, match="path must be a file path"):
        load_image(3)


# ---------------------------------------------------------------- calibration from files

from toolkit.geometry import Intrinsics, rigid_transform  # noqa: E402
from toolkit.sensors import Charuco, Chessboard, calibrate_stereo_from_files  # noqa: E402
from toolkit.sim.chessboard import Chessboard as PrintedChessboard  # noqa: E402
from toolkit.sim.chessboard import (board_poses, distorted_rays, render_chessboard, render_printed_board,  # noqa: E402
                                    write_stereo_board_views)

W, H = 640, 480
KL = Intrinsics(820.0, 818.0, 323.5, 241.2, (-0.11, 0.06, 0.001, -0.0008), W, H)
KR = Intrinsics(812.0, 811.0, 316.0, 244.5, (-0.09, 0.04, -0.0005, 0.0006), W, H)


def _rig():
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec([0.0, np.radians(9.0), 0.0]).as_matrix()  # turned in, towards the left camera
    right_from_left = rigid_transform(R, -R @ np.array([60.0, 0.0, 0.0]))  # the right camera 60 mm to the right
    return right_from_left, [np.eye(4), np.linalg.inv(right_from_left)], [distorted_rays(K, W, H) for K in (KL, KR)]


def _write_views(folder, board, n, *, seed=2, deep=(), **how):
    """Both cameras' views of ``board`` at ``n`` random poses (the cameras are KL and KR, with
    their distortion), written as PNG, or 16-bit TIFF for the pairs in ``deep``."""
    return write_stereo_board_views(folder, board, KL, KR, _rig()[0], n, seed=seed, deep=deep, **how)


def test_rendered_boards_match_opencvs_projection():
    """The stand-in's views are checked against OpenCV's own model: the corners a detector finds
    are where cv2.projectPoints puts the board's corners through the distorted camera."""
    board = Charuco((7, 5), 20.0, 15.0)
    _, world_from, rays = _rig()
    T = board_poses(1, distance_mm=330, spread_mm=20, tilt_rad=0.3, seed=0)[0] @ rigid_transform(
        np.eye(3), [-70.0, -50.0, 0.0])
    tex = board.image(8.0)
    img = render_printed_board(tex, 8.0, T, world_from[1], KR, rays=rays[1])
    ids, px, obj = board.detect(img)
    X = obj @ T[:3, :3].T + T[:3, 3]
    Xr = X @ np.linalg.inv(world_from[1])[:3, :3].T + np.linalg.inv(world_from[1])[:3, 3]
    uv, _ = cv2.projectPoints(Xr, np.zeros(3), np.zeros(3), KR.matrix, KR.dist_coeffs)
    err = np.linalg.norm(uv.reshape(-1, 2) - px, axis=1)
    assert len(ids) >= 16 and err.max() < 0.4 and abs(np.mean(uv.reshape(-1, 2) - px)) < 0.05


def test_charuco_calibration_from_files_recovers_the_cameras_and_reports(tmp_path):
    board = Charuco((9, 7), 16.0, 12.0)  # benchmarks/calibration.py's board and poses
    lefts, rights = _write_views(tmp_path, board, 30, deep=(3, 7), tilt_rad=0.6, spread_mm=60.0, distance_mm=300.0)
    # three pairs that must be rejected, each for its own reason
    (tmp_path / "L_90.png").write_bytes(b"not an image")
    cv2.imwrite(str(tmp_path / "R_90.png"), np.zeros((H, W), np.uint8))
    cv2.imwrite(str(tmp_path / "L_91.png"), np.full((H, W), 128, np.uint8))
    cv2.imwrite(str(tmp_path / "R_91.png"), np.full((H, W), 128, np.uint8))
    cv2.imwrite(str(tmp_path / "L_92.png"), np.zeros((H // 2, W // 2), np.uint8))
    cv2.imwrite(str(tmp_path / "R_92.png"), np.zeros((H // 2, W // 2), np.uint8))
    cal = calibrate_stereo_from_files(lefts + [tmp_path / f"L_9{k}.png" for k in range(3)],
                                      rights + [tmp_path / f"R_9{k}.png" for k in range(3)], board)
    why = {i: w for i, _, _, w in cal.rejected}
    assert "unreadable" in why[30] and "corners found" in why[31] and "320x240, the others 640x480" in why[32]
    assert cal.n_views + len(cal.rejected) == 33 and cal.n_views >= 25
    assert len(cal.per_view_px) == cal.n_views and cal.rms_px < 0.3
    for K, truth in ((cal.left, KL), (cal.right, KR)):  # the goal
        assert abs(K.fx / truth.fx - 1) < 0.005 and abs(K.fy / truth.fy - 1) < 0.005
        assert abs(K.cx - truth.cx) < 1.0 and abs(K.cy - truth.cy) < 1.0, (K, truth)
        assert K.rms_px is not None and K.rms_px < 0.3, K
    assert abs(cal.baseline_mm - 60.0) < 0.3
    kept = {f for pair in cal.views for f in pair}
    assert str(lefts[3]) in kept  # a 16-bit TIFF pair counts like the others


def test_chessboard_calibration_from_glob_patterns(tmp_path):
    board = Chessboard((8, 5), 15.0)
    _write_views(tmp_path, board, 12, seed=5)
    cal = calibrate_stereo_from_files(str(tmp_path / "L_*.png"), str(tmp_path / "R_*.png"), board)
    assert cal.n_views >= 10 and cal.rms_px < 0.3
    assert abs(cal.left.fx / KL.fx - 1) < 0.01 and abs(cal.baseline_mm - 60.0) < 0.6


def test_a_calibration_saves_everything_it_knows():
    board = Charuco((7, 5), 20.0, 15.0)
    import tempfile
    from pathlib import Path

    d = Path(tempfile.mkdtemp())
    lefts, rights = _write_views(d, board, 8, seed=3)
    cal = calibrate_stereo_from_files(lefts, rights, board).registered(rigid_transform(np.eye(3), [1.0, 2.0, 3.0]))
    from toolkit.control import StereoCalibration

    back = StereoCalibration.from_dict(cal.to_dict())
    assert np.allclose(back.world_from_stereo, cal.world_from_stereo) and back.per_view_px == cal.per_view_px
    assert back.rejected == cal.rejected and back.views == cal.views and back.left.rms_px == cal.left.rms_px


def test_calibration_inputs_are_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match="marker_mm must be smaller"):
        Charuco((7, 5), 20.0, 25.0)
    with pytest.raises(ValueError, match="dictionary must be one of"):
        Charuco((7, 5), 20.0, 15.0, dictionary="DICT_NOPE")
    with pytest.raises(ValueError, match="has 50 markers"):
        Charuco((15, 11), 20.0, 15.0, dictionary="DICT_4X4_50")
    with pytest.raises(ValueError, match="inner_corners must be two whole numbers"):
        Chessboard((8.5, 5), 15.0)
    with pytest.raises(TypeError, match="board must be a Chessboard or a Charuco"):
        calibrate_stereo_from_files([], [], board=(8, 5))
    with pytest.raises(FileNotFoundError, match="left: no file matches"):
        calibrate_stereo_from_files(str(tmp_path / "L_*.png"), str(tmp_path / "R_*.png"), Chessboard((8, 5), 15))
    for k in range(3):
        cv2.imwrite(str(tmp_path / f"L_{k}.png"), np.full((H, W), 128, np.uint8))
        cv2.imwrite(str(tmp_path / f"R_{k}.png"), np.full((H, W), 128, np.uint8))
    with pytest.raises(ValueError, match="left and right must pair up"):
        calibrate_stereo_from_files(str(tmp_path / "L_*.png"), [tmp_path / "R_0.png"], Chessboard((8, 5), 15))
    with pytest.raises(ValueError, match=r"usable in 0 of 3 image pairs, need 3 \(pair 0: the 8x5 chessboard was not"):
        calibrate_stereo_from_files(str(tmp_path / "L_*.png"), str(tmp_path / "R_*.png"), Chessboard((8, 5), 15))


def test_calibrate_camera_keeps_its_rms_and_takes_16_bit_views():
    from toolkit.imaging import calibrate_camera

    board = PrintedChessboard(squares=(9, 6), square_mm=15.0)
    poses = board_poses(8, distance_mm=330, spread_mm=40, tilt_rad=0.6, seed=1, facing_camera=True)
    centre = rigid_transform(np.eye(3), [-67.5, -45.0, 0.0])
    rays = distorted_rays(KL, W, H)
    views = [render_chessboard(board, T @ centre, np.eye(4), KL, rays=rays, supersample=2) for T in poses]
    K8 = calibrate_camera(views, board.pattern_size, 15.0)
    K16 = calibrate_camera([v.astype(np.uint16) * 16 + 100 for v in views], board.pattern_size, 15.0)
    assert 0 < K8.rms_px < 0.3 and 0 < K16.rms_px < 0.3 and abs(K16.fx / KL.fx - 1) < 0.01
    with pytest.raises(ValueError, match="RGBA: drop the alpha channel"):
        calibrate_camera([np.zeros((H, W, 4), np.uint8)] * 3, board.pattern_size, 15.0)


# ---------------------------------------------------------------- SFE recordings

from toolkit.imaging import SfeCalibration  # noqa: E402
from toolkit.sensors import SfeSource, load_scan  # noqa: E402


@pytest.fixture(scope="module")
def sfe_recording(tmp_path_factory):
    """A raw 3x3 raster scan of the bench written as a lab's recorder would: raw VGA frames
    (BGR PNG), poses.csv (position and quaternion of the believed poses) and the SFE's
    calibration; beside it the simulator's own ideal frames of the same poses."""
    import json

    from scipy.spatial.transform import Rotation

    d = tmp_path_factory.mktemp("sfe")
    with World(seed=3, error_model=None) as w:
        raw = w.scan(n=3, raw=True)
        ideal = w.scan(n=3)
        o = w.sfe.optics
        cal = SfeCalibration(o.raw_intrinsics, o.rotation_rad, (100, 0), 600, o.fov_radius_px)
        phantom = w.phantom
    rows = ["frame,timestamp,x,y,z,qx,qy,qz,qw"]
    for k, f in enumerate(raw):
        cv2.imwrite(str(d / f"sfe_{k:03d}.png"), f.image[..., ::-1])
        q = Rotation.from_matrix(f.world_from_camera[:3, :3]).as_quat()
        rows.append(",".join(str(v) for v in [k, f.timestamp, *f.world_from_camera[:3, 3], *q]))
    (d / "poses.csv").write_text("\n".join(rows) + "\n")
    (d / "sfe_calibration.json").write_text(json.dumps(cal.to_dict()))
    return d, raw, ideal, phantom


def test_a_recorded_scan_loads_as_the_frames_reconstruct_takes(sfe_recording):
    from toolkit.reconstruction import reconstruct

    d, raw, ideal, phantom = sfe_recording
    frames = load_scan(d)
    assert len(frames) == len(ideal) == 9
    for f, g, r in zip(frames, ideal, raw):
        assert np.allclose(f.world_from_camera, r.world_from_camera, atol=1e-9) and f.timestamp == r.timestamp
        assert f.image.shape == g.image.shape and f.intrinsics == g.intrinsics
        inside = g.image.sum(axis=2) > 0
        assert np.abs(f.image.astype(int) - g.image.astype(int))[inside].mean() < 8  # preprocessed raw = ideal
    r = reconstruct(frames)
    d_mm = phantom.surface_distance(r.points)
    assert len(r.points) > 3000 and np.sqrt(np.mean(d_mm**2)) <= 0.15


def test_sfe_source_replays_and_refuses_bad_recordings(sfe_recording, tmp_path):
    d, raw, _, _ = sfe_recording
    files = sorted(d.glob("sfe_*.png"))
    src = SfeSource(files, poses=d / "poses.csv", calibration=d / "sfe_calibration.json")
    assert len(src) == 9 and src.posed
    first = src.capture(fluorescence=True)
    assert np.allclose(first.world_from_camera, raw[0].world_from_camera)
    for _ in range(8):
        src.capture()
    with pytest.raises(CameraError, match="recording .* has ended"):
        src.capture()
    # frames already preprocessed, 16 bit, no poses: for segmentation
    deep = tmp_path / "deep"
    deep.mkdir()
    ideal = np.full((40, 40, 3), 1000, np.uint16)
    ideal[10:20, 10:20, 0] = 3000  # T/B 3 in red
    cv2.imwrite(str(deep / "a.tif"), ideal[..., ::-1])
    s = SfeSource(deep, intrinsics=Intrinsics(50.0, 50.0, 19.5, 19.5))
    img = s.frame(0).image
    assert not s.posed and img.dtype == np.uint8 and img[15, 15, 0] / img[0, 0, 0] == pytest.approx(3.0, rel=0.02)
    bad = tmp_path / "bad.csv"
    bad.write_text("frame,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,2\n")
    with pytest.raises(ValueError, match="quaternion of norm 2.0000"):
        SfeSource(files[:1], poses=bad, calibration=d / "sfe_calibration.json")
    bad.write_text("frame,x,y\n0,1,2\n")
    with pytest.raises(ValueError, match="needs the columns x, y, z"):
        SfeSource(files[:1], poses=bad, calibration=d / "sfe_calibration.json")
    bad.write_text("frame,x,y,z,qx,qy,qz,qw\n1,0,0,0,0,0,0,1\n")
    with pytest.raises(ValueError, match=r"no row for frame\(s\) \[0\]"):
        SfeSource(files[:1], poses=bad, calibration=d / "sfe_calibration.json")
    with pytest.raises(ValueError, match="exactly one of calibration"):
        SfeSource(files, poses=d / "poses.csv")
    with pytest.raises(ValueError, match="neither frames.json"):
        load_scan(tmp_path)


def test_the_sfe_crop_and_rotation_are_measured_not_typed_in():
    """From a raw frame of the cavity and a raw frame of the reference board (its rows along the
    image's x axis), the crop, the field and the power-up rotation come out as the simulated
    SFE was built; preprocessing with them gives the frame an ideal camera would take."""
    from toolkit.imaging import preprocess_frame
    from toolkit.sensors import sfe_calibration_from_images

    printed = PrintedChessboard(squares=(8, 7), square_mm=0.6)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.diag([1.0, -1.0, -1.0]), [-2.4, 2.1, 9.0]  # facing the SFE, rows along its x
    for seed in (1, 4):
        with World(seed=seed, error_model=None) as w:
            o = w.sfe.optics
            field = w.sfe.capture_raw().image
        board_raw = render_chessboard(printed, T, np.eye(4), o.intrinsics, rays=o.raw_rays, background=0)
        cal = sfe_calibration_from_images(field, board_raw, Chessboard(printed.pattern_size, 0.6), o.raw_intrinsics)
        assert cal.crop_offset == (100, 0) and abs(cal.fov_radius_px - o.fov_radius_px) < 1.5
        assert abs(np.degrees(cal.rotation_rad - o.rotation_rad)) < 0.1, (cal.rotation_rad, o.rotation_rad)
        ideal = render_chessboard(printed, T, np.eye(4), o.intrinsics, background=0)
        back = preprocess_frame(board_raw, calibration=cal)
        assert np.abs(back.astype(int) - ideal.astype(int))[ideal > 0].mean() < 5  # of 255
    from toolkit.sensors import estimate_sfe_rotation

    with pytest.raises(ValueError, match="even number of squares"):
        estimate_sfe_rotation(board_raw, Chessboard((7, 5), 0.6), crop_offset=(100, 0))  # 8x6 squares
    with pytest.raises(ValueError, match="black"):
        sfe_calibration_from_images(np.zeros((600, 800), np.uint8), board_raw, Chessboard((7, 6), 0.6),
                                    o.raw_intrinsics)


# ---------------------------------------------------------------- the lab file

from toolkit.sensors import Lab  # noqa: E402


@pytest.fixture(scope="module")
def lab_inputs(recording, sfe_recording, tmp_path_factory):
    """A lab file for the bench's cameras (replayed from the recording), its SFE (a recorded
    folder), and a plan with its approval."""
    from toolkit.phantom import load_phantom
    from toolkit.planning import plan_residue, save_plans
    from toolkit.robot import Approval, cavity_workspace

    d = tmp_path_factory.mktemp("lab")
    rec, _, _, tracker = recording
    sfe_dir = sfe_recording[0]
    import json

    from toolkit.imaging import SfeCalibration as _Cal

    lab = Lab(tracker.calibration.registered(tracker.world_from_stereo), tracker.adapter,
              cameras=(str(rec / "left" / "frame_%04d.png"), str(rec / "right" / "frame_%04d.png")),
              sfe=_Cal.from_dict(json.loads((sfe_dir / "sfe_calibration.json").read_text())),
              sfe_source=str(sfe_dir), address=("127.0.0.1", 36000),
              workspace=cavity_workspace(load_phantom()), gate_options={"max_speed_mm_s": 4.0})
    lab.save(d / "lab.json")
    phantom = load_phantom()
    r = phantom.residues[0]
    plan = plan_residue(r.contour, np.vstack([r.interior, phantom.sample_surface(5000, seed=0)]),
                        patterns=["zigzag"])[0]
    save_plans({1: [plan]}, d / "plans.json")
    Approval.of(plan, "Dr. Lab").save(d / "approval.json")
    return d, lab


def test_a_lab_file_keeps_everything_and_builds_the_parts(lab_inputs):
    d, lab = lab_inputs
    back = Lab.load(d / "lab.json")
    assert back.cameras == lab.cameras and back.adapter == lab.adapter and back.sfe == lab.sfe
    assert np.allclose(back.stereo.world_from_stereo, lab.stereo.world_from_stereo)
    assert back.workspace == lab.workspace and back.gate().max_speed_mm_s == 4.0
    tracker = back.tracker()
    try:
        pose = tracker.measure()  # the recording through VideoStereo into the lab's tracker
        assert pose is not None and np.isfinite(np.asarray(pose.world_from_tool)).all()
    finally:
        tracker.cameras.close()
    sfe = back.sfe_camera()
    assert len(sfe) == 9 and sfe.capture().image.shape == (600, 600, 3)
    yml = lab.write_opencv_yaml(d / "cameras.yml")
    fs = cv2.FileStorage(str(yml), cv2.FILE_STORAGE_READ)
    assert np.allclose(fs.getNode("left_camera_matrix").mat(), lab.stereo.left.matrix)
    assert np.allclose(fs.getNode("world_from_stereo").mat(), lab.stereo.world_from_stereo)
    assert int(fs.getNode("image_width").real()) == lab.stereo.left.width
    fs.release()


def test_the_cell_command_line_runs_from_a_lab_file(lab_inputs, capsys):
    from toolkit.cell.__main__ import main

    d, lab = lab_inputs
    args = ["--plan", str(d / "plans.json"), "--approval", str(d / "approval.json"), "--log", str(d / "cell.jsonl")]
    code = main(["--lab", str(d / "lab.json"), *args])
    out = capsys.readouterr().out
    assert code == 0 and "dry run" in out and "result: done" in out, out
    # a camera that is not there, a file that is not a lab file: one line each, exit 2
    from dataclasses import replace

    replace(lab, cameras=(str(d / "none_%04d.png"), lab.cameras[1])).save(d / "nocam.json")
    (d / "garbage.json").write_text('{"version": 1, "stereo": {}}')
    for name, says in (("nocam.json", "left camera: no image sequence"), ("garbage.json", "is not a lab file"),
                       ("missing.json", "no lab file")):
        code = main(["--lab", str(d / name), *args])
        err = [ln for ln in capsys.readouterr().err.strip().splitlines() if not ln.startswith("pybullet")]
        assert code == 2 and len(err) == 1 and says in err[0], err
