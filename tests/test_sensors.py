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
    assert np.all(np.diff(stamps) > 0) and all(0 <= s < 0.02 for _, _, s in seen)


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
