"""Tumor segmentation of SFE frames (thesis section 4.2, Fig. 4.4, and section 6.1.1).

:func:`segment_fluorescence` runs the thesis' routine on a fluorescence frame:

1. crosstalk correction of the red channel (eqs. 4.13-4.14);
2. a 3 x 3 median against impulse noise;
3. Chan-Vese (eq. 4.12);
4. the zero crossing of Φ as a mask;
5. a 7 x 7 opening, then a 15 x 15 closing, against outliers;
6. the final contours;
7. per region, the T/B ratio against a 20-pixel band outside it (Fig. 4.9).

``method="thesis"`` does exactly that. ``method="local"`` adds three steps that the thesis'
discussion asks for: saturated laser reflections are masked out before Chan-Vese (Fig. 4.6), the
background autofluorescence is normalised by a smooth fit across the field, so the tumor stands
out by its T/B rather than its absolute brightness, and regions below ``min_tb`` are dropped, so
an image without tumor gives no regions. The default, ``method="adaptive"`` (:mod:`.adaptive`,
issue 31), also takes its thresholds from the frame: the reflections' leak into red measured and
subtracted, Chan-Vese from the frame's own Otsu split and then in each region's own window. It
holds on image families the others were not tuned on (docs/imaging.md).

The steps it shares with other methods live in :mod:`.regions` (the result types, the opening
and closing, regions and T/B), the field of view in :mod:`.field`, and the local method's
reflections and background in :mod:`.glare`. :func:`~.color.segment_color` segments colour
frames.
"""

from __future__ import annotations

import inspect

import cv2
import numpy as np

from .._validate import as_finite_float, as_int, as_positive_float
from ._image import as_image
from .chan_vese import chan_vese
from .field import find_field, resolve_field
from .fluorescence import correct_crosstalk_channels
from .adaptive import half_max, otsu_split, per_region
from .glare import fill_glare, fit_background, glare_mask, remove_reflections
from .options import SEGMENTATION_OPTIONS, segmentation_options
from .regions import Segmentation, check_sizes, open_close, regions_from_mask

__all__ = ["METHODS", "segment_fluorescence"]

#: the segmentation routines :func:`segment_fluorescence` runs
METHODS = ("local", "thesis", "adaptive")


def segment_fluorescence(rgb, *, method: str = "adaptive", mu: float = 1.0, nu: float = 125.0, lambda1: float = 2.0,
                         lambda2: float = 2.1, dt: float = 0.1, max_iter: int = 10, tol: float = 0.1,
                         init="circle", init_size_px: float = 50.0, b: float = 0.7, g: float = 0.3,
                         median_px: int = 3, open_px: int = 7, close_px: int = 15, band_px: int = 20,
                         min_area_px: int = 50, min_tb: float | None = 1.3, glare_level: float = 250.0,
                         glare_grow_px: int = 6, fov="auto", options=None) -> Segmentation:
    """Tumor regions in an mmSFE fluorescence frame (thesis Fig. 4.4).

    Parameters
    ----------
    rgb : (H, W, 3) or (H, W) array_like
        The frame: RGB with red the fluorescence channel, or the fluorescence channel alone
        (then without crosstalk correction and reflection masking). uint8, uint16 or float.
    method : {"local", "thesis", "adaptive"}
        ``"thesis"`` runs the routine of Fig. 4.4 as published. ``"local"`` also masks
        saturated reflections, normalises the background autofluorescence across the field,
        and drops regions with T/B below ``min_tb``. ``"adaptive"`` (default) is ``"local"`` with its
        thresholds taken from the frame (:mod:`.adaptive`): reflections removed by a leak
        model measured on the frame (:func:`.glare.remove_reflections`) rather than masked with
        their halo, Chan-Vese started from the frame's Otsu split, then run again in each
        region's own window, and an opening by reconstruction that keeps thin tendrils.
    mu, nu, lambda1, lambda2, dt, tol, init, init_size_px
        Chan-Vese parameters (see :func:`chan_vese`); the defaults are the thesis'.
        ``"adaptive"`` starts from the frame's own split, not from ``init``.
    max_iter : int
        Chan-Vese iterations; the thesis ran at most 10 per frame for its timing.
    b, g : float
        Crosstalk weights of blue and green (eq. 4.13).
    median_px, open_px, close_px : int
        Median window, opening and closing sizes [pixels]; 0 switches a step off.
    band_px : int
        Width of the background band for T/B [pixels].
    min_area_px : int
        Regions smaller than this are dropped.
    min_tb : float or None
        Not ``"thesis"``: regions with a lower T/B ratio are background.
    glare_level : float
        Not ``"thesis"``: blue and green both at least this (8-bit scale) mark a reflection
        (``"adaptive"``: either of them, since one saturated channel hides the glare's size).
    glare_grow_px : int
        Margin added around reflections [pixels].
    fov : "auto", None or (H, W) bool array_like
        The field of view: found from the black border (``"auto"``), the whole image
        (``None``), or given.
    options : dict or path, optional
        Options from a file (the tuner's export, :mod:`toolkit.imaging.options`): each one it
        names replaces the default of a keyword left at its default; a keyword given here
        with another value wins.

    Returns
    -------
    Segmentation
        Mask, contours, per-region T/B, area and centroid, and the intermediate images in
        ``steps``: ``corrected``, ``smoothed``, ``normalised`` (not thesis), ``glare`` (not
        thesis), ``leak`` (adaptive: the red leak per grey level of glare), ``chan_vese`` (a
        :class:`ChanVeseResult`), ``candidates`` (adaptive), ``zero_crossing``, ``opened``,
        ``closed`` and ``final``.

    Examples
    --------
    >>> from toolkit.imaging import dice, make_fluorescence_image
    >>> img = make_fluorescence_image(1, tb_ratio=4.0, size=256)
    >>> seg = segment_fluorescence(img.rgb)
    >>> seg.n_regions >= 1 and dice(seg.mask, img.tumor) > 0.85
    True
    """
    if options is not None:
        given = {k: v for k, v in locals().items() if k not in ("rgb", "options")}  # the keywords, as called
        loaded = segmentation_options(options)
        for k, v in loaded.items():
            if isinstance(given[k], str) or given[k] is None or np.isscalar(given[k]):
                if given[k] == SEGMENTATION_OPTIONS[k]:
                    given[k] = v
        return segment_fluorescence(rgb, **given)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    img = as_image(rgb, "rgb", min_size=16)
    median_px, open_px, close_px, min_area_px = check_sizes(median_px, open_px, close_px, min_area_px)
    band_px = as_int(band_px, "band_px", min=1)
    if min_tb is not None:
        min_tb = as_finite_float(min_tb, "min_tb")
    glare_level = as_finite_float(glare_level, "glare_level")
    glare_grow_px = as_int(glare_grow_px, "glare_grow_px", min=0)
    as_positive_float(init_size_px, "init_size_px")

    shape = img.shape[:2]
    field = resolve_field(fov, shape)
    if field is None:
        field = find_field(img)
    if not field.any():
        raise ValueError("rgb has no field of view: the image is black")
    steps: dict = {}
    exclude = np.zeros(shape, bool)
    if img.ndim == 3:
        red, green, blue = cv2.split(img)
        if method == "adaptive":
            red, green, blue, exclude, leak = remove_reflections(red, green, blue, field, level=glare_level,
                                                                 grow_px=glare_grow_px)
            steps["leak"] = leak
        corrected = correct_crosstalk_channels(red, green, blue, b=as_finite_float(b, "b"), g=as_finite_float(g, "g"))
    else:
        red = img
        corrected = img
    steps["corrected"] = corrected

    def smooth(x):
        if median_px <= 1:
            return x
        if median_px <= 5:
            return cv2.medianBlur(x, median_px)
        return cv2.medianBlur(np.clip(x, 0, 255).astype(np.uint8), median_px).astype(np.float32)

    smoothed = smooth(corrected)
    red_s = smooth(red) if img.ndim == 3 else smoothed
    steps["smoothed"] = smoothed

    valid = field.copy()
    if method != "thesis":
        if img.ndim == 3 and method == "local":
            exclude = glare_mask(green, blue, field, level=glare_level, grow_px=glare_grow_px)
        steps["glare"] = exclude
        usable = valid & ~exclude
        if not usable.any():
            raise ValueError("rgb has no usable pixels: the field is all reflection")
        background = fit_background(smoothed, usable)
        feature = cv2.divide(smoothed, cv2.max(background, 1e-3))
        ratio = feature.copy() if method == "adaptive" else None  # the background ratio itself
        # a robust 8-bit scale: background 1 maps to 0, the brightest 0.5 % saturate
        top = float(np.percentile(feature[::4, ::4][usable[::4, ::4]], 99.5))
        k = 255.0 / max(top - 1.0, 0.5)
        feature *= k
        feature -= k
        np.clip(feature, 0, 255, out=feature)
        feature[exclude] = 0.0  # reflections are decided after Chan-Vese, from the tumor around them
        steps["normalised"] = feature
    else:
        feature = smoothed

    adaptive = method == "adaptive"
    if adaptive:  # Chan-Vese in each region's own window, from the frame's own split
        red_ratio = red_s / fit_background(red_s.astype(np.float32), usable) if img.ndim == 3 else None
        zero, cv = per_region(feature, ratio, otsu_split(feature, usable), usable, red=red_s, band_px=band_px,
                              open_px=open_px, min_tb=min_tb, steps=steps, red_ratio=red_ratio, glare=exclude, mu=mu, nu=nu,
                              lambda1=lambda1, lambda2=lambda2, dt=dt, max_iter=max_iter, tol=tol)
        steps["chan_vese"] = cv
    else:
        cv = chan_vese(feature, mu=mu, nu=nu, lambda1=lambda1, lambda2=lambda2, dt=dt, max_iter=max_iter, tol=tol,
                       init=init, init_size_px=init_size_px, mask=valid)
        steps["chan_vese"] = cv
        zero = cv.mask
        if cv.c1 < cv.c2:  # the level set settled with the dim phase inside: tumor is the bright one
            zero = valid & ~zero
    steps["zero_crossing"] = zero
    # adaptive: every region already holds a candidate that survived the opening, so only the closing is left
    closed = open_close(zero.astype(np.uint8), 0 if adaptive else open_px, close_px, steps, reconstruct=adaptive) & valid
    if adaptive and img.ndim == 3:  # diffuse margins: the edge at the margin's middle, on the emission itself
        moved = half_max(closed, red_s, usable, band_px=band_px)
        if moved is not closed:
            closed = open_close(moved.astype(np.uint8), 0, close_px, {}, reconstruct=True) & valid
    if exclude.any():
        closed = fill_glare(closed, exclude)
    steps["closed"] = closed
    return regions_from_mask(closed, field, red_s=red_s, corrected=smoothed if img.ndim == 3 else None, exclude=exclude,
                       band_px=band_px, min_area_px=min_area_px, min_tb=None if method == "thesis" else min_tb,
                       method=method, steps=steps)


SEGMENTATION_OPTIONS.update({k: p.default for k, p in inspect.signature(segment_fluorescence).parameters.items()
                             if p.kind is p.KEYWORD_ONLY and k != "options"})
