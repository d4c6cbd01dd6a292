"""The stereo webcam pair: markers where the pinhole model puts them, and triangulation back to 3D."""

import cv2
import numpy as np
import pytest

from toolkit.control import detect_markers
from toolkit.geometry import invert_transform, project_points
from toolkit.phantom import load_phantom
from toolkit.sim import HeightField, SimRaven
from toolkit.sim.stereo import StereoRig


@pytest.fixture(scope="module")
def shot():
    phantom = load_phantom()
    field = HeightField(phantom)
    robot = SimRaven()
    robot.move_to([2.0, -1.0, -3.0])
    T = robot.true_tip_pose()
    markers = (T[:3, :3] @ robot.adapter.markers.T).T + T[:3, 3]
    shaft = (T[:3, 3], T[:3, 3] - 110.0 * T[:3, 2], 1.15)
    rig = StereoRig()
    left, right = rig.poses()
    images = [rig.render(field, pose, markers=markers, shaft=shaft) for pose in (left, right)]
    return rig, (left, right), images, markers


def blue_blobs(image):
    """Binary centroids of the blue blobs (the plain detector; toolkit.control refines them)."""
    return detect_markers(image, method="centroid")


def test_rig_geometry():
    rig = StereoRig(scale=1.0)
    assert rig.size == (1280, 960)
    left, right = rig.poses()
    assert np.linalg.norm(right[:3, 3] - left[:3, 3]) == pytest.approx(60.0)
    toe_in = np.degrees(np.arccos(left[:3, 2] @ right[:3, 2]))
    assert 10 < toe_in < 25  # both axes cross at the target
    left, right = StereoRig(converge=False).poses()
    np.testing.assert_allclose(left[:3, :3], right[:3, :3])  # the thesis' parallel optical axes


def test_markers_appear_where_they_project(shot):
    rig, poses, images, markers = shot
    for pose, image in zip(poses, images):
        found = blue_blobs(image)
        assert len(found) == 3
        expect = project_points(markers, pose, rig.intrinsics)
        d = np.linalg.norm(expect[:, None] - found[None], axis=2)
        assert d.min(axis=1).max() < 1.5  # pixels: shading pulls a blob centroid about 1 px to the lit side


def test_triangulated_markers_match_the_truth(shot):
    rig, (left, right), images, markers = shot
    K = rig.intrinsics.matrix
    P = [K @ invert_transform(pose)[:3] for pose in (left, right)]
    found = [blue_blobs(img) for img in images]
    expect_left = project_points(markers, left, rig.intrinsics)
    expect_right = project_points(markers, right, rig.intrinsics)
    # pair the blobs by their nearest expected marker
    order_l = [int(np.argmin(np.linalg.norm(found[0] - e, axis=1))) for e in expect_left]
    order_r = [int(np.argmin(np.linalg.norm(found[1] - e, axis=1))) for e in expect_right]
    X = cv2.triangulatePoints(P[0], P[1], found[0][order_l].T, found[1][order_r].T)
    X = (X[:3] / X[3]).T
    assert np.linalg.norm(X - markers, axis=1).max() < 0.3  # mm
