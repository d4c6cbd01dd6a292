"""Frames and scans on disk."""

import numpy as np
import pytest

from toolkit.frames import Frame, load_frames, save_frames
from toolkit.geometry import Intrinsics, look_at

K = Intrinsics(520.0, 520.0, 299.5, 299.5, (-0.1, 0.01, 0.0, 0.0), width=64, height=48)


def make_frames(n=3):
    rng = np.random.default_rng(0)
    frames = []
    for i in range(n):
        believed = look_at([i * 4.0, 0.0, 12.0], [i * 4.0, 0.0, -6.0])
        true = believed.copy()
        true[:3, 3] += rng.normal(0, 1.0, 3)
        frames.append(Frame(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), believed, K, 0.5 * i, true))
    frames.append(Frame(np.zeros((48, 64), np.uint8), look_at([0, 0, 10], [0, 0, 0]), K, 9.0))
    return frames


def test_scan_round_trip_is_identical(tmp_path):
    frames = make_frames()
    loaded = load_frames(save_frames(frames, tmp_path / "scan"))
    assert len(loaded) == len(frames)
    for a, b in zip(frames, loaded):
        np.testing.assert_array_equal(a.image, b.image)
        np.testing.assert_array_equal(a.world_from_camera, b.world_from_camera)
        assert a.intrinsics == b.intrinsics and a.timestamp == b.timestamp
        if a.true_world_from_camera is None:
            assert b.true_world_from_camera is None
        else:
            np.testing.assert_array_equal(a.true_world_from_camera, b.true_world_from_camera)


def test_pose_error():
    f = make_frames(1)[0]
    assert f.pose_error_mm == pytest.approx(np.linalg.norm(f.true_world_from_camera[:3, 3] - f.world_from_camera[:3, 3]))
    assert make_frames()[-1].pose_error_mm is None


def test_frame_validation(tmp_path):
    pose = look_at([0, 0, 10], [0, 0, 0])
    with pytest.raises(ValueError, match="image must be a uint8"):
        Frame(np.zeros((4, 4, 3)), pose, K)
    with pytest.raises(ValueError, match=r"world_from_camera must have shape \(4, 4\)"):
        Frame(np.zeros((4, 4, 3), np.uint8), np.eye(3), K)
    with pytest.raises(TypeError, match="intrinsics must be an Intrinsics"):
        Frame(np.zeros((4, 4, 3), np.uint8), pose, K.matrix)
    with pytest.raises(ValueError, match="directory must hold a scan"):
        load_frames(tmp_path)


def test_shipped_sample_scan_loads_without_the_simulator():
    from pathlib import Path

    frames = load_frames(Path(__file__).resolve().parent.parent / "data" / "scan_default_3x3")
    assert len(frames) == 9
    assert all(f.image.shape == (600, 600, 3) for f in frames)
    assert all(0.3 < f.pose_error_mm < 3.0 for f in frames)  # recorded with the default error model
