"""The region helpers work on the bounding box of a mask's pixels only (for speed). Each must give
what OpenCV gives on the whole frame: the references here are the plain whole-frame calls."""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from toolkit.imaging.adaptive import near_glare
from toolkit.imaging.regions import components, open_close, parts_holding, structuring_disc


def _whole_parts(mask, seed, keep_border=False):
    n, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    keep[labels[seed & mask]] = True
    if keep_border:
        for edge in (labels[0], labels[-1], labels[:, 0], labels[:, -1]):
            keep[edge] = True
    keep[0] = False
    return keep[labels]


def _whole_open_close(mask, open_px, close_px):
    """The opening and closing by reconstruction, on the whole frame."""
    m = mask.astype(bool)
    if open_px > 1:
        m = _whole_parts(m, cv2.erode(m.astype(np.uint8), structuring_disc(open_px)) > 0)
    if close_px > 1:
        bg = ~m
        m = ~_whole_parts(bg, cv2.erode(bg.astype(np.uint8), structuring_disc(close_px)) > 0, keep_border=True)
    return m


@st.composite
def masks(draw):
    """Sparse masks of a few blobs, holes and lines, anywhere (also on the frame's edges)."""
    h, w = draw(st.integers(8, 70)), draw(st.integers(8, 70))
    m = np.zeros((h, w), np.uint8)
    for _ in range(draw(st.integers(0, 6))):
        kind = draw(st.sampled_from(["disc", "ring", "line", "dot"]))
        x, y = draw(st.integers(-5, w + 4)), draw(st.integers(-5, h + 4))
        r = draw(st.integers(1, 12))
        if kind == "disc":
            cv2.circle(m, (x, y), r, 1, -1)
        elif kind == "ring":
            cv2.circle(m, (x, y), r + 2, 1, draw(st.integers(1, 3)))
        elif kind == "line":
            cv2.line(m, (x, y), (draw(st.integers(0, w)), draw(st.integers(0, h))), 1, draw(st.integers(1, 2)))
        else:
            m[min(max(y, 0), h - 1), min(max(x, 0), w - 1)] = 1
    return m.astype(bool)


@settings(max_examples=300, deadline=None)
@given(masks())
def test_components_match_opencv_on_the_whole_frame(mask):
    n, labels, stats, cents = components(mask)
    n0, labels0, stats0, cents0 = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    assert n == n0
    np.testing.assert_array_equal(labels, labels0)  # the same numbering, not only the same parts
    np.testing.assert_array_equal(stats[1:], stats0[1:])
    np.testing.assert_allclose(cents[1:], cents0[1:], rtol=0, atol=1e-9)
    assert stats[0, cv2.CC_STAT_AREA] == stats0[0, cv2.CC_STAT_AREA]


@settings(max_examples=300, deadline=None)
@given(masks(), masks(), st.booleans())
def test_parts_holding_matches_the_whole_frame(mask, seed, keep_border):
    if seed.shape != mask.shape:
        seed = np.resize(seed, mask.shape)
    np.testing.assert_array_equal(parts_holding(mask, seed, keep_border=keep_border),
                                  _whole_parts(mask, seed, keep_border))


@settings(max_examples=300, deadline=None)
@given(masks(), st.sampled_from([0, 3, 5, 7]), st.sampled_from([0, 5, 9, 15]))
def test_open_close_by_reconstruction_matches_the_whole_frame(mask, open_px, close_px):
    got = open_close(mask.astype(np.uint8), open_px, close_px, {}, reconstruct=True)
    np.testing.assert_array_equal(got, _whole_open_close(mask, open_px, close_px))


@settings(max_examples=200, deadline=None)
@given(masks(), st.sampled_from([1.0, 4.5, 20.0]))
def test_near_glare_matches_the_whole_frame_distance(glare, reach):
    whole = cv2.distanceTransform((~glare).astype(np.uint8), cv2.DIST_L2, 3) <= reach
    if not glare.any():
        whole[:] = False  # OpenCV's distance to no pixel at all is large, not 0
    np.testing.assert_array_equal(near_glare(glare, reach), whole)


def test_by_hand():
    """Two blobs and a ring with a hole in a 30 x 30 frame, checked by hand."""
    m = np.zeros((30, 30), bool)
    m[3:6, 20:24] = True  # 12 px, top right
    m[10:20, 2:12] = True  # 100 px
    m[13:16, 5:8] = False  # a 9 px hole in it
    n, labels, stats, cents = components(m)
    assert n == 3
    assert stats[1].tolist() == [20, 3, 4, 3, 12] and stats[2].tolist() == [2, 10, 10, 10, 91]
    assert labels[4, 21] == 1 and labels[10, 2] == 2 and labels[14, 6] == 0
    seed = np.zeros_like(m)
    seed[19, 11] = True
    assert parts_holding(m, seed).sum() == 91
    filled = open_close(m.astype(np.uint8), 0, 5, {}, reconstruct=True)
    assert filled.sum() == 12 + 100  # the hole filled, the notch-free blobs kept
    assert not components(np.zeros((5, 5), bool))[1].any()


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (7, 1)])
def test_thin_frames(shape):
    m = np.ones(shape, bool)
    n, labels, stats, _ = components(m)
    assert n == 2 and labels.all() and stats[1, cv2.CC_STAT_AREA] == m.size
    assert parts_holding(m, m).all()
