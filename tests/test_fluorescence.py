"""The SFE's fluorescence mode (thesis sections 4.2.3-4.2.4)."""

import numpy as np
import pytest

from toolkit.geometry import look_at
from toolkit.phantom import load_phantom
from toolkit.sim import HeightField, render_view
from toolkit.imaging import FluorescenceModel as Fluorescence
from toolkit.sim.sfe import SfeOptics


@pytest.fixture(scope="module")
def scene():
    phantom = load_phantom()
    field = HeightField(phantom)
    optics = SfeOptics()
    dot = phantom.residues[0]
    T = look_at(dot.centroid + [1.0, -1.0, 12.0], dot.centroid)
    return phantom, field, optics, T


def render(scene, **kwargs):
    _, field, optics, T = scene
    fl = Fluorescence(**kwargs)
    r = render_view(field, T, optics.intrinsics, fov_radius_px=optics.fov_radius_px, fluorescence=fl)
    conc = np.zeros(r.hit.shape, np.float32)
    conc[r.hit] = field.fluorophore_at(r.points[r.hit][:, 0], r.points[r.hit][:, 1])
    return r, conc


def test_tumor_to_background_ratio_in_the_red_channel(scene):
    for tb in (1.5, 3.0, 6.0):
        r, conc = render(scene, tb_ratio=tb, salt_pepper=0.0, background_variation=0.0)
        red = r.image[..., 0].astype(float)
        calm = r.hit & (r.specular < 1e-3)
        tumor = red[calm & (conc > 0.99)].mean()
        background = red[calm & (conc < 0.01)].mean()
        assert tumor / background == pytest.approx(tb, rel=0.25)


def test_reflections_saturate_blue_and_green_and_leak_into_red(scene):
    r, conc = render(scene, salt_pepper=0.0)
    glare = r.specular > 0.8
    assert glare.sum() > 50
    img = r.image.astype(int)
    assert np.all(img[glare][:, 1] >= 250) and np.all(img[glare][:, 2] >= 250)
    off_tumor = glare & (conc < 0.01)
    background = img[r.hit & (r.specular < 1e-3) & (conc < 0.01)][:, 0].mean()
    assert img[off_tumor][:, 0].mean() > 2 * background  # leaked glare looks like fluorescence


def test_salt_and_pepper_noise(scene):
    r, _ = render(scene, salt_pepper=0.02)
    img = r.image[r.hit]
    impulses = np.all(img == 0, axis=1) | np.all(img == 255, axis=1)
    assert impulses.mean() == pytest.approx(0.02, abs=0.006)


def test_ablated_tumor_stops_fluorescing(scene):
    phantom, field, optics, T = scene
    local = HeightField(phantom)
    local.set_tumor(np.zeros(phantom.labels.shape, bool))
    r = render_view(local, T, optics.intrinsics, fov_radius_px=optics.fov_radius_px,
                    fluorescence=Fluorescence(salt_pepper=0.0, background_variation=0.0))
    red = r.image[..., 0][r.hit & (r.specular < 1e-3)].astype(float)
    assert red.std() < 0.2 * red.mean()  # just background now
