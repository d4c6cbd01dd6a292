"""SFE imaging: preprocessing, calibration, specular removal, crosstalk correction."""

import cv2
import numpy as np
import pytest

from toolkit.imaging import (
    SfeCalibration,
    calibrate_camera,
    correct_crosstalk,
    preprocess_frame,
    remove_specular,
    snr_db,
    specular_mask,
)
from toolkit.sim import Chessboard, World, render_chessboard, render_view
from toolkit.imaging import FluorescenceModel as Fluorescence


@pytest.fixture(scope="module")
def wet_world():
    w = World(seed=3, wet=True)
    yield w
    w.close()


def test_preprocess_turns_the_raw_frame_into_the_ideal_one(wet_world):
    w = wet_world
    w.sfe.wet = False
    w.robot.move_to(w.phantom.residues[0].centroid + [1.0, 0.0, 12.0])
    ideal, raw = w.capture(), w.capture(raw=True)
    o = w.sfe.optics
    cal = SfeCalibration(o.raw_intrinsics, o.rotation_rad, (100, 0), 600, o.fov_radius_px)
    out = preprocess_frame(raw.image, calibration=cal)
    assert out.shape == ideal.image.shape and out.dtype == np.uint8
    core = cv2.erode((ideal.image.max(axis=2) > 0).astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    diff = np.abs(out.astype(int) - ideal.image.astype(int))[core]
    assert diff.mean() < 2.0 and np.percentile(diff, 95) < 8  # within a few grey levels
    grey = preprocess_frame(raw.image[..., 1].astype(np.float32), calibration=cal)  # float, grey
    assert grey.shape == (600, 600) and grey.dtype == np.float32
    w.sfe.wet = True


def test_preprocess_rejects_bad_input():
    from toolkit.geometry import Intrinsics

    cal = SfeCalibration(Intrinsics(520.0, 520.0, 299.5, 299.5))
    with pytest.raises(ValueError, match="too small for a 600x600 crop"):
        preprocess_frame(np.zeros((100, 100, 3), np.uint8), calibration=cal)
    with pytest.raises(ValueError, match="raw must be finite"):
        preprocess_frame(np.full((600, 800), np.nan), calibration=cal)
    with pytest.raises(TypeError, match="calibration must be an SfeCalibration"):
        preprocess_frame(np.zeros((600, 800), np.uint8), calibration=None)


def test_calibrate_camera_recovers_the_sfe_optics(wet_world):
    optics = wet_world.sfe.optics
    board = Chessboard((10, 7), 1.0)
    rng = np.random.default_rng(0)
    from toolkit.geometry import look_at, rigid_transform, rotation_about

    images = []
    for _ in range(14):
        R = rotation_about([rng.uniform(-1, 1), rng.uniform(-1, 1), 0.2], rng.uniform(0.15, 0.55))
        T_b = rigid_transform(R, [-5.0, -3.5, 0.0])
        T_c = look_at([rng.uniform(-2, 2), rng.uniform(-2, 2), 9.0], [0, 0, 0])
        images.append(render_chessboard(board, T_b, T_c, optics.intrinsics, rays=optics.distorted_rays, supersample=2))
    K = calibrate_camera(images, board.pattern_size, 1.0)
    assert K.fx == pytest.approx(optics.fx, rel=0.01) and K.cx == pytest.approx(optics.cx, abs=2.0)
    assert K.distortion[0] == pytest.approx(optics.distortion[0], abs=0.03)
    assert (K.width, K.height) == (600, 600)
    with pytest.raises(ValueError, match="found in 0 of 2 images; need at least 3"):
        calibrate_camera([np.zeros((50, 50), np.uint8)] * 2, (9, 6), 1.0)


def test_specular_mask_finds_the_highlights_and_removal_kills_their_features(wet_world):
    w = wet_world
    w.robot.move_to([0.0, 0.0, 5.0])
    r = render_view(w.field, w.robot.true_sfe_pose(), w.sfe.optics.intrinsics, fov_radius_px=299, wet=True)
    truth = r.image.min(axis=2) >= 250
    assert truth.sum() > 500
    mask = specular_mask(r.image)
    assert (mask & truth).sum() / truth.sum() >= 0.9
    assert mask.mean() < 0.25  # not the whole frame
    orb = cv2.ORB_create(3000)

    def in_highlights(img):
        kps = orb.detect(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), None)
        return sum(truth[int(k.pt[1]), int(k.pt[0])] for k in kps)

    before, after = in_highlights(r.image), in_highlights(remove_specular(r.image, mask=mask))
    assert before > 50 and after <= 0.05 * before


def test_crosstalk_correction_raises_snr_on_images_with_reflections(wet_world):
    w = wet_world
    T = w.robot.true_sfe_pose()
    fl = render_view(w.field, T, w.sfe.optics.intrinsics, fov_radius_px=299, fluorescence=Fluorescence(tb_ratio=3.0))
    conc = np.zeros(fl.hit.shape)
    conc[fl.hit] = w.field.fluorophore_at(fl.points[fl.hit][:, 0], fl.points[fl.hit][:, 1])
    tumor = conc > 0.5
    assert tumor.any() and (fl.specular > 0.5).any()
    assert snr_db(correct_crosstalk(fl.image), tumor) > snr_db(fl.image[..., 0], tumor)


def test_snr_by_hand():
    img = np.zeros((10, 10))
    img[:5] = 10.0
    img[5:] = np.tile([4.0, 6.0], 25).reshape(5, 10)  # background std 1
    mask = np.zeros((10, 10), bool)
    mask[:5] = True
    assert snr_db(img, mask) == pytest.approx(10.0)
    with pytest.raises(ValueError, match=r"rgb must be an \(H, W, 3\) image"):
        correct_crosstalk(np.zeros((4, 4)))
