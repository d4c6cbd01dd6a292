"""What a segmentation returns, and the steps every segmentation method shares (thesis §4.2,
Fig. 4.4 steps 5-7, Fig. 4.9).

:class:`Segmentation` holds the mask, the regions (:class:`Region`: contour, area, centroid,
T/B) and the intermediate images. :func:`open_close` is Fig. 4.4's outlier removal and
:func:`regions_from_mask` its last two steps: the regions of a mask, their contours and their
T/B ratios against a band outside each (:func:`tb_ratio`).
"""

from __future__ import annotations

from dataclasses import dataclass, field as dc_field
from types import MappingProxyType

import cv2
import numpy as np

from .._validate import as_int

__all__ = ["Region", "Segmentation", "band_around", "check_sizes", "components", "mean_ratio", "open_close",
           "parts_holding", "regions_from_mask", "structuring_disc", "tb_ratio"]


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


def structuring_disc(size_px: int) -> np.ndarray:
    """An elliptical structuring element of the given width."""
    k = max(int(size_px), 1)
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))


def check_sizes(median_px, open_px, close_px, min_area_px):
    """The filter and morphology sizes, checked: an odd median window, non-negative sizes."""
    median_px = as_int(median_px, "median_px", min=0)  # sizes in pixels; 0 or 1 switch a step off
    if median_px > 1 and median_px % 2 == 0:
        raise ValueError(f"median_px must be odd, got {median_px}")
    return (median_px, as_int(open_px, "open_px", min=0), as_int(close_px, "close_px", min=0),
            as_int(min_area_px, "min_area_px", min=0))


def box_of(mask: np.ndarray, pad: int = 0, *, even: bool = False) -> tuple[int, int, int, int] | None:
    """The bounding box of ``mask``'s pixels (uint8), grown by ``pad`` within the image, as
    ``(y0, y1, x0, x1)``; None when it has none. ``even``: its corner on even rows and columns."""
    x, y, w, h = cv2.boundingRect(mask)
    if w == 0:
        return None
    H, W = mask.shape
    y0, x0 = max(y - pad, 0), max(x - pad, 0)
    if even:
        y0, x0 = y0 - y0 % 2, x0 - x0 % 2
    return y0, min(y + h + pad, H), x0, min(x + w + pad, W)


def components(mask: np.ndarray) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """``cv2.connectedComponentsWithStats(mask, connectivity=8)``, worked out on the bounding box
    of ``mask``'s pixels only.

    The same labels, and the same stats and centroids for every component (1 .. n-1). The
    statistics cost OpenCV a pass over every pixel of its input, and a frame's regions cover a
    small part of it: on a 608 x 608 frame with a few regions the box is about six times
    faster. The box starts on an even row and column, since OpenCV labels 2 x 2 blocks in
    raster order: so the components are numbered as on the whole frame. Label 0's stats are
    the whole frame's box and the pixels outside every component.
    """
    m = np.asarray(mask)
    m = m.view(np.uint8) if m.dtype == bool else m.astype(np.uint8, copy=False)
    H, W = m.shape
    labels = np.zeros((H, W), np.int32)
    box = box_of(m, even=True)
    if box is None:
        return 1, labels, np.array([[0, 0, W, H, H * W]], np.int32), np.array([[(W - 1) / 2, (H - 1) / 2]])
    y0, y1, x0, x1 = box
    n, lab, stats, cents = cv2.connectedComponentsWithStats(np.ascontiguousarray(m[y0:y1, x0:x1]), connectivity=8)
    labels[y0:y1, x0:x1] = lab
    stats[1:, cv2.CC_STAT_LEFT] += x0
    stats[1:, cv2.CC_STAT_TOP] += y0
    cents[1:] += (x0, y0)
    stats[0] = (0, 0, W, H, H * W - int(stats[1:, cv2.CC_STAT_AREA].sum()))
    return n, labels, stats, cents


def parts_holding(mask: np.ndarray, seed: np.ndarray, *, keep_border: bool = False) -> np.ndarray:
    """The 8-connected parts of ``mask`` that hold a pixel of ``seed`` (a reconstruction of
    ``seed`` within ``mask``), as a bool array. ``keep_border``: parts touching the image's edge
    too. (Labelled on the bounding box of ``mask``'s pixels only, which holds every part.)"""
    m = np.asarray(mask)
    m = m.view(np.uint8) if m.dtype == bool else (m > 0).view(np.uint8)
    out = np.zeros(m.shape, bool)
    box = box_of(m)
    if box is None:
        return out
    y0, y1, x0, x1 = box
    crop = np.ascontiguousarray(m[y0:y1, x0:x1])
    n, labels = cv2.connectedComponents(crop, connectivity=8)
    keep = np.zeros(n, bool)
    keep[labels[np.asarray(seed, bool)[y0:y1, x0:x1] & (crop > 0)]] = True
    if keep_border:
        H, W = m.shape
        for at_edge, edge in ((y0 == 0, labels[0]), (y1 == H, labels[-1]), (x0 == 0, labels[:, 0]),
                              (x1 == W, labels[:, -1])):
            if at_edge:
                keep[edge] = True
    keep[0] = False
    out[y0:y1, x0:x1] = keep[labels]
    return out


def _survivors(mask: np.ndarray, size_px: int) -> np.ndarray:
    """The parts of ``mask`` (uint8) that an opening with a ``size_px`` disc does not erase
    entirely, whole: the opening by reconstruction. A part survives when its erosion by the disc
    is not empty. (Eroded on the parts' box grown by the disc's reach, where the frame beyond is
    empty as it is around the box.)"""
    box = box_of(mask, size_px // 2 + 1)
    if box is None:
        return np.zeros(mask.shape, np.uint8)
    y0, y1, x0, x1 = box
    crop = np.ascontiguousarray(mask[y0:y1, x0:x1])
    out = np.zeros(mask.shape, np.uint8)
    out[y0:y1, x0:x1] = parts_holding(crop, cv2.erode(crop, structuring_disc(size_px)) > 0)
    return out


def _holes_filled(mask: np.ndarray, size_px: int) -> np.ndarray:
    """The closing by reconstruction of ``mask`` (uint8): every part of its background that an
    opening with a ``size_px`` disc erases entirely, and that does not reach the image's edge,
    filled. Worked out on the foreground's box grown by a pixel: all background beyond it is one
    part with the frame's edge, and so is every part that reaches the box's edge."""
    box = box_of(mask, 1)
    if box is None:
        return mask.copy()
    y0, y1, x0, x1 = box
    background = np.ascontiguousarray(mask[y0:y1, x0:x1] == 0).view(np.uint8)
    eroded = cv2.erode(background, structuring_disc(size_px)) > 0  # beyond the box is background, as the
    out = mask.copy()                                                # default border takes it
    out[y0:y1, x0:x1] = (~parts_holding(background, eroded, keep_border=True)).view(np.uint8)
    return out


def open_close(mask: np.ndarray, open_px: int, close_px: int, steps: dict, *, reconstruct: bool = False) -> np.ndarray:
    """Fig. 4.4's outlier removal: an opening, then a closing (sizes 0 or 1 skip a step).

    ``reconstruct``: both by reconstruction instead, which keep the shapes. The opening drops
    every region the plain opening would erase entirely but gives back the whole of each one
    it keeps, thin tendrils included; the closing (the same on the background) fills every hole
    the plain closing would fill entirely, but leaves open the notches and gaps that reach the
    background outside, so a ragged margin stays ragged and two tendrils side by side stay two.
    """
    if open_px > 1:
        if reconstruct:
            mask = _survivors(mask, open_px)
        else:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, structuring_disc(open_px))
    steps["opened"] = mask.astype(bool)
    if close_px > 1:
        if reconstruct:
            mask = _holes_filled(mask.astype(np.uint8, copy=False), close_px)
        else:
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, structuring_disc(close_px))
    return mask.astype(bool)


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
    band = band_around(m, band_px)
    if exclude is not None:
        band &= ~np.asarray(exclude, bool)
    return mean_ratio(img, m, band)


def band_around(region: np.ndarray, width: int, *, precise: bool = True) -> np.ndarray:
    """Pixels outside ``region`` within ``width`` of it (Euclidean distance transform; with
    ``precise=False`` its 3 x 3 chamfer approximation, about twice as fast)."""
    dist = cv2.distanceTransform((~region).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE if precise else 3)
    return (dist > 0) & (dist <= width)


def mean_ratio(img: np.ndarray, region: np.ndarray, band: np.ndarray) -> float:
    """Mean inside over mean of the band (NaN without a usable band)."""
    if not band.any() or not region.any():
        return float("nan")
    b = float(img[band].mean())
    return float(img[region].mean() / b) if b > 0 else float("nan")


def _outer_contour(crop: np.ndarray, x0: int, y0: int) -> np.ndarray:
    """The outer contour of one region given on a crop, (N, 2) pixel (x, y)."""
    cs, _ = cv2.findContours(np.ascontiguousarray(crop, np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = max(cs, key=cv2.contourArea)
    return c[:, 0, :].astype(float) + np.array([x0, y0], float)


def regions_from_mask(mask, field, *, red_s, corrected, exclude, band_px, min_area_px, min_tb, method, steps):
    """Steps 6-7: regions, contours and T/B ratios; drop regions below ``min_tb``."""
    n, labels, stats, cents = components(mask & field)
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
            band = band_around(reg, band_px) & ~outside[y0:y1, x0:x1]
            core = reg & ~exclude[y0:y1, x0:x1]
            tb = mean_ratio(red_s[y0:y1, x0:x1], core, band)
            tbc = mean_ratio(corrected[y0:y1, x0:x1], core, band) if corrected is not None else float("nan")
        else:
            band, tb, tbc = None, float("nan"), float("nan")
        if min_tb is not None and not (tb >= min_tb):
            continue
        final[y0:y1, x0:x1] |= reg
        if band is not None:
            band_all[y0:y1, x0:x1] |= band
        contour = _outer_contour(reg, x0, y0)
        regions.append(Region(label=len(regions) + 1, contour=contour, area_px=int(stats[k, cv2.CC_STAT_AREA]),
                              centroid=np.array(cents[k], float), tb_ratio=tb, tb_ratio_corrected=tbc))
        contours.append(contour)
    steps["final"] = final
    return Segmentation(mask=final, contours=contours, regions=tuple(regions), field=field, band=band_all,
                        method=method, steps=MappingProxyType(steps))
