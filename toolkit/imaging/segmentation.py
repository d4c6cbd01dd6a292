"""Tumor segmentation of SFE frames (thesis section 4.2, Fig. 4.4, and section 6.1.1).

:func:`segment_fluorescence` runs the thesis' routine on a fluorescence frame:

1. crosstalk correction of the red channel (eqs. 4.13-4.14);
2. a 3 x 3 median against impulse noise;
3. Chan-Vese (eq. 4.12);
4. the zero crossing of Φ as a mask;
5. a 7 x 7 opening, then a 15 x 15 closing, against outliers;
6. the final contours;
7. per region, the T/B ratio against a 20-pixel band outside it (Fig. 4.9).

``method="thesis"`` does exactly that. The default ``method="local"`` adds three steps that
the thesis' discussion asks for: saturated laser reflections are masked out before Chan-Vese
(Fig. 4.6), the background autofluorescence is normalised by a smooth fit across the field, so
the tumor stands out by its T/B rather than its absolute brightness, and regions below
``min_tb`` are dropped, so an image without tumor gives no regions.

:func:`segment_color` finds the green lotion residues of the visible-light phantom (§6.1.1) by
their hue.

Both handle the SFE's circular field of view: pixels outside it are never segmented and never
count as background.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field as dc_field
from types import MappingProxyType

import cv2
import numpy as np

from .._validate import as_finite_float, as_int, as_positive_float
from ._image import as_image
from .chan_vese import chan_vese
from .fluorescence import correct_crosstalk_channels

__all__ = ["Region", "Segmentation", "field_of_view", "segment_color", "segment_fluorescence", "tb_ratio"]


@dataclass(frozen=True, eq=False)
class Region:
    """One segmented region of a frame.

    Attributes
    ----------
    label : int
        1, 2, ... in order of decreasing area.
    contour : (N, 2) float ndarray
        Outer contour, pixel coordinates (x right, y down), in order.
    area_px : int
        Pixels in the region.
    centroid : (2,) float ndarray
        Centroid (x, y) [pixels].
    tb_ratio : float
        Mean red (fluorescence) intensity inside over the mean in the ``band_px`` band outside,
        on the median-smoothed red channel; NaN for colour segmentation or without a band.
    tb_ratio_corrected : float
        The same on the crosstalk-corrected red channel (what the thesis reports, Fig. 4.9).
    """

    label: int
    contour: np.ndarray
    area_px: int
    centroid: np.ndarray
    tb_ratio: float
    tb_ratio_corrected: float


@dataclass(frozen=True, eq=False)
class Segmentation:
    """The tumor found in one frame.

    Attributes
    ----------
    mask : (H, W) bool ndarray
        Tumor pixels.
    contours : list of (N, 2) float ndarray
        Outer contour of every region, pixel (x, y), in the order of ``regions``.
    regions : tuple of Region
        Per region: contour, area, centroid and T/B ratio.
    field : (H, W) bool ndarray
        The field of view that was segmented.
    band : (H, W) bool ndarray
        The background bands the T/B ratios used (Fig. 4.9's grey).
    method : str
        Which routine made it.
    steps : mapping
        Intermediate images by name, in processing order (for teaching and tuning).
    """

    mask: np.ndarray
    contours: list
    regions: tuple
    field: np.ndarray
    band: np.ndarray
    method: str
    steps: MappingProxyType = dc_field(default_factory=lambda: MappingProxyType({}))

    @property
    def n_regions(self) -> int:
        return len(self.regions)

    @property
    def tb_ratios(self) -> np.ndarray:
        """T/B ratio of each region, (K,)."""
        return np.array([r.tb_ratio for r in self.regions], float)

    @property
    def areas_px(self) -> np.ndarray:
        """Area of each region [pixels], (K,)."""
        return np.array([r.area_px for r in self.regions], int)

    @property
    def centroids(self) -> np.ndarray:
        """Centroid (x, y) of each region [pixels], (K, 2)."""
        return np.array([r.centroid for r in self.regions], float).reshape(-1, 2)

    def to_frame(self):
        """The regions as a pandas DataFrame (one row per region)."""
        import pandas as pd

        return pd.DataFrame({
            "region": [r.label for r in self.regions],
            "area_px": [r.area_px for r in self.regions],
            "centroid_x": [float(r.centroid[0]) for r in self.regions],
            "centroid_y": [float(r.centroid[1]) for r in self.regions],
            "tb_ratio": [r.tb_ratio for r in self.regions],
            "tb_ratio_corrected": [r.tb_ratio_corrected for r in self.regions],
        }).set_index("region")


# --------------------------------------------------------------------------- helpers


def _seg_disc(size_px: int) -> np.ndarray:
    """An elliptical structuring element of the given width."""
    k = max(int(size_px), 1)
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))


def _seg_sizes(median_px, open_px, close_px, min_area_px):
    """The filter and morphology sizes, checked: an odd median window, non-negative sizes."""
    median_px = as_int(median_px, "median_px", min=0)  # sizes in pixels; 0 or 1 switch a step off
    if median_px > 1 and median_px % 2 == 0:
        raise ValueError(f"median_px must be odd, got {median_px}")
    return (median_px, as_int(open_px, "open_px", min=0), as_int(close_px, "close_px", min=0),
            as_int(min_area_px, "min_area_px", min=0))


def _seg_open_close(mask: np.ndarray, open_px: int, close_px: int, steps: dict) -> np.ndarray:
    """Fig. 4.4's outlier removal: an opening, then a closing (sizes 0 or 1 skip a step)."""
    if open_px > 1:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, _seg_disc(open_px))
    steps["opened"] = mask.astype(bool)
    if close_px > 1:
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, _seg_disc(close_px))
    return mask.astype(bool)


def field_of_view(image, *, threshold: float = 4.0) -> np.ndarray:
    """The SFE's circular field of view in a frame, or every pixel when there is none.

    A frame has a circular field when its four corners are black (mean below ``threshold``
    grey levels). The field is then the disc with the centre and area of the largest bright
    component, shrunk by two pixels so its rim is never mistaken for an edge; dark tissue inside
    stays in the field.

    Examples
    --------
    >>> img = np.zeros((64, 64), np.uint8)
    >>> yy, xx = np.mgrid[:64, :64]
    >>> img[(xx - 31.5) ** 2 + (yy - 31.5) ** 2 < 30 ** 2] = 100
    >>> fov = field_of_view(img)
    >>> bool(fov[32, 32]), bool(fov[0, 0]), bool(fov[32, 1])
    (True, False, False)
    """
    return _seg_fov(as_image(image), as_finite_float(threshold, "threshold")).copy()


def _seg_fov(img: np.ndarray, threshold: float = 4.0) -> np.ndarray:
    """:func:`field_of_view` on a checked float image; found on a 4x smaller copy, discs cached."""
    v = np.maximum(np.maximum(img[..., 0], img[..., 1]), img[..., 2]) if img.ndim == 3 else img
    h, w = v.shape
    c = max(2, min(h, w) // 20)
    corners = [v[:c, :c], v[:c, -c:], v[-c:, :c], v[-c:, -c:]]
    if max(float(k.mean()) for k in corners) >= threshold:
        key = (h, w)
    else:
        f = 4 if min(h, w) >= 64 else 1
        small = cv2.resize(v, (max(w // f, 1), max(h // f, 1)), interpolation=cv2.INTER_AREA)
        bright = (cv2.medianBlur(np.clip(small, 0, 255).astype(np.uint8), 3) >= threshold).astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(bright, connectivity=8)
        if n <= 1:
            return np.zeros((h, w), bool)
        k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        # fill holes (dark tissue) by taking the component's outer contour
        cs, _ = cv2.findContours((labels == k).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        m = cv2.moments(max(cs, key=cv2.contourArea))
        if m["m00"] <= 0:
            return np.zeros((h, w), bool)
        sx, sy = w / small.shape[1], h / small.shape[0]
        cx = (m["m10"] / m["m00"] + 0.5) * sx - 0.5
        cy = (m["m01"] / m["m00"] + 0.5) * sy - 0.5
        radius = np.sqrt(m["m00"] * sx * sy / np.pi) - 2.0
        key = (h, w, round(cx * 2) / 2, round(cy * 2) / 2, round(radius * 2) / 2)
    return _seg_disc_mask(*key)


@functools.lru_cache(maxsize=16)
def _seg_disc_mask(h: int, w: int, cx: float | None = None, cy: float | None = None, r: float | None = None):
    """The field's disc (every pixel without a centre), read-only: frames of one SFE share it."""
    if cx is None:
        disc = np.ones((h, w), bool)
    else:
        yy, xx = np.ogrid[0:h, 0:w]
        disc = (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
    disc.setflags(write=False)
    return disc


def _seg_field(fov, shape) -> np.ndarray:
    """The field-of-view argument resolved to a mask."""
    if isinstance(fov, str):
        if fov != "auto":
            raise ValueError(f"fov must be 'auto', None or a bool mask, got {fov!r}")
        return None
    if fov is None:
        return np.ones(shape, bool)
    m = np.asarray(fov)
    if m.shape != shape:
        raise ValueError(f"fov must have shape {shape}, got {m.shape}")
    return m.astype(bool)


def tb_ratio(image, mask, *, band_px: int = 20, exclude=None) -> float:
    """Tumor-to-background ratio: mean of ``image`` in ``mask`` over its mean in a band outside.

    The band is ``band_px`` wide around ``mask`` (thesis Fig. 4.9) and leaves out ``exclude``
    (other tumor, pixels outside the field, reflections). NaN when the band is empty or its
    mean is zero.

    Examples
    --------
    >>> img = np.full((60, 60), 10.0); img[20:40, 20:40] = 30.0
    >>> m = img > 20
    >>> tb_ratio(img, m, band_px=5)
    3.0
    """
    img = np.asarray(image, np.float64)
    m = np.asarray(mask, bool)
    if img.ndim != 2 or m.shape != img.shape:
        raise ValueError(f"image must be 2D and mask the same shape, got {img.shape} and {m.shape}")
    if not m.any():
        raise ValueError("mask must mark at least one pixel, got none")
    band_px = as_int(band_px, "band_px", min=1)
    band = _seg_ring(m, band_px)
    if exclude is not None:
        band &= ~np.asarray(exclude, bool)
    return _seg_ratio(img, m, band)


def _seg_ring(region: np.ndarray, width: int) -> np.ndarray:
    """Pixels outside ``region`` within ``width`` of it (Euclidean distance transform)."""
    dist = cv2.distanceTransform((~region).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return (dist > 0) & (dist <= width)


def _seg_ratio(img: np.ndarray, region: np.ndarray, band: np.ndarray) -> float:
    """Mean inside over mean of the band (NaN without a usable band)."""
    if not band.any() or not region.any():
        return float("nan")
    b = float(img[band].mean())
    return float(img[region].mean() / b) if b > 0 else float("nan")


def _seg_contour(crop: np.ndarray, x0: int, y0: int) -> np.ndarray:
    """The outer contour of one region given on a crop, (N, 2) pixel (x, y)."""
    cs, _ = cv2.findContours(np.ascontiguousarray(crop, np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = max(cs, key=cv2.contourArea)
    return c[:, 0, :].astype(float) + np.array([x0, y0], float)


def _seg_finish(mask, field, *, red_s, corrected, exclude, band_px, min_area_px, min_tb, method, steps):
    """Steps 6-7: regions, contours and T/B ratios; drop regions below ``min_tb``."""
    n, labels, stats, cents = cv2.connectedComponentsWithStats((mask & field).astype(np.uint8), connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = [k + 1 for k in np.argsort(-areas, kind="stable") if areas[k] >= min_area_px]
    if len(keep) == n - 1:
        tumor_all = labels > 0
    else:
        small = np.zeros(n, bool)
        small[1:] = areas < min_area_px
        tumor_all = (labels > 0) & ~small[labels]
    outside = ~field | tumor_all | exclude
    H, W = mask.shape
    regions, contours = [], []
    final = np.zeros_like(mask)
    band_all = np.zeros_like(mask)
    for k in keep:
        box = tuple(int(stats[k, i]) for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH,
                                                cv2.CC_STAT_HEIGHT))
        pad = band_px + 1
        x, y, w, h = box
        y0, y1 = max(y - pad, 0), min(y + h + pad, H)
        x0, x1 = max(x - pad, 0), min(x + w + pad, W)
        reg = labels[y0:y1, x0:x1] == k
        if red_s is not None:
            band = _seg_ring(reg, band_px) & ~outside[y0:y1, x0:x1]
            core = reg & ~exclude[y0:y1, x0:x1]
            tb = _seg_ratio(red_s[y0:y1, x0:x1], core, band)
            tbc = _seg_ratio(corrected[y0:y1, x0:x1], core, band) if corrected is not None else float("nan")
        else:
            band, tb, tbc = None, float("nan"), float("nan")
        if min_tb is not None and not (tb >= min_tb):
            continue
        final[y0:y1, x0:x1] |= reg
        if band is not None:
            band_all[y0:y1, x0:x1] |= band
        contour = _seg_contour(reg, x0, y0)
        regions.append(Region(label=len(regions) + 1, contour=contour, area_px=int(stats[k, cv2.CC_STAT_AREA]),
                              centroid=np.array(cents[k], float), tb_ratio=tb, tb_ratio_corrected=tbc))
        contours.append(contour)
    steps["final"] = final
    return Segmentation(mask=final, contours=contours, regions=tuple(regions), field=field, band=band_all,
                        method=method, steps=MappingProxyType(steps))


def _seg_background(image: np.ndarray, valid: np.ndarray, *, factor: int = 8, iterations: int = 6,
                    cut: float = 0.12) -> np.ndarray:
    """Smooth background of a fluorescence image: a quadratic in log intensity, fitted robustly.

    The fit runs on a ``factor``-times smaller image. Each round drops the pixels more than
    ``cut`` (log units, about 13 %) above the current fit, which are tumor, so even a tumor
    covering a third of the field does not lift the background.
    """
    h, w = image.shape
    sh, sw = max(h // factor, 4), max(w // factor, 4)
    vw = cv2.resize(valid.astype(np.float32), (sw, sh), interpolation=cv2.INTER_AREA)
    iw = cv2.resize(image * valid, (sw, sh), interpolation=cv2.INTER_AREA)
    ok = vw > 0.99
    vals = iw[ok] / vw[ok]
    gy, gx = np.mgrid[0:sh, 0:sw]
    U = (gx + 0.5) / sw * 2 - 1
    V = (gy + 0.5) / sh * 2 - 1
    basis = np.stack([np.ones_like(U), U, V, U * U, U * V, V * V], axis=-1)
    A = basis[ok]
    logv = np.log(np.maximum(vals, 1.0))
    use = np.ones(len(vals), bool)
    coef = np.zeros(6)
    if len(vals):
        coef[0] = np.median(logv)
    for _ in range(iterations):
        if use.sum() < 12:
            break
        coef, *_ = np.linalg.lstsq(A[use], logv[use], rcond=None)
        use = logv - A @ coef < cut  # the lower tail stays in: background is what is not bright
    fit = np.exp(basis @ coef).astype(np.float32)
    return cv2.resize(fit, (w, h), interpolation=cv2.INTER_LINEAR)


def _seg_glare(green: np.ndarray, blue: np.ndarray, field: np.ndarray, *, level: float, grow_px: int) -> np.ndarray:
    """Laser reflections: blue and green saturated, or the reflectance far above its surroundings.

    A reflection adds glare to blue and green (and leaks into red, Fig. 4.7); its halo is not
    saturated, so pixels whose blue-green reflectance exceeds the local median (over about a
    sixth of the field) by 35 % and 25 grey levels count too. Each spot is grown by ``grow_px``
    or half its radius, whichever is more: the faint rim of a large reflection still leaks into
    red. Found on a half-size copy (2x2 averaging also drops single salt pixels).
    """
    h, w = green.shape
    sw, sh = max(w // 2, 1), max(h // 2, 1)
    gs = cv2.resize(green, (sw, sh), interpolation=cv2.INTER_AREA)
    bs = cv2.resize(blue, (sw, sh), interpolation=cv2.INTER_AREA)
    refl = 0.7 * bs + 0.3 * gs
    quarter = cv2.resize(np.clip(refl, 0, 255).astype(np.uint8), (max(sw // 2, 1), max(sh // 2, 1)),
                         interpolation=cv2.INTER_AREA)
    k = max(3, (min(quarter.shape) // 6) | 1)
    local = cv2.resize(cv2.medianBlur(quarter, k), (sw, sh), interpolation=cv2.INTER_LINEAR).astype(np.float32)
    fld = cv2.resize(field.astype(np.uint8), (sw, sh), interpolation=cv2.INTER_NEAREST).astype(bool)
    glare = (np.minimum(gs, bs) >= level) | (refl > np.maximum(local * 1.35, local + 25.0))
    glare = cv2.morphologyEx((glare & fld).astype(np.uint8), cv2.MORPH_OPEN, _seg_disc(3))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(glare, connectivity=8)
    out = np.zeros((sh, sw), np.uint8)
    for c in range(1, n):
        x, y, bw, bh = (int(stats[c, i]) for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH,
                                                    cv2.CC_STAT_HEIGHT))
        g = max((grow_px + 1) // 2, int(round(0.5 * np.sqrt(stats[c, cv2.CC_STAT_AREA] / np.pi))))
        y0, y1, x0, x1 = max(y - g, 0), min(y + bh + g, sh), max(x - g, 0), min(x + bw + g, sw)
        spot = (labels[y0:y1, x0:x1] == c).astype(np.uint8)
        out[y0:y1, x0:x1] |= cv2.dilate(spot, _seg_disc(2 * g + 1)) if g > 0 else spot
    return cv2.resize(out, (w, h), interpolation=cv2.INTER_NEAREST).astype(bool) & field


def _seg_fill_glare(mask: np.ndarray, glare: np.ndarray) -> np.ndarray:
    """Tumor under reflections: the glare pixels inside the convex hull of each tumor region
    they touch. A reflection on a tumor's edge leaves a notch that the hull closes; one on
    healthy tissue next to a tumor stays healthy, because the hull does not reach into it."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    out = mask.copy()
    H, W = mask.shape
    for k in range(1, n):
        x, y, w, h = (int(stats[k, i]) for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH,
                                                  cv2.CC_STAT_HEIGHT))
        y0, y1, x0, x1 = max(y - 2, 0), min(y + h + 2, H), max(x - 2, 0), min(x + w + 2, W)
        reg = labels[y0:y1, x0:x1] == k
        g = glare[y0:y1, x0:x1]
        touch = cv2.dilate(reg.astype(np.uint8), _seg_disc(5)).astype(bool) & g
        if not touch.any():
            continue
        cs, _ = cv2.findContours(reg.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        hull = np.zeros(reg.shape, np.uint8)
        cv2.fillPoly(hull, [cv2.convexHull(np.vstack(cs))], 1)
        out[y0:y1, x0:x1] |= hull.astype(bool) & g
    return out


# --------------------------------------------------------------------------- fluorescence


def segment_fluorescence(rgb, *, method: str = "local", mu: float = 1.0, nu: float = 125.0, lambda1: float = 2.0,
                         lambda2: float = 2.1, dt: float = 0.1, max_iter: int = 10, tol: float = 0.1,
                         init="circle", init_size_px: float = 50.0, b: float = 0.7, g: float = 0.3,
                         median_px: int = 3, open_px: int = 7, close_px: int = 15, band_px: int = 20,
                         min_area_px: int = 50, min_tb: float | None = 1.3, glare_level: float = 250.0,
                         glare_grow_px: int = 6, fov="auto") -> Segmentation:
    """Tumor regions in an mmSFE fluorescence frame (thesis Fig. 4.4).

    Parameters
    ----------
    rgb : (H, W, 3) or (H, W) array_like
        The frame: RGB with red the fluorescence channel, or the fluorescence channel alone
        (then without crosstalk correction and reflection masking). uint8, uint16 or float.
    method : {"local", "thesis"}
        ``"thesis"`` runs the routine of Fig. 4.4 as published. ``"local"`` (default) also masks
        saturated reflections, normalises the background autofluorescence across the field,
        and drops regions with T/B below ``min_tb``.
    mu, nu, lambda1, lambda2, dt, tol, init, init_size_px
        Chan-Vese parameters (see :func:`chan_vese`); the defaults are the thesis'.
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
        ``"local"`` only: regions with a lower T/B ratio are background.
    glare_level : float
        ``"local"`` only: blue and green both at least this (8-bit scale) mark a reflection.
    glare_grow_px : int
        Margin added around reflections [pixels].
    fov : "auto", None or (H, W) bool array_like
        The field of view: found from the black border (``"auto"``), the whole image
        (``None``), or given.

    Returns
    -------
    Segmentation
        Mask, contours, per-region T/B, area and centroid, and the intermediate images in
        ``steps``: ``corrected``, ``smoothed``, ``normalised`` (local), ``glare`` (local),
        ``chan_vese`` (a :class:`ChanVeseResult`), ``zero_crossing``, ``opened``, ``closed``
        and ``final``.

    Examples
    --------
    >>> from toolkit.imaging import dice, make_fluorescence_image
    >>> img = make_fluorescence_image(1, tb_ratio=4.0, size=256)
    >>> seg = segment_fluorescence(img.rgb)
    >>> seg.n_regions >= 1 and dice(seg.mask, img.tumor) > 0.85
    True
    """
    if method not in ("local", "thesis"):
        raise ValueError(f"method must be 'local' or 'thesis', got {method!r}")
    img = as_image(rgb, "rgb", min_size=16)
    median_px, open_px, close_px, min_area_px = _seg_sizes(median_px, open_px, close_px, min_area_px)
    band_px = as_int(band_px, "band_px", min=1)
    if min_tb is not None:
        min_tb = as_finite_float(min_tb, "min_tb")
    glare_level = as_finite_float(glare_level, "glare_level")
    glare_grow_px = as_int(glare_grow_px, "glare_grow_px", min=0)
    as_positive_float(init_size_px, "init_size_px")

    shape = img.shape[:2]
    field = _seg_field(fov, shape)
    if field is None:
        field = _seg_fov(img)
    if not field.any():
        raise ValueError("rgb has no field of view: the image is black")
    steps: dict = {}
    if img.ndim == 3:
        red, green, blue = cv2.split(img)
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
    exclude = np.zeros(shape, bool)
    if method == "local":
        if img.ndim == 3:
            exclude = _seg_glare(green, blue, field, level=glare_level, grow_px=glare_grow_px)
        steps["glare"] = exclude
        usable = valid & ~exclude
        if not usable.any():
            raise ValueError("rgb has no usable pixels: the field is all reflection")
        background = _seg_background(smoothed, usable)
        feature = cv2.divide(smoothed, cv2.max(background, 1e-3))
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

    cv = chan_vese(feature, mu=mu, nu=nu, lambda1=lambda1, lambda2=lambda2, dt=dt, max_iter=max_iter, tol=tol,
                   init=init, init_size_px=init_size_px, mask=valid)
    steps["chan_vese"] = cv
    zero = cv.mask
    if cv.c1 < cv.c2:  # the level set settled with the dim phase inside: tumor is the bright one
        zero = valid & ~zero
    steps["zero_crossing"] = zero
    closed = _seg_open_close(zero.astype(np.uint8), open_px, close_px, steps) & valid
    if exclude.any():
        closed = _seg_fill_glare(closed, exclude)
    steps["closed"] = closed
    return _seg_finish(closed, field, red_s=red_s, corrected=smoothed if img.ndim == 3 else None, exclude=exclude,
                       band_px=band_px, min_area_px=min_area_px, min_tb=min_tb if method == "local" else None,
                       method=method, steps=steps)


# --------------------------------------------------------------------------- colour


def segment_color(rgb, *, hue_deg=(80.0, 170.0), min_saturation: float = 0.3, min_value: float = 0.12,
                  median_px: int = 5, open_px: int = 7, close_px: int = 15, min_area_px: int = 50,
                  fov="auto") -> Segmentation:
    """Green residues of the visible-light phantom in an SFE colour frame (thesis section 6.1.1).

    A pixel is residue when its hue lies in ``hue_deg`` (green lotion: about 130°), it is
    saturated at least ``min_saturation`` and bright at least ``min_value`` (HSV, 0-1).
    Shading changes brightness but not hue, and specular highlights are white (unsaturated),
    so neither is taken for residue. The mask is median-filtered, opened and closed as in the
    fluorescence routine.

    Parameters
    ----------
    rgb : (H, W, 3) array_like
        Colour frame, uint8, uint16 or float.
    hue_deg : (float, float)
        Hue range [degrees, 0-360].
    min_saturation, min_value : float
        HSV thresholds in [0, 1].
    median_px, open_px, close_px, min_area_px : int
        As in :func:`segment_fluorescence`.
    fov : "auto", None or (H, W) bool array_like
        The field of view.

    Returns
    -------
    Segmentation
        T/B ratios are NaN: a colour frame has no fluorescence. ``steps`` holds ``hsv``,
        ``hue_mask``, ``opened``, ``closed`` and ``final``.

    Examples
    --------
    >>> img = np.full((80, 80, 3), (200, 120, 110), np.uint8)
    >>> img[20:50, 30:60] = (50, 200, 80)
    >>> seg = segment_color(img, fov=None)
    >>> seg.n_regions, seg.regions[0].area_px  # the 7 x 7 opening rounds the 900-pixel square's corners
    (1, 884)
    """
    img = as_image(rgb, "rgb", min_size=16)
    if img.ndim != 3:
        raise ValueError(f"rgb must be an (H, W, 3) colour image, got shape {img.shape}")
    try:
        lo, hi = (float(h) for h in hue_deg)
    except (TypeError, ValueError):
        raise TypeError(f"hue_deg must be a pair of numbers (degrees), got {hue_deg!r}") from None
    smin = as_finite_float(min_saturation, "min_saturation")
    vmin = as_finite_float(min_value, "min_value")
    median_px, open_px, close_px, min_area_px = _seg_sizes(median_px, open_px, close_px, min_area_px)
    field = _seg_field(fov, img.shape[:2])
    if field is None:
        field = _seg_fov(img)
    u8 = np.clip(img + 0.5, 0, 255).astype(np.uint8)
    hsv = cv2.cvtColor(u8, cv2.COLOR_RGB2HSV_FULL)  # hue 0-255 for 0-360 degrees
    hue = hsv[..., 0].astype(np.float32) * (360.0 / 256.0)
    inside = (hue >= lo) & (hue <= hi) if lo <= hi else (hue >= lo) | (hue <= hi)
    mask = (inside & (hsv[..., 1] >= smin * 255) & (hsv[..., 2] >= vmin * 255) & field).astype(np.uint8) * 255
    steps: dict = {"hsv": hsv, "hue_mask": mask.astype(bool)}
    if median_px > 1:
        mask = cv2.medianBlur(mask, median_px)
    closed = _seg_open_close(mask, open_px, close_px, steps) & field
    steps["closed"] = closed
    return _seg_finish(closed, field, red_s=None, corrected=None, exclude=np.zeros_like(closed), band_px=1,
                       min_area_px=min_area_px, min_tb=None, method="color", steps=steps)
