"""Chan-Vese level-set segmentation (thesis eq. 4.12) against hand cases and scikit-image."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from skimage.segmentation import chan_vese as sk_chan_vese

from toolkit.imaging import chan_vese, correct_crosstalk, dice, initial_level_set, make_fluorescence_image


def iou(a, b):
    return (a & b).sum() / max((a | b).sum(), 1)


@pytest.fixture(scope="module")
def fluorescence_red():
    """A realistic input: the crosstalk-corrected, median-filtered red channel of a 608 x 608 frame."""
    img = make_fluorescence_image(5, tb_ratio=3.0)
    return cv2.medianBlur(correct_crosstalk(img.rgb), 3), img.tumor


@pytest.mark.parametrize("init, scale", [("circle", 255.0), ("chessboard", 255.0), ("chessboard", 1.0)])
def test_matches_scikit_image_with_the_same_parameters_and_start(fluorescence_red, init, scale):
    """scikit-image rescales to 0-1; at our default 0-255 scale its λ's carry the factor 255²."""
    image, tumor = fluorescence_red
    phi0 = initial_level_set(image.shape, init, size_px=50)
    ours = chan_vese(image, mu=1.0, nu=0.0, lambda1=2.0, lambda2=2.1, dt=0.1, max_iter=20, tol=0.0, init=phi0,
                     intensity_range=scale)
    theirs, phi, energies = sk_chan_vese(image.astype(np.float64), mu=1.0, lambda1=2.0 * scale**2,
                                         lambda2=2.1 * scale**2, dt=0.1, max_num_iter=20, tol=0.0,
                                         init_level_set=phi0, extended_output=True)
    assert ours.n_iter == len(energies) == 20
    assert iou(ours.mask, theirs) >= 0.98
    moved = (theirs != (phi0 > 0)).mean()
    assert moved > 0.01  # the level set evolved: agreement is not just the shared start
    # float32 against float64: Φ agrees closely except where both are far from zero
    assert np.percentile(np.abs(ours.phi - phi), 99) < 1e-3 * max(1.0, np.abs(phi).max())
    if scale == 255.0:  # the thesis' scale finds the tumor
        assert dice(ours.mask, tumor) > 0.5


def test_two_level_image_is_split_exactly():
    img = np.zeros((40, 40))
    img[10:30, 5:25] = 7.0
    r = chan_vese(img, init_size_px=6)
    expected = img > 0
    assert np.array_equal(r.mask, expected)
    assert r.c1 == pytest.approx(255.0) and r.c2 == pytest.approx(0.0)  # rescaled to 0-255
    assert r.n_iter < 50 and r.change <= 0.1  # stopped on the tolerance


def test_area_weight_nu_shrinks_the_inside():
    y, x = np.mgrid[:80, :80]
    img = np.exp(-((x - 40.0) ** 2 + (y - 40.0) ** 2) / (2 * 12.0**2))  # a soft blob
    areas = [chan_vese(img, nu=nu, max_iter=30).mask.sum() for nu in (0.0, 2000.0, 8000.0)]
    assert areas[0] > areas[1] > areas[2] > 0


def test_stopping_rules():
    img = np.random.default_rng(0).random((30, 30))
    assert chan_vese(img, max_iter=0).n_iter == 0
    assert np.array_equal(chan_vese(img, max_iter=0).mask, initial_level_set((30, 30), "circle") > 0)
    assert chan_vese(img, max_iter=7, tol=0.0).n_iter == 7
    r = chan_vese(img, max_iter=50, tol=1e9)
    assert r.n_iter == 1


def test_mask_keeps_pixels_out_and_out_of_the_means():
    img = np.full((50, 50), 10.0)
    img[20:30, 20:30] = 60.0   # tumor
    img[:, :5] = 255.0         # a bright border outside the field
    field = np.ones_like(img, bool)
    field[:, :5] = False
    r = chan_vese(img, mask=field, init_size_px=8)
    assert not r.mask[:, :5].any()
    assert np.array_equal(r.mask, (img == 60.0))


def test_chessboard_start_by_hand():
    phi = initial_level_set((4, 4), "chessboard", size_px=2)
    # sin(pi y / 2) sin(pi x / 2): zero on even rows and columns, +1 at (1, 1), -1 at (1, 3)
    assert phi[1, 1] == pytest.approx(1.0) and phi[1, 3] == pytest.approx(-1.0) and phi[0, 2] == pytest.approx(0.0)


@pytest.mark.parametrize("kwargs, exc, message", [
    (dict(image=np.full((5, 5), np.nan)), ValueError, "image must be finite"),
    (dict(image=np.zeros((5, 5, 3))), ValueError, r"image must be a non-empty 2D \(H, W\) grey image, got shape \(5, 5, 3\)"),
    (dict(image=np.zeros((0, 5))), ValueError, "non-empty"),
    (dict(image=np.zeros((5, 5), bool)), TypeError, "image must be a real-valued array, got dtype bool"),
    (dict(image=np.zeros((5, 5)), init=np.zeros((4, 4))), ValueError, r"array of shape \(5, 5\), got shape \(4, 4\)"),
    (dict(image=np.zeros((5, 5)), init="disk"), ValueError, "init must be 'circle', 'chessboard' or an array, got 'disk'"),
    (dict(image=np.zeros((5, 5)), mu=-1.0), ValueError, "mu >= 0"),
    (dict(image=np.zeros((5, 5)), dt=0.0), ValueError, "dt"),
    (dict(image=np.zeros((5, 5)), max_iter=2.5), TypeError, "max_iter must be an int, got float"),
    (dict(image=np.zeros((5, 5)), mask=np.zeros((5, 5), bool)), ValueError, "mask must select at least one pixel"),
])
def test_bad_input_is_named(kwargs, exc, message):
    image = kwargs.pop("image")
    with pytest.raises(exc, match=message):
        chan_vese(image, **kwargs)


@settings(max_examples=25, deadline=None)
@given(scale=st.floats(0.01, 100.0), offset=st.floats(-50.0, 50.0), seed=st.integers(0, 1000))
def test_mask_ignores_brightness_and_contrast(scale, offset, seed):
    """Intensities are rescaled first, so a * f + b (a > 0) segments exactly like f."""
    rng = np.random.default_rng(seed)
    img = rng.random((24, 24))
    img[6:14, 8:20] += 1.0
    a = chan_vese(img, max_iter=5, init_size_px=6)
    b = chan_vese(img * scale + offset, max_iter=5, init_size_px=6)
    assert iou(a.mask, b.mask) >= 0.99


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 1000))
def test_mirror_symmetry(seed):
    """The centred circle start is symmetric, so mirroring the image mirrors the mask."""
    rng = np.random.default_rng(seed)
    img = rng.random((21, 21))
    a = chan_vese(img, max_iter=5, init_size_px=5)
    b = chan_vese(img[:, ::-1], max_iter=5, init_size_px=5)
    assert iou(a.mask, b.mask[:, ::-1]) >= 0.99
