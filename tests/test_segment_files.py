"""Segmentation on a user's own files: the options file and ``python -m toolkit.imaging segment``."""

import json

import cv2
import numpy as np
import pandas as pd
import pytest

from toolkit.imaging import dice, make_fluorescence_image, save_segmentation_options, segment_fluorescence
from toolkit.imaging.__main__ import main
from toolkit.procedure import ProcedureOptions


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    d = tmp_path_factory.mktemp("imgs")
    truth = {}
    for k, tb in enumerate((2.5, 4.0)):
        img = make_fluorescence_image(10 + k, tb_ratio=tb, size=256)
        cv2.imwrite(str(d / f"frame_{k}.png"), img.rgb[..., ::-1])
        truth[f"frame_{k}"] = img
    deep = make_fluorescence_image(20, tb_ratio=3.0, size=256)
    cv2.imwrite(str(d / "deep.tif"), (deep.rgb.astype(np.uint16) * 257)[..., ::-1])  # the same frame, 16 bit
    truth["deep"] = deep
    return d, truth


def test_an_options_file_reaches_the_segmentation_and_the_procedure(tmp_path, images):
    _, truth = images
    img = truth["frame_1"].rgb
    path = save_segmentation_options({"method": "thesis", "min_area_px": 80}, tmp_path / "tuned.json")
    assert json.loads(path.read_text()) == {"method": "thesis", "min_area_px": 80}
    seg = segment_fluorescence(img, options=path)
    assert seg.method == "thesis"
    same = segment_fluorescence(img, method="thesis", min_area_px=80)
    assert np.array_equal(seg.mask, same.mask)
    assert segment_fluorescence(img, options=path, method="adaptive").method == "thesis"  # the default gives way
    opts = ProcedureOptions(segmentation_options=path)
    assert opts.segmentation_options == {"method": "thesis", "min_area_px": 80}
    (tmp_path / "bad.json").write_text('{"min_area": 3}')
    with pytest.raises(ValueError, match=r"options.segmentation_options: .*bad.json: unknown segmentation option"):
        ProcedureOptions(segmentation_options=tmp_path / "bad.json")
    with pytest.raises(ValueError, match="min_area_px must be a number"):
        segment_fluorescence(img, options={"min_area_px": "big"})


def test_the_batch_command_writes_masks_and_regions(tmp_path, images, capsys):
    d, truth = images
    code = main(["segment", str(d / "*"), "--out", str(tmp_path / "out"), "--quiet"])
    assert code == 0
    for stem, img in truth.items():
        mask = cv2.imread(str(tmp_path / "out" / f"{stem}_mask.png"), cv2.IMREAD_GRAYSCALE) > 0
        assert dice(mask, img.tumor) > 0.85, stem
    regions = pd.read_csv(tmp_path / "out" / "regions.csv")
    assert set(regions["image"]) == {"frame_0.png", "frame_1.png", "deep.tif"}
    big = regions.sort_values("area_px").groupby("image").tail(1).set_index("image")
    assert big.loc["frame_1.png", "tb_ratio"] > big.loc["frame_0.png", "tb_ratio"]  # T/B 4 against 2.5
    assert "3 of 3 file(s) segmented" in capsys.readouterr().out


def test_the_batch_command_names_what_is_wrong(tmp_path, images, capsys):
    d, _ = images
    (tmp_path / "tuned.json").write_text("{nope")
    for argv, says in ((["segment", str(tmp_path / "none*.png"), "--out", str(tmp_path / "o")], "no image or video matches"),
                       (["segment", str(d), "--out", str(tmp_path / "o"), "--options", str(tmp_path / "tuned.json")],
                        "tuned.json is not a segmentation options file")):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0], err
    rgba = tmp_path / "rgba"
    rgba.mkdir()
    cv2.imwrite(str(rgba / "a.png"), np.zeros((64, 64, 4), np.uint8))
    cv2.imwrite(str(rgba / "b.png"), make_fluorescence_image(1, size=128).rgb[..., ::-1])
    assert main(["segment", str(rgba), "--out", str(tmp_path / "o2"), "--quiet"]) == 1  # the good one is written
    out = capsys.readouterr()
    assert "a.png" in out.err and "RGBA" in out.err and (tmp_path / "o2" / "b_mask.png").is_file()
