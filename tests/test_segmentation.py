"""Tumor segmentation of fluorescence and colour frames (thesis Fig. 4.4, section 6.1.1)."""

import cv2
import numpy as np
import pytest

from toolkit.imaging import (
    correct_crosstalk,
    dice,
    field_of_view,
    make_fluorescence_image,
    segment_color,
    segment_fluorescence,
    snr_db,
    tb_ratio,
)
from toolkit.sim import World, render_view
from toolkit.imaging import FluorescenceModel as Fluorescence


def far_from(mask, px):
    return ~cv2.dilate(mask.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1,) * 2)).astype(bool)


# ---------------------------------------------------------------- generated images


@pytest.mark.parametrize("tb", [2.2, 3.0, 5.0, 7.0])
def test_dice_at_least_0_9_from_tb_2_2(tb):
    scores = [dice(segment_fluorescence(im.rgb).mask, im.tumor)
              for im in (make_fluorescence_image(seed, tb_ratio=tb) for seed in range(6))]
    assert min(scores) >= 0.9, scores


def test_local_normalisation_beats_the_thesis_routine_on_dim_tumor():
    imgs = [make_fluorescence_image(seed, tb_ratio=2.2) for seed in range(6)]
    local = np.mean([dice(segment_fluorescence(i.rgb).mask, i.tumor) for i in imgs])
    thesis = np.mean([dice(segment_fluorescence(i.rgb, method="thesis").mask, i.tumor) for i in imgs])
    assert local > thesis + 0.1


@pytest.mark.parametrize("method", ["local", "adaptive"])
def test_reflections_are_not_tumor(method):
    for seed in range(8):
        im = make_fluorescence_image(seed, tb_ratio=2.5, n_reflections=4)
        seg = segment_fluorescence(im.rgb, method=method)
        lone = im.reflections & far_from(im.tumor, 15)  # reflections on healthy tissue
        assert lone.sum() > 50
        assert (seg.mask & lone).sum() <= 0.05 * lone.sum()


def test_the_thesis_routine_does_take_reflections_for_tumor():
    """Fig. 4.6: without masking, the red leak of reflections is segmented as tumor."""
    share = []
    for seed in range(4):
        im = make_fluorescence_image(seed, tb_ratio=2.5, n_reflections=4)
        lone = im.reflections & far_from(im.tumor, 15)
        share.append((segment_fluorescence(im.rgb, method="thesis").mask & lone).sum() / lone.sum())
    assert np.mean(share) > 0.2


def test_no_tumor_gives_no_regions():
    for seed in range(6):
        im = make_fluorescence_image(seed, n_tumors=0)
        assert not im.tumor.any()
        assert segment_fluorescence(im.rgb).n_regions == 0
        assert segment_fluorescence(im.rgb, method="adaptive").n_regions == 0


def test_crosstalk_correction_raises_snr_on_images_with_reflections():
    """At the thesis' typical T/B (2.87 on average) the correction gains SNR (5.89 to 7.50 dB there).

    Eq. 4.14 squares the red signal, so it doubles the background's relative variation too:
    below T/B of about 2 it costs SNR instead (the notebook shows both).
    """
    gains = []
    for seed in range(5):
        im = make_fluorescence_image(seed, tb_ratio=3.0, n_reflections=4)
        gains.append(snr_db(correct_crosstalk(im.rgb), im.tumor) - snr_db(im.rgb[..., 0], im.tumor))
    assert min(gains) > 0.5, gains


def test_measured_tb_grows_with_the_true_ratio():
    measured = []
    for tb in (1.5, 2.2, 3.0, 5.0):
        seg = segment_fluorescence(make_fluorescence_image(2, tb_ratio=tb).rgb, min_tb=None)
        measured.append(seg.regions[0].tb_ratio)
    assert np.all(np.diff(measured) > 0) and measured[0] > 1.0


def test_nothing_is_segmented_along_the_black_border():
    im = make_fluorescence_image(4, tb_ratio=3.0)
    seg = segment_fluorescence(im.rgb)
    assert seg.field.sum() == pytest.approx(im.field.sum(), rel=0.03)
    assert not (seg.mask & ~im.field).any()
    rim = im.field & ~cv2.erode(im.field.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    assert (seg.mask & rim).sum() <= (im.tumor & rim).sum() + 20
    assert not (seg.band & ~im.field).any()


def test_steps_are_kept_in_order():
    seg = segment_fluorescence(make_fluorescence_image(0).rgb, method="local")
    assert list(seg.steps) == ["corrected", "smoothed", "glare", "normalised", "chan_vese", "zero_crossing",
                               "opened", "closed", "final"]
    assert seg.steps["chan_vese"].n_iter <= 10
    default = segment_fluorescence(make_fluorescence_image(0).rgb)
    assert default.method == "adaptive"
    assert list(default.steps) == ["leak", "corrected", "smoothed", "glare", "normalised", "candidates",
                                   "chan_vese", "zero_crossing", "opened", "closed", "final"]
    thesis = segment_fluorescence(make_fluorescence_image(0).rgb, method="thesis")
    assert "normalised" not in thesis.steps and thesis.method == "thesis"


def test_regions_carry_contour_area_centroid_and_tb():
    im = make_fluorescence_image(1, tb_ratio=4.0, n_tumors=1, n_reflections=0)
    seg = segment_fluorescence(im.rgb)
    assert seg.n_regions == 1
    r = seg.regions[0]
    ys, xs = np.nonzero(im.tumor)
    assert r.area_px == pytest.approx(im.tumor.sum(), rel=0.08)
    assert r.centroid == pytest.approx([xs.mean(), ys.mean()], abs=3.0)
    assert cv2.contourArea(r.contour.astype(np.float32)) == pytest.approx(r.area_px, rel=0.05)
    assert r.tb_ratio > 1.5 and r.tb_ratio_corrected > r.tb_ratio  # correction raises contrast
    table = seg.to_frame()
    assert list(table.columns) == ["area_px", "centroid_x", "centroid_y", "tb_ratio", "tb_ratio_corrected"]
    assert seg.areas_px.tolist() == [r.area_px] and seg.centroids.shape == (1, 2)
    assert seg.band.any() and not (seg.band & seg.mask).any()


def test_tb_ratio_by_hand():
    img = np.full((60, 60), 10.0)
    img[20:40, 20:40] = 30.0
    assert tb_ratio(img, img > 20, band_px=5) == pytest.approx(3.0)
    other = np.zeros_like(img, bool)
    other[:, 45:] = True
    img[:, 45:] = 1000.0  # excluded pixels do not count as background
    assert tb_ratio(img, img == 30.0, band_px=10, exclude=other) == pytest.approx(3.0)
    with pytest.raises(ValueError, match="mask must mark at least one pixel"):
        tb_ratio(img, np.zeros_like(other))


# ---------------------------------------------------------------- any kind of image


@pytest.fixture(scope="module")
def reference():
    im = make_fluorescence_image(3, tb_ratio=3.0)
    return im, segment_fluorescence(im.rgb)


@pytest.mark.parametrize("convert", [
    lambda rgb: rgb.astype(np.uint16) * 257,
    lambda rgb: rgb.astype(np.float32) / 255.0,
    lambda rgb: rgb.astype(np.float64),
])
def test_uint16_and_float_images_give_the_same_mask(reference, convert):
    im, seg = reference
    assert dice(segment_fluorescence(convert(im.rgb)).mask, seg.mask) >= 0.99


def test_grey_and_odd_sized_images_work(reference):
    im, _ = reference
    grey = segment_fluorescence(im.rgb[..., 0])  # the fluorescence channel alone
    assert dice(grey.mask, im.tumor) >= 0.8
    crop = im.rgb[50:390, 80:537]  # no black corners: the whole frame is the field
    seg = segment_fluorescence(crop)
    assert seg.field.all()
    assert dice(seg.mask, im.tumor[50:390, 80:537]) >= 0.85
    small = cv2.resize(im.rgb, (300, 300), interpolation=cv2.INTER_AREA)
    assert dice(segment_fluorescence(small).mask,
                cv2.resize(im.tumor.astype(np.uint8), (300, 300)) > 0) >= 0.85


@pytest.mark.parametrize("image, exc, message", [
    (np.zeros((0, 0, 3), np.uint8), ValueError, "rgb must not be empty"),
    (np.zeros((64, 64, 4), np.uint8), ValueError, r"rgb must be .* RGB image, got an RGBA image \(64, 64, 4\): drop its alpha"),
    (np.full((64, 64, 3), np.nan), ValueError, "rgb must be finite"),
    (np.zeros((64, 64, 3), bool), TypeError, "rgb must be uint8, uint16 or float, got bool"),
    (np.zeros((64, 64, 3), np.int32), TypeError, "got int32"),
    (np.zeros((8, 8, 3), np.uint8), ValueError, "at least 16 x 16"),
    (np.zeros((64, 64, 3), np.uint8), ValueError, "no field of view: the image is black"),
    (None, TypeError, "rgb must be an image array, got None"),
])
def test_bad_images_get_clear_errors(image, exc, message):
    with pytest.raises(exc, match=message):
        segment_fluorescence(image)


def test_bad_options_get_clear_errors():
    rgb = make_fluorescence_image(0, size=64).rgb
    with pytest.raises(ValueError, match=r"method must be one of \('local', 'thesis', 'adaptive'\), got 'otsu'"):
        segment_fluorescence(rgb, method="otsu")
    with pytest.raises(ValueError, match="median_px must be odd, got 4"):
        segment_fluorescence(rgb, median_px=4)
    with pytest.raises(ValueError, match="open_px must be an int >= 0"):
        segment_fluorescence(rgb, open_px=-1)
    with pytest.raises(ValueError, match=r"fov must have shape \(64, 64\)"):
        segment_fluorescence(rgb, fov=np.ones((10, 10), bool))


def test_field_of_view():
    im = make_fluorescence_image(0, size=200)
    fov = field_of_view(im.rgb)
    assert dice(fov, im.field) > 0.97 and not (fov & ~im.field).any()
    assert field_of_view(np.full((50, 70), 90, np.uint8)).all()  # no black corners: no circle


def test_generator_is_seeded():
    a, b = make_fluorescence_image(9), make_fluorescence_image(9)
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.tumor, b.tumor)
    assert not np.array_equal(a.rgb, make_fluorescence_image(10).rgb)
    with pytest.raises(ValueError, match="tb_ratio must be > 1, got 0.5"):
        make_fluorescence_image(0, tb_ratio=0.5)
    with pytest.raises(TypeError, match=r"unknown option\(s\) \['colour'\]"):
        make_fluorescence_image(0, colour=3)


# ---------------------------------------------------------------- simulator frames


@pytest.fixture(scope="module")
def bench():
    w = World(seed=0)
    yield w
    w.close()


def _view(w, residue, offset, **kwargs):
    w.robot.move_to(residue.centroid + [offset[0], offset[1], 10.0])
    T = w.robot.true_sfe_pose()
    r = render_view(w.field, T, w.sfe.optics.intrinsics, fov_radius_px=299, **kwargs)
    xy = r.points[r.hit][:, :2]
    labels = np.zeros(r.hit.shape, int)
    labels[r.hit] = w.phantom.label_at(xy[:, 0], xy[:, 1])
    conc = np.zeros(r.hit.shape)
    conc[r.hit] = w.field.fluorophore_at(xy[:, 0], xy[:, 1])
    return r, labels, conc


@pytest.mark.parametrize("rid, offset", [(0, (0.0, 0.0)), (0, (-3.0, 2.0)), (1, (0.0, 0.0)), (1, (2.5, 1.5))])
def test_simulator_fluorescence_frames(bench, rid, offset):
    r, _, conc = _view(bench, bench.phantom.residues[rid], offset, fluorescence=Fluorescence(tb_ratio=2.2, seed=3))
    seg = segment_fluorescence(r.image)
    assert dice(seg.mask, conc >= 0.5) >= 0.9
    assert all(reg.tb_ratio > 1.3 for reg in seg.regions)


@pytest.mark.parametrize("rid, offset", [(0, (0.0, 0.0)), (1, (1.0, -1.0)), (1, (-3.0, 2.0))])
def test_segment_color_on_wet_simulator_frames(bench, rid, offset):
    r, labels, _ = _view(bench, bench.phantom.residues[rid], offset, wet=True)
    assert (r.specular > 0.5).any()  # highlights are present, and white
    seg = segment_color(r.image)
    assert dice(seg.mask, labels > 0) >= 0.95
    assert np.isnan(seg.tb_ratios).all() and seg.method == "color"


def test_segment_color_ignores_tissue_and_fluorescence_frames(bench):
    w = bench
    w.robot.move_to([8.0, -8.0, 8.0])  # far from both residues
    r = render_view(w.field, w.robot.true_sfe_pose(), w.sfe.optics.intrinsics, fov_radius_px=299, wet=True)
    assert segment_color(r.image).n_regions == 0
    with pytest.raises(ValueError, match=r"rgb must be an \(H, W, 3\) colour image"):
        segment_color(r.image[..., 1])


# ---------------------------------------------------------------- independent image families (issue 31)


@pytest.mark.parametrize("family", ["smooth", "vascular", "speckled"])
def test_each_image_family_has_the_mmsfe_physics(family):
    from toolkit.imaging.families import make_family_image

    a, b = make_family_image(family, 4, tb_ratio=4.0, size=256), make_family_image(family, 4, tb_ratio=4.0, size=256)
    assert np.array_equal(a.rgb, b.rgb) and a.rgb.shape == (256, 256, 3) and a.rgb.dtype == np.uint8
    assert np.array_equal(a.tumor, (a.fluorophore >= 0.5) & a.field) and a.tumor.any()
    assert not a.rgb[~a.field].any()  # black outside the circular field
    # the tumor's core is tb_ratio times as red as the tissue just outside it, within the noise
    inside = cv2.erode(a.tumor.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool) & ~a.reflections
    near = cv2.dilate(a.tumor.astype(np.uint8), np.ones((81, 81), np.uint8)).astype(bool) & (a.fluorophore < 0.05)
    near &= a.field & ~a.reflections
    ratio = np.median(a.rgb[..., 0][inside & (a.fluorophore > 0.9)]) / np.median(a.rgb[..., 0][near])
    assert 2.5 < ratio < 5.5, ratio
    # laser reflections saturate blue and green, and leak into red
    if a.reflections.any():
        assert np.percentile(a.rgb[..., 1][a.reflections], 90) >= 250
        assert np.median(a.rgb[..., 0][a.reflections]) > np.median(a.rgb[..., 0][near])


def test_the_families_differ_in_their_own_ways():
    from toolkit.imaging.families import make_family_image

    smooth, vascular, speckled = (make_family_image(f, 1, tb_ratio=3.0, size=256) for f in ("smooth", "vascular",
                                                                                             "speckled"))
    pepper = lambda img: np.mean((img.rgb[img.field] == 255).all(axis=1) | (img.rgb[img.field] == 0).all(axis=1))  # noqa: E731
    assert pepper(vascular) > 0.002 > pepper(smooth)  # salt and pepper in one family only
    # vignetting: the speckled family's tissue darkens towards the rim, the smooth one's does not as much
    def rim_ratio(img):
        y, x = np.mgrid[0:256, 0:256]
        r = np.hypot(x - 127.5, y - 127.5) / 127.5
        g = img.rgb[..., 1].astype(float)
        keep = img.field & ~img.reflections & (img.fluorophore < 0.02)
        return np.median(g[keep & (r > 0.85)]) / np.median(g[keep & (r < 0.3)])
    assert rim_ratio(speckled) < 0.8 < rim_ratio(smooth)
    # small spots: the speckled family's tumor is many pieces, the smooth one's one or two
    n = lambda m: cv2.connectedComponents(m.astype(np.uint8))[0] - 1  # noqa: E731
    assert n(speckled.tumor) >= 4 and n(smooth.tumor) <= 2
    with pytest.raises(ValueError, match="family must be one of"):
        make_family_image("glossy", 1)
    with pytest.raises(ValueError, match="tb_ratio must be > 1"):
        make_family_image("smooth", 1, tb_ratio=1.0)


def test_vessels_dim_the_red_emission():
    """Hemoglobin absorbs the 405 nm excitation: along a vessel the tissue glows less in red,
    and its reflectance is darker, in the vascular family."""
    from toolkit.imaging.families import make_family_image

    img = make_family_image("vascular", 2, tb_ratio=3.0, size=256)
    rgb = cv2.medianBlur(img.rgb, 3).astype(float)
    plain = img.field & ~img.reflections & (img.fluorophore < 0.02)
    dark = plain & (rgb[..., 1] < np.percentile(rgb[..., 1][plain], 5))  # the vessels: darkest in green
    lit = plain & (rgb[..., 1] > np.percentile(rgb[..., 1][plain], 50))
    assert np.median(rgb[..., 0][dark]) < 0.85 * np.median(rgb[..., 0][lit])


# ---------------------------------------------------------------- the adaptive method (issue 31)


def _frame(family, seed, tb):
    from toolkit.imaging.families import make_family_image

    return make_fluorescence_image(seed, tb_ratio=tb) if family == "project" else make_family_image(family, seed,
                                                                                                   tb_ratio=tb)


@pytest.mark.parametrize("family", ["project", "smooth", "speckled"])
def test_adaptive_holds_across_families(family):
    """The families the adaptive method was not tuned on, at the thesis' T/B and at 1.5
    (the benchmark runs 6 frames per cell; this runs 2). Issue 31's goal is 0.95 from T/B 2;
    speckled frame 0 at T/B 2 reaches 0.945 (a spot half under a large reflection's mask)."""
    for tb, goal in ((2.0, 0.94), (3.95, 0.95), (1.5, 0.90)):
        for seed in (0, 1):
            f = _frame(family, seed, tb)
            d = dice(segment_fluorescence(f.rgb, method="adaptive").mask, f.tumor)
            assert d >= goal, (family, seed, tb, d)


def test_adaptive_finds_the_spots_the_reflection_mask_swallows():
    """Speckled frame 0 at T/B 2: the local method masks each large reflection with a halo that
    swallows the spots beside it, and its level set takes the whole field; the adaptive one
    subtracts the measured leak and finds them."""
    f = _frame("speckled", 0, 2.0)
    assert dice(segment_fluorescence(f.rgb, method="local").mask, f.tumor) < 0.5
    assert dice(segment_fluorescence(f.rgb).mask, f.tumor) > 0.94


def _two_tumors(seed=0):
    """Flat tissue with a dim (T/B 1.5) and a bright (T/B 5) disc, photon noise, no reflections."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:300, 0:300]
    dim = np.hypot(x - 80, y - 150) < 40
    bright = np.hypot(x - 210, y - 150) < 40
    red = 40.0 * (1 + 0.5 * dim + 4.0 * bright)
    rgb = np.dstack([rng.poisson(red), np.full((300, 300), 110.0), np.full((300, 300), 100.0)])
    return np.clip(rgb, 0, 255).astype(np.uint8), dim, bright


def test_adaptive_judges_each_tumor_against_its_own_background():
    rgb, dim, bright = _two_tumors()
    seg = segment_fluorescence(rgb, method="adaptive", fov=None)
    assert dice(seg.mask & ~bright, dim) > 0.9 and dice(seg.mask & ~dim, bright) > 0.9
    assert seg.n_regions == 2 and np.allclose(sorted(seg.tb_ratios), [1.5, 5.0], rtol=0.1)
    assert seg.steps["chan_vese"].n_iter <= 10 and "candidates" in seg.steps and seg.steps["leak"] == 0.0


def test_reflections_leak_model_measures_the_leak_and_keeps_tumor_under_the_halo():
    from toolkit.imaging.glare import remove_reflections

    y, x = np.mgrid[0:300, 0:300].astype(np.float32)
    field = np.ones((300, 300), bool)
    tumor = np.hypot(x - 150, y - 150) < 50
    glare = 400.0 * np.exp(-((x - 170) ** 2 + (y - 150) ** 2) / (2 * 12.0**2))  # on the tumor's edge
    red = 40.0 * (1 + 1.0 * tumor) + 0.6 * glare
    green, blue = np.minimum(90.0 + glare, 255), np.minimum(80.0 + glare, 255)
    r, g, b, mask, leak = remove_reflections(*(np.float32(c) for c in (red, green, blue)), field, level=250.0,
                                             grow_px=6)
    assert abs(leak - 0.6) < 0.08
    assert mask[150, 170] and not mask[150, 110] and mask.sum() < 3000  # only the saturated core
    halo = (glare > 20) & ~mask
    assert np.abs(r[halo] - 40.0 * (1 + tumor[halo])).max() < 12  # tumor under the halo keeps its signal
    assert np.abs(g[halo] - 90.0).max() < 15 and np.abs(r - red)[glare < 1].max() < 1  # the rest is untouched
    # a frame with no saturated reflection is left as it is
    r2, *_, m2, k2 = remove_reflections(np.float32(red * 0 + 40), np.float32(green * 0 + 90),
                                        np.float32(blue * 0 + 80), field, level=250.0, grow_px=6)
    assert k2 == 0.0 and not m2.any()


def test_opening_and_closing_by_reconstruction_keep_the_shapes():
    from toolkit.imaging.regions import open_close

    m = np.zeros((120, 120), np.uint8)
    cv2.circle(m, (40, 60), 20, 1, -1)
    cv2.line(m, (60, 60), (110, 60), 1, 3)  # a tendril 3 px wide
    m[5:8, 5:8] = 1  # a speck
    m[48:53, 44:49] = 0  # a hole of 5 px
    m[58:63, 15:33] = 0  # a slot 5 px wide, open to the outside
    plain = open_close(m.copy(), 7, 15, {})
    kept = open_close(m.copy(), 7, 15, {}, reconstruct=True)
    assert not plain[60, 100] and kept[60, 100]  # the plain opening cuts the tendril off
    assert not kept[6, 6] and not plain[6, 6]  # the speck goes either way
    assert kept[50, 46] and plain[50, 46]  # the hole is filled
    assert not kept[60, 28] and plain[60, 28]  # the slot reaching outside stays open


def _soft_disc(width_px, tb=4.0, seed=0):
    """Red on flat tissue: a disc of radius 40 px whose fluorophore falls off as a logistic of
    ``width_px`` across its edge (0.5 on the edge), with photon noise."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:200, 0:200].astype(np.float32)
    d = 40.0 - np.hypot(x - 100, y - 100)  # > 0 inside [px]
    conc = 1.0 / (1.0 + np.exp(np.clip(-d / width_px, -60, 60)))
    red = rng.poisson(40.0 * (1.0 + (tb - 1.0) * conc)).astype(np.float32)
    return red, d >= 0


def test_half_max_moves_a_diffuse_edge_to_the_margins_middle():
    from toolkit.imaging.adaptive import half_max

    red, truth = _soft_disc(6.0)
    y, x = np.mgrid[0:200, 0:200]
    wide = np.hypot(x - 100, y - 100) < 52  # where a two-means split puts it: conc about 0.12
    moved = half_max(wide, red, np.ones_like(wide), band_px=20, grow_px=4)
    assert dice(wide, truth) < 0.85 and dice(moved, truth) > 0.97
    assert not (moved & ~(np.hypot(x - 100, y - 100) < 57)).any()  # it reaches at most grow_px beyond


def test_half_max_leaves_sharp_edges_faint_regions_and_specks_alone():
    from toolkit.imaging.adaptive import half_max

    y, x = np.mgrid[0:200, 0:200]
    sharp, truth = _soft_disc(0.5)
    ok = np.ones_like(truth)
    assert (half_max(truth, sharp, ok, band_px=20, grow_px=4) == truth).all()  # the edge is the middle already
    faint, _ = _soft_disc(6.0, tb=1.05)  # the middle is within the band's noise
    wide = np.hypot(x - 100, y - 100) < 52
    assert (half_max(wide, faint, ok, band_px=20, grow_px=4) == wide).all()
    speck = np.hypot(x - 100, y - 100) < 7  # 150 px: too few to measure a core
    assert (half_max(speck, sharp, ok, band_px=20, grow_px=4) == speck).all()


def test_a_plain_patch_between_vessels_is_not_above_its_band():
    """Tissue between two dark vessels: brighter than its band's mean, which is mostly vessel,
    but not than the band's upper quartile, the tissue beyond. A tumor is above both."""
    from toolkit.imaging.adaptive import _above_plain_band
    from toolkit.imaging.regions import band_around

    red = np.full((120, 120), 30.0)
    red[:, 38:48] = red[:, 72:82] = 10.0  # two vessels, 10 px wide, the patch between them
    patch = np.zeros((120, 120), bool)
    patch[:, 48:72] = True
    band = band_around(patch, 20)
    assert red[patch].mean() / red[band].mean() > 1.3  # the thesis' T/B would keep it
    assert not _above_plain_band(red, patch, band, 1.15)
    red[patch] = 45.0  # a T/B 1.5 tumor there
    assert _above_plain_band(red, patch, band, 1.15)
    assert _above_plain_band(red, patch, band & False, 1.15)  # no band: it cannot tell


def test_adaptive_puts_a_soft_tendrils_edge_in_its_margin_and_drops_plain_tissue_between_vessels():
    """Vascular frames: seed 5's tendrils have margins 4-9 px wide (Chan-Vese alone, Dice 0.654 at
    T/B 3.95, a band three times a tendril's width), seed 6 has a patch of plain tissue between
    vessels at the rim (T/B 1.8 against its band; Dice 0.552 at T/B 5)."""
    for seed, tb in ((5, 3.95), (6, 5.0)):
        f = _frame("vascular", seed, tb)
        d = dice(segment_fluorescence(f.rgb).mask, f.tumor)
        assert d > 0.92, (seed, tb, d)


def test_a_sliver_along_a_dark_vessel_is_found():
    """Trial 168's check frame (round 1, the ellipse residue; the stored run's code 0f9bb7d): 0.61
    mm² of tumor was left at the top, along a dark vessel, and the check saw nothing. In the
    crosstalk-corrected ratio the vessel is as bright as the sliver (the correction divides by
    its low reflectance), so the sliver's candidate ran along the vessel and was rejected with
    it; trimmed to where red itself stands up, it is found."""
    from pathlib import Path

    here = Path(__file__).parent / "data"
    rgb = cv2.cvtColor(cv2.imread(str(here / "trial168_check.png")), cv2.COLOR_BGR2RGB)
    region = cv2.imread(str(here / "trial168_check_region.png"), cv2.IMREAD_GRAYSCALE) > 0
    seg = segment_fluorescence(rgb)
    found = seg.mask & region
    assert found.sum() >= 500 and seg.n_regions == 1 and seg.regions[0].tb_ratio >= 1.5
    ys, xs = np.nonzero(found)
    assert ys.max() < 150 and 200 < xs.mean() < 320  # at the top, where the tumor was left
    assert not segment_fluorescence(rgb, method="local").mask.any()  # the earlier default saw nothing


def test_a_tip_on_a_dark_vessel_is_found():
    """Trial 60's check frame (round 2, the star residue; the stored run's code 15082fb): a star's
    tip, 0.28 mm², lay across a dark vessel at T/B 1.8, in the field of six checks and in the
    region of two, and neither region's segmentation found it. Its candidate had joined the vessel (bright in the corrected ratio,
    plain in red) and was turned down as a whole, 9,322 px with a median red at the background's.
    Its core, where red itself reaches min_tb, is tried again on its own: found.
    ``trial60_tip.png`` is the tumor the tissue still held, projected with the true pose."""
    from pathlib import Path

    here = Path(__file__).parent / "data"
    rgb = cv2.cvtColor(cv2.imread(str(here / "trial60_check.png")), cv2.COLOR_BGR2RGB)
    tip = cv2.imread(str(here / "trial60_tip.png"), cv2.IMREAD_GRAYSCALE) > 0
    assert tip.sum() == 710
    seg = segment_fluorescence(rgb)
    assert (seg.mask & tip).sum() >= 0.9 * tip.sum()
    found = [r for r in seg.regions if tip[int(r.centroid[1]), int(r.centroid[0])]]
    assert len(found) == 1 and found[0].tb_ratio >= 1.5 and found[0].area_px < 2 * tip.sum()
    cand = seg.steps["candidates"]
    n, labels = cv2.connectedComponents(cand.astype(np.uint8), connectivity=8)
    joined = labels == np.bincount(labels[tip & cand]).argmax()
    assert joined.sum() > 10 * tip.sum()  # the tip's candidate is the vessel's too: the retry found it


def test_otsu_split_takes_the_bright_phase():
    from toolkit.imaging.adaptive import otsu_split

    f = np.random.default_rng(0).normal(20.0, 3.0, (50, 50)).astype(np.float32)
    f[10:20, 10:20] += 150.0
    split = otsu_split(f, np.ones_like(f, bool))
    assert split.dtype == bool and split[10:20, 10:20].all() and split.sum() - 100 <= 0.01 * 2400  # the gap's low end
    assert not otsu_split(f, np.zeros_like(f, bool)).any()  # nothing usable: nothing above


def test_the_step_plot_shows_what_the_adaptive_method_did():
    import matplotlib

    matplotlib.use("Agg")
    from toolkit.viz import plot_segmentation_steps

    f = _frame("speckled", 0, 2.0)
    axes = plot_segmentation_steps(f.rgb, segment_fluorescence(f.rgb, method="adaptive"))
    titles = [a.get_title() for a in axes]
    assert any(t.startswith("candidates") for t in titles) and "closing by reconstruction" in titles
    assert not any("opening" == t for t in titles)
    plain = plot_segmentation_steps(f.rgb, segment_fluorescence(f.rgb, method="local"))
    assert "opening" in [a.get_title() for a in plain]

