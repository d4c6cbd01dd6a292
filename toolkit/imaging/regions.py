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

__all__ = ["Region", "Segmentation", "band_around", "check_sizes", "mean_ratio", "open_close", "parts_holding",
           "regions_from_mask", "structuring_disc", "tb_ratio"]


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


def parts_holding(mask: np.ndarray, seed: np.ndarray, *, keep_border: bool = False) -> np.ndarray:
    """The 8-connected parts of ``mask`` that hold a pixel of ``seed`` (a reconstruction of
    ``seed`` within ``mask``), as a bool array. ``keep_border``: parts touching the image's edge
    too."""
    mask = np.asarray(mask)
    n, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    keep[labels[np.asarray(seed, bool) & (mask > 0)]] = True
    if keep_border:
        for edge in (labels[0], labels[-1], labels[:, 0], labels[:, -1]):
            keep[edge] = True
    keep[0] = False
    return keep[labels]


def _survivors(mask: np.ndarray, size_px: int, *, keep_border: bool = False) -> np.ndarray:
    """The parts of ``mask`` (uint8) that an opening with a ``size_px`` disc does not erase
    entirely, whole: the opening by reconstruction. A part survives when its erosion by the disc
    is not empty. ``keep_border``: parts touching the image's edge survive too."""
    eroded = cv2.erode(mask, structuring_disc(size_px)) > 0
    return parts_holding(mask, eroded, keep_border=keep_border).astype(np.uint8)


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
            mask = 1 - _survivors((mask == 0).astype(np.uint8), close_px, keep_border=True)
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
