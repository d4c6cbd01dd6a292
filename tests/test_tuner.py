"""The segmentation tuner on a user's own image, driven from code as a user drives its widgets."""

import cv2
import numpy as np
import pytest

from toolkit.imaging import dice, make_fluorescence_image, segment_fluorescence
from toolkit.viz import SegmentationTuner
from toolkit.viz.tuner import TUNER_GROUPS


@pytest.fixture
def own(tmp_path):
    """A user's image on disk (16 bit, as a lab's camera writes it) and its truth mask."""
    g = make_fluorescence_image(7, tb_ratio=3.0, size=256)
    cv2.imwrite(str(tmp_path / "mine.tif"), (g.rgb.astype(np.uint16) * 257)[..., ::-1])
    cv2.imwrite(str(tmp_path / "mine_truth.png"), g.tumor.astype(np.uint8) * 255)
    return tmp_path, g


def test_every_option_has_a_widget_in_a_group():
    t = SegmentationTuner()
    grouped = [k for keys in TUNER_GROUPS.values() for k in keys]
    assert sorted(grouped) == sorted(t.defaults) and len(grouped) == len(set(grouped)) == 21
    widgets = t._make_widgets()
    assert set(widgets) == set(t.defaults)


def test_the_widgets_resegment_your_image_not_the_generated_one(own):
    d, g = own
    other = make_fluorescence_image(1, tb_ratio=5.0, size=200)
    t = SegmentationTuner(other)
    t.widget()  # built as in a notebook
    assert t.result["dice"] is not None
    t.set_image(d / "mine.tif")  # a path, 16 bit: no truth yet
    assert t.image.dtype == np.uint16 and t.result["dice"] is None and t.result["regions"] >= 1
    assert "no truth mask" in t.summary() and "T/B" in t.summary()
    t.set_truth(d / "mine_truth.png")
    first = t.result["dice"]
    assert first == pytest.approx(dice(segment_fluorescence(t.image).mask, g.tumor))
    t._widgets["nu"].value = 15000.0  # a slider moved: this image is segmented again
    assert t.values["nu"] == 15000.0 and t.result["area_px"] < np.count_nonzero(segment_fluorescence(t.image).mask)
    t._widgets["open_px"].value = 4  # an even window becomes odd
    assert t.values["open_px"] == 5
    t._widgets["fov"].value = None  # the whole image as the field
    assert t.values["fov"] is None and t.result["segmentation"].field.all()


def test_the_export_is_the_options_file_the_commands_take(own, tmp_path):
    d, _ = own
    t = SegmentationTuner(d / "mine.tif", truth=d / "mine_truth.png")
    t.set(min_tb=1.5, close_px=11, method="adaptive")
    assert t.options == {"min_tb": 1.5, "close_px": 11}
    path = t.export(tmp_path / "tuned.json")
    again = segment_fluorescence(t.image, options=path)
    assert np.array_equal(again.mask, t.result["segmentation"].mask)


def test_the_devices_meet_their_protocols(own):
    from toolkit.sensors import Cameras, Sfe, SfeSource, Tracker, VideoStereo
    from toolkit.sim import World

    with World(seed=0) as w:
        assert isinstance(w.stereo, Cameras) and isinstance(w, Sfe) and isinstance(w.stereo_tracker(), Tracker)
    assert all(callable(getattr(c, "capture", None)) for c in (VideoStereo, SfeSource))
    assert not isinstance(object(), Tracker)


def test_bad_images_are_refused_by_name(tmp_path):
    t = SegmentationTuner(make_fluorescence_image(1, size=128))
    with pytest.raises(ValueError, match="RGBA"):
        t.set_image(np.zeros((64, 64, 4), np.uint8))
    with pytest.raises(FileNotFoundError, match="no such file"):
        t.set_image(tmp_path / "missing.png")
    with pytest.raises(ValueError, match="truth must have the image's shape"):
        t.set_truth(np.zeros((10, 10), bool))
    with pytest.raises(ValueError, match="unknown segmentation option"):
        t.set(nu2=3)
