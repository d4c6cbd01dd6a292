"""What ``segment_fluorescence(method="adaptive")`` adds to the local routine (issue 31): the
level set starts from the frame's own split, and each region is decided against its own
background.

- :func:`otsu_split`: the candidates start from Otsu's threshold of the normalised frame,
  instead of the thesis' fixed circle at the centre (Fig. 4.3), whose outcome depends on what
  the circle happens to cover: on a frame whose tumor lies off centre, 10 iterations from the
  circle can settle on a reflection's halo, or on the whole field.
- :func:`per_region`: Chan-Vese in a window around each candidate region, with the other
  candidates left out, so a dim tumor is not measured against a bright one's mean.

The reflections' leak model is :func:`.glare.remove_reflections`.
"""

from __future__ import annotations

import cv2
import numpy as np

from .chan_vese import ChanVeseResult, chan_vese
from .regions import band_around, box_of, components, mean_ratio, open_close, parts_holding, structuring_disc

__all__ = ["otsu_split", "per_region"]


def otsu_split(feature: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """The pixels of ``feature`` above Otsu's threshold, found over every fourth ``usable`` pixel."""
    f8 = np.clip(feature, 0, 255).astype(np.uint8)
    sample = f8[::2, ::2][usable[::2, ::2]]
    if sample.size == 0:
        return np.zeros(feature.shape, bool)
    t, _ = cv2.threshold(sample.reshape(-1, 1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return f8 > t


def _above_plain_band(red, region, band, factor: float) -> bool:
    """Whether the region's median ``red`` reaches ``factor`` times its band's upper quartile.

    The quartile, not the mean: a patch of plain tissue bounded by dark vessels has mostly
    vessel in its band, so against the band's mean it stands out, while against the band's
    brighter pixels (the tissue beyond the vessels) it does not. A band under 20 pixels
    cannot tell, and passes.
    """
    if band.sum() < 20:
        return True
    return bool(np.median(red[region]) >= factor * np.percentile(red[band], 75.0))


def per_region(feature, ratio, split, usable, *, red, band_px: int, open_px: int, min_tb, steps: dict,
               red_ratio=None, glare=None, **cv_options):
    """Chan-Vese in each candidate region's own window.

    Candidates are the pixels above the frame's Otsu ``split`` and every pixel whose background
    ratio is 3 sigma above the median (sigma from the ratio's lower half, which tumor does not
    reach) and above the middle of a ``min_tb`` tumor's margin, opened by reconstruction with
    ``open_px``. A candidate whose T/B on ``red`` (against its ``band_px`` band, as the final test
    takes it) is not even halfway to ``min_tb`` is background and gets no window. Each window
    reaches ``2 band_px`` beyond its candidate; the other candidates in it count as neither
    phase. What the window's contour holds joined to the candidate is kept if its median
    background ratio reaches ``min_tb`` too: the final T/B test compares a region with the band
    around it, which a dark vessel or sulcus alongside can pull down, so a patch of plain tissue
    between two vessels would pass it; against the fitted background it does not. With
    ``red_ratio`` (``red`` over its own fitted background) it must also reach the middle of a
    ``min_tb`` tumor's margin there: the crosstalk-corrected ratio squares red and divides by
    the reflectance, so darker tissue between vessels can look bright in it while its emission
    is plain. And its median ``red`` must reach that middle against the upper quartile of its
    band too (:func:`_above_plain_band`). With ``red_ratio`` the candidates, and what each
    window keeps, are also only the pixels where ``red_ratio`` itself reaches that middle: so a
    dim sliver under a dark vessel, which the vessel's low reflectance lifts in the corrected
    ratio along with the vessel, is not merged into the vessel's candidate and rejected with it,
    and the contour does not run along the vessel. Within 20 px of ``glare`` (the reflections'
    masked cores) the pixels are not trimmed so: there the halo's dim tail, too faint to be
    subtracted, leaks into red, and trimming would keep its brightest crescent.

    A candidate turned down is tried again through its cores, the parts of it where
    ``red_ratio`` reaches ``min_tb`` itself (opened the same way, not within 20 px of a
    reflection), each as a candidate of its own with the rest of it left out of the window:
    trimming to where red reaches the middle does not part a tumor from a vessel it lies on,
    since the background fit follows the darker pixels and lifts plain tissue near the middle
    (trial 60: a star's tip across a vessel, T/B 1.8, joined a 9,322 px candidate whose median
    red was the background's).

    Returns
    -------
    (mask, ChanVeseResult)
        The regions, and the windows' level sets put together: Φ of each window where it ran
        (the larger where two overlap), -1 elsewhere; c1 and c2 averaged over the windows by
        their pixels; the most iterations and the largest last change of any window.
    """
    vals = ratio[::4, ::4][usable[::4, ::4]]
    med = float(np.median(vals))
    sigma = max(med - float(np.percentile(vals, 15.87)), 0.01)
    middle = None if min_tb is None else 1.0 + 0.5 * (min_tb - 1.0)  # a min_tb tumor's margin's middle, over 1
    floor = 0.0 if min_tb is None else (middle - 1.0) * med
    cand = (split | (ratio > med + max(3.0 * sigma, floor))) & usable
    red_up = near = None
    if red_ratio is not None and min_tb is not None:  # the emission itself must stand up, not only the ratio
        red_up = red_ratio > middle
        if glare is not None:  # near a reflection, its halo's dim tail leaks into red unsubtracted
            near = near_glare(glare, 20.0)
            red_up |= near
        cand &= red_up
    cand = open_close(cand.astype(np.uint8), open_px, 0, {}, reconstruct=True)
    steps["candidates"] = cand
    n, labels, stats, _ = components(cand)
    out = np.zeros(cand.shape, bool)
    phi = np.full(cand.shape, -1.0, np.float32)
    H, W = cand.shape
    pad = 2 * band_px
    acc = [0, 0.0, 0.0, 0.0, 0]  # the most iterations, the largest change, c1 and c2 by pixels, pixels

    def decide(c, labels, box) -> bool:
        """Candidate ``c`` of ``labels`` (its box ``x, y, w, h``) in its window: whether it stood."""
        x, y, w, h = box
        y0, y1, x0, x1 = max(y - pad, 0), min(y + h + pad, H), max(x - pad, 0), min(x + w + pad, W)
        lab = labels[y0:y1, x0:x1]
        reg = lab == c
        win = usable[y0:y1, x0:x1] & ((lab == 0) | reg)  # other candidates are neither phase here
        if not (win & ~reg).any():  # no background in reach: the candidate stands as it is
            out[y0:y1, x0:x1] |= reg
            return True
        if min_tb is not None:  # a patch of background is not worth its window: T/B, as the final test takes it
            tb = mean_ratio(red[y0:y1, x0:x1], reg, band_around(reg, band_px, precise=False) & win)
            if not tb >= middle:
                return False
        r = chan_vese(feature[y0:y1, x0:x1], init=np.where(reg, 1.0, -1.0).astype(np.float32), mask=win,
                      **cv_options)
        inside = r.mask if r.c1 >= r.c2 else (win & ~r.mask)
        kept = parts_holding(inside, reg)
        if min_tb is not None and not (kept.any() and np.median(ratio[y0:y1, x0:x1][kept]) >= min_tb * med):
            return False  # brighter than the dark vessels or sulci beside it, not than the tissue at large
        if min_tb is not None and red_ratio is not None and not (
                np.median(red_ratio[y0:y1, x0:x1][kept]) >= middle):
            return False  # the crosstalk-corrected ratio is bright, but the emission itself is not
        if min_tb is not None and not _above_plain_band(red[y0:y1, x0:x1], kept, band_around(kept, band_px, precise=False)
                                                        & win, middle):
            return False  # no brighter than the plain tissue beyond the vessels that bound it
        if red_up is not None:  # the dark vessels the contour ran along are not the tumor's
            kept = parts_holding(kept & red_up[y0:y1, x0:x1], reg)
            if not kept.any():
                return False
        out[y0:y1, x0:x1] |= kept
        p = phi[y0:y1, x0:x1]
        np.maximum(p, np.where(win, r.phi if r.c1 >= r.c2 else -r.phi, -1.0), out=p)
        k = int(win.sum())
        acc[0], acc[1] = max(acc[0], r.n_iter), max(acc[1], r.change)
        acc[2], acc[3], acc[4] = acc[2] + k * max(r.c1, r.c2), acc[3] + k * min(r.c1, r.c2), acc[4] + k
        return True

    for c in range(1, n):
        box = tuple(int(stats[c, i]) for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
        if decide(c, labels, box) or red_up is None:
            continue
        # turned down: a tumor that touches a dark vessel joins its candidate (the vessel is bright
        # in the corrected ratio, and the background fit, which follows the darker pixels, lifts
        # plain tissue near the middle), and the vessel's plain red outvotes it. Its cores, where
        # the emission reaches min_tb itself, are tried again as candidates of their own, the
        # rest of the candidate left out of their windows. (Not near a reflection, where red is
        # its halo's leak.)
        x, y, w, h = box
        sl = (slice(y, y + h), slice(x, x + w))
        reg = labels[sl] == c
        core = reg & (red_ratio[sl] >= min_tb)
        if near is not None:
            core &= ~near[sl]
        cores = open_close(core.astype(np.uint8), open_px, 0, {}, reconstruct=True)
        if not cores.any() or cores.sum() == reg.sum():
            continue
        m, core_labels, core_stats, _ = components(cores)
        relabelled = labels.copy()
        relabelled[sl][reg] = -1  # neither phase
        for k in range(1, m):
            relabelled[sl][core_labels == k] = n + k
        for k in range(1, m):
            cx, cy, cw, ch = (int(core_stats[k, i]) for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH,
                                                              cv2.CC_STAT_HEIGHT))
            decide(n + k, relabelled, (x + cx, y + cy, cw, ch))
    n_iter, change, s1, s2, n_px = acc
    result = ChanVeseResult(mask=out, phi=phi, n_iter=n_iter, change=change, c1=s1 / n_px if n_px else 0.0,
                            c2=s2 / n_px if n_px else 0.0)
    return out, result


def near_glare(glare: np.ndarray, reach_px: float) -> np.ndarray:
    """The pixels within ``reach_px`` of ``glare`` (OpenCV's 3 x 3 chamfer distance), worked out on
    the glare's box grown by the reach only: a chamfer path runs within the box of its two ends,
    so the distances up to ``reach_px`` are the same as over the whole frame."""
    g = np.asarray(glare, bool).view(np.uint8)
    out = np.zeros(g.shape, bool)
    box = box_of(g, int(np.ceil(reach_px / 0.955)) + 1)  # 0.955: the chamfer's shortest step
    if box is None:
        return out
    y0, y1, x0, x1 = box
    out[y0:y1, x0:x1] = cv2.distanceTransform(np.ascontiguousarray(1 - g[y0:y1, x0:x1]), cv2.DIST_L2, 3) <= reach_px
    return out


def half_max(mask, red, usable, *, band_px: int, grow_px: int = 4, sigma: float = 0.7, core_pct: float = 90.0,
             tol: float = 0.2, k_noise: float = 3.0) -> np.ndarray:
    """Each region's edge moved to the middle of its margin, where the margin is diffuse.

    The truth of a margin is where the fluorophore is half its core concentration, and red (the
    PpIX emission) is linear in it: ``bg + (core - bg) c`` for the band's background ``bg`` and
    the region's core, the ``core_pct`` percentile of ``red`` inside it (blurred by ``sigma``
    against the detector's noise). Chan-Vese instead splits the window's two means, which on a
    wide, soft margin puts the edge far out, at a few tenths of the core (a tendril with a soft
    margin came out three times its width). Where the region's edge lies within ``tol`` of the
    middle (a sharp margin), or the middle does not stand ``k_noise`` noise sigmas (the band's
    MAD) above the band, or the region is too small (200 px) or its band too thin to measure,
    the region stays as it is. Otherwise it becomes the pixels at least at the middle, within
    ``grow_px`` of it, joined to it. Give the frame's red with its reflections removed: a
    reflection's leak left in would count as the core. Returns ``mask`` itself when no region
    moved.
    """
    n, labels, stats, _ = components(mask)
    if n <= 1:
        return mask
    red = np.asarray(red, np.float32)
    out = None  # a copy of the mask once a region moves
    H, W = mask.shape
    pad = grow_px + band_px + 1
    reach_disc = structuring_disc(2 * grow_px + 1) if grow_px else None
    for c in range(1, n):
        if stats[c, cv2.CC_STAT_AREA] < 200:
            continue
        x, y, w, h = (int(stats[c, i]) for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH,
                                                  cv2.CC_STAT_HEIGHT))
        y0, y1, x0, x1 = max(y - pad, 0), min(y + h + pad, H), max(x - pad, 0), min(x + w + pad, W)
        lab = labels[y0:y1, x0:x1]
        reg = lab == c
        ok = usable[y0:y1, x0:x1]
        inner = reg & ok
        if inner.sum() < 200:
            continue
        band = band_around(reg, band_px, precise=False) & ok & (lab == 0)
        if band.sum() < 50:
            continue
        s = cv2.GaussianBlur(red[y0:y1, x0:x1], (0, 0), sigma)
        core = float(np.percentile(s[inner], core_pct))
        bg = float(np.median(s[band]))
        level = 0.5 * (core + bg)
        if not core > bg or level - bg < k_noise * 1.4826 * float(np.median(np.abs(s[band] - bg))):
            continue
        edge = inner & ~(cv2.erode(reg.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0)
        if abs((float(np.median(s[edge])) - bg) / (core - bg) - 0.5) < tol:
            continue
        reach = cv2.dilate(reg.astype(np.uint8), reach_disc) > 0 if grow_px else reg
        moved = ((s >= level) & ok & reach & ((lab == 0) | reg)) | (reg & ~ok)
        if out is None:
            out = mask.copy()
        o = out[y0:y1, x0:x1]
        o[reg] = False
        o |= parts_holding(moved, reg)
    return mask if out is None else out
