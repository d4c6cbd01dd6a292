"""The SFE's raw VGA frame: distorted, rotated and offset consistently with its ideal frame."""

import cv2
import numpy as np
import pytest

from toolkit.geometry import look_at, project_points
from toolkit.phantom import load_phantom
from toolkit.sim.render import HeightField, render_view
from toolkit.sim.sfe import SfeOptics


@pytest.fixture(scope="module")
def scene():
    phantom = load_phantom()
    field = HeightField(phantom)
    optics = SfeOptics.powered_up(3)
    T = look_at(phantom.residues[0].centroid + np.array([1.0, 0.0, 12.0]), phantom.residues[0].centroid)
    ideal = render_view(field, T, optics.intrinsics, fov_radius_px=optics.fov_radius_px)
    raw = render_view(field, T, optics.intrinsics, rays=optics.raw_rays)
    return phantom, optics, T, ideal, raw


def test_raw_frame_layout(scene):
    _, optics, _, _, raw = scene
    assert raw.image.shape == (600, 800, 3)
    assert not raw.hit[:, :90].any() and not raw.hit[:, -90:].any()  # black VGA borders
    assert optics.intrinsics.distortion == () and len(optics.raw_intrinsics.distortion) == 4


def test_raw_pixel_matches_the_rendered_raw_frame(scene):
    phantom, optics, T, ideal, raw = scene
    pts = phantom.residues[0].interior[::25]
    ideal_px = project_points(pts, T, optics.intrinsics)
    raw_px = optics.raw_pixel(ideal_px)
    # the raw frame's hit point at the predicted pixel is the same world point
    cols, rows = np.round(raw_px).astype(int).T
    hits = raw.points[rows, cols]
    assert np.nanmax(np.linalg.norm(hits - pts, axis=1)) < 0.05  # one raw pixel is about 0.03 mm here


def test_opencv_crop_rotate_undistort_recovers_the_ideal_frame(scene):
    """The inverse of the raw optics, done with OpenCV as issue 6's preprocessing will."""
    _, optics, _, ideal, raw = scene
    ox, oy = (int(v) for v in optics.raw_offset)
    crop = raw.image[oy:oy + 600, ox:ox + 600]
    M = cv2.getRotationMatrix2D((optics.cx, optics.cx), np.degrees(optics.rotation_rad), 1.0)
    unrot = cv2.warpAffine(crop, M, (600, 600), flags=cv2.INTER_LINEAR)
    K = optics.raw_intrinsics
    undone = cv2.undistort(unrot, K.matrix, K.dist_coeffs)
    core = cv2.erode(ideal.hit.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    diff = np.abs(undone.astype(int) - ideal.image.astype(int))[core]
    assert diff.mean() < 3.0 and np.percentile(diff, 95) < 12


def test_power_up_rotation_is_seeded():
    assert SfeOptics.powered_up(1).rotation_rad == SfeOptics.powered_up(1).rotation_rad
    assert SfeOptics.powered_up(1).rotation_rad != SfeOptics.powered_up(2).rotation_rad


def test_render_rejects_bad_rays(scene):
    phantom, optics, T, _, _ = scene
    with pytest.raises(ValueError, match=r"rays must have shape \(H, W, 3\)"):
        render_view(HeightField(phantom), T, optics.intrinsics, rays=np.zeros((10, 3)))
