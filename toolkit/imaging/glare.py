"""What the local fluorescence routine adds to the thesis' (§4.2's discussion, Fig. 4.6-4.7):
laser reflections found and masked, tumor under them filled back in, and the background
autofluorescence fitted smoothly across the field so tumor stands out by its T/B."""

from __future__ import annotations

import cv2
import numpy as np

from .regions import box_of, components, parts_holding, structuring_disc

__all__ = ["fill_glare", "fit_background", "glare_mask", "remove_reflections"]


def glare_mask(green: np.ndarray, blue: np.ndarray, field: np.ndarray, *, level: float, grow_px: int) -> np.ndarray:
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
    glare = cv2.morphologyEx((glare & fld).astype(np.uint8), cv2.MORPH_OPEN, structuring_disc(3))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(glare, connectivity=8)
    out = np.zeros((sh, sw), np.uint8)
    for c in range(1, n):
        x, y, bw, bh = (int(stats[c, i]) for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH,
                                                    cv2.CC_STAT_HEIGHT))
        g = max((grow_px + 1) // 2, int(round(0.5 * np.sqrt(stats[c, cv2.CC_STAT_AREA] / np.pi))))
        y0, y1, x0, x1 = max(y - g, 0), min(y + bh + g, sh), max(x - g, 0), min(x + bw + g, sw)
        spot = (labels[y0:y1, x0:x1] == c).astype(np.uint8)
        out[y0:y1, x0:x1] |= cv2.dilate(spot, structuring_disc(2 * g + 1)) if g > 0 else spot
    return cv2.resize(out, (w, h), interpolation=cv2.INTER_NEAREST).astype(bool) & field


def _local_median(img: np.ndarray, field: np.ndarray) -> np.ndarray:
    """A median over about a sixth of the field, found on a half-size copy of ``img``; outside
    ``field`` counts as the field's median, so the black border does not pull the rim down."""
    h, w = img.shape
    sub = img[::4, ::4][field[::4, ::4]]  # the field's median, from every 16th pixel
    filled = np.where(field, img, np.float32(np.median(sub))) if sub.size else img
    small = cv2.resize(np.clip(filled, 0, 255).astype(np.uint8), (max(w // 2, 1), max(h // 2, 1)),
                       interpolation=cv2.INTER_AREA)
    k = max(3, (min(small.shape) // 6) | 1)
    return cv2.resize(cv2.medianBlur(small, k), (w, h), interpolation=cv2.INTER_LINEAR).astype(np.float32)


#: where the leak outweighs this share of red's own level, the glare is masked rather than subtracted
LEAK_SHARE_MASKED = 0.5


def remove_reflections(red: np.ndarray, green: np.ndarray, blue: np.ndarray, field: np.ndarray, *, level: float,
                       grow_px: int):
    """Laser reflections taken out of a frame by a leak model, not by masking their whole halo.

    A reflection adds glare ``e`` to blue and green and leaks ``k e`` into red (Fig. 4.7),
    linearly until the detectors saturate. ``e`` is the blue-green reflectance above its local
    median (found twice: the second time with the glare's reach filled by the first median, as
    a large reflection lifts it), counted where it joins a saturated core. ``k`` is measured on
    this frame, where a halo is bright (``e`` above 25 grey levels and 35 % of the median) but
    not saturated, as the slope of red's excess over ``e`` between the halo's brighter and
    dimmer halves (medians of each): tumor under a halo adds to both halves alike and does not
    count as leak. Red loses ``k e`` and blue and green lose ``e``, so tumor under a halo keeps
    its own signal.

    What is masked instead, returned as ``mask``:

    - where blue or green is saturated (``e`` unknown), grown by ``grow_px``;
    - where the leak is over half of red's own level: there the tissue's shade under the glare
      (a sulcus, a vessel), which the median does not follow, errs the subtraction by as much
      as a tumor's signal;
    - the glare's whole reach, where the halos are too small to measure ``k`` on (under 8
      half-size pixels); then ``k`` is 0;
    - blue-green spots far above their surroundings (the rule of :func:`glare_mask`) that hold
      no saturated core at half size, such as a pinpoint reflection, grown by ``grow_px``.

    Returns
    -------
    (red, green, blue, mask, leak)
        The channels without the glare (float32), the saturated reflections, and ``k``.
    """
    h, w = red.shape
    sw, sh = max(w // 2, 1), max(h // 2, 1)
    half = lambda x: cv2.resize(x, (sw, sh), interpolation=cv2.INTER_AREA)  # noqa: E731
    # found on a half-size copy (2x2 averaging also drops single salt pixels), applied at full size
    refl = cv2.addWeighted(blue, 0.7, green, 0.3, 0.0)
    refl_h = half(refl)
    field_h = cv2.resize(field.astype(np.uint8), (sw, sh), interpolation=cv2.INTER_NEAREST).astype(bool)
    local_h = _local_median(refl_h, field_h)
    excess_h = cv2.max(refl_h - local_h, 0.0)
    # one channel saturated: e is unknown; two of a 2x2 block at least, so a lone salt pixel is not
    sat = (half((cv2.max(green, blue) >= level).astype(np.float32)) >= 0.5).astype(np.uint8)
    grow = structuring_disc(2 * ((grow_px + 1) // 2) + 1) if grow_px > 0 else None  # grow_px at half size
    if grow is not None:
        sat = cv2.dilate(sat, grow)
    mask_h = sat.astype(bool) & field_h
    # pinpoint reflections saturate too few pixels to show at half size: blue-green spots far
    # above their surroundings (opened, against salt), masked whole where no saturated core holds them
    spots = cv2.morphologyEx(((excess_h > np.maximum(0.35 * local_h, 25.0)) & field_h).astype(np.uint8),
                             cv2.MORPH_OPEN, structuring_disc(3)).astype(bool)
    if not (mask_h.any() or spots.any()):
        return red, green, blue, np.zeros((h, w), bool), 0.0
    lone = spots & ~parts_holding(spots | mask_h, mask_h)
    if lone.any() and grow is not None:
        lone = cv2.dilate(lone.astype(np.uint8), grow).astype(bool)
    # the glare's reach: the excess above 10 grey levels joined to a saturated core (hysteresis),
    # so the tissue's own brighter patches keep their reflectance and red
    near = parts_holding((excess_h > 10.0) & field_h, mask_h)
    # a large reflection lifts the median around it: once more, with its reach filled by the median
    local_h = _local_median(np.where(near, local_h, refl_h), field_h)
    excess_h = cv2.max(refl_h - local_h, 0.0)
    near = parts_holding((excess_h > 10.0) & field_h, mask_h)
    halo = near & (excess_h > np.maximum(0.35 * local_h, 25.0)) & ~mask_h
    leak = 0.0
    if int(halo.sum()) >= 8:
        red_h = half(red)
        red_local = _local_median(red_h, field_h)
        red_local = _local_median(np.where(near, red_local, red_h), field_h)  # as for blue-green
        e, r = excess_h[halo], (red_h - red_local)[halo]
        # the slope between the halo's brighter and dimmer halves: a tumor or a background step
        # under the halo shifts both alike and drops out
        split = np.median(e)
        hi, lo = e >= split, e < split
        if lo.any() and hi.any() and np.median(e[hi]) > np.median(e[lo]):
            leak = (np.median(r[hi]) - np.median(r[lo])) / (np.median(e[hi]) - np.median(e[lo]))
        else:
            leak = np.median(r / e)
        leak = float(np.clip(leak, 0.0, 2.0))
    else:  # too little halo to measure the leak by: the glare's whole reach is masked instead
        mask_h = mask_h | near
    up = lambda x: cv2.resize(x, (w, h), interpolation=cv2.INTER_NEAREST)  # noqa: E731
    reach = up(near.astype(np.uint8))
    if leak > 0:
        # where the leak outweighs half of red's own level, the tissue's shade under the glare (a
        # sulcus, a vessel) moves the subtraction by as much as a tumor's signal: masked too
        mask_h = mask_h | (near & (leak * excess_h > LEAK_SHARE_MASKED * red_local))
    mask = up((mask_h | lone).astype(np.uint8)).astype(bool) & field
    out = [c.astype(np.float32) for c in (red, green, blue)]
    box = box_of(reach)
    if box is not None:  # the glare is nought beyond its reach: subtracted within the reach's box only
        y0, y1, x0, x1 = box
        local = cv2.resize(local_h, (w, h), interpolation=cv2.INTER_LINEAR)[y0:y1, x0:x1]
        glare = cv2.multiply(cv2.max(refl[y0:y1, x0:x1] - local, 0.0), reach[y0:y1, x0:x1].astype(np.float32))
        for c, k in zip(out, (leak, 1.0, 1.0)):
            c[y0:y1, x0:x1] = cv2.max(c[y0:y1, x0:x1] - k * glare, 0.0)
    return (*out, mask, leak)


def fill_glare(mask: np.ndarray, glare: np.ndarray) -> np.ndarray:
    """Tumor under reflections: the glare pixels inside the convex hull of each tumor region
    they touch. A reflection on a tumor's edge leaves a notch that the hull closes; one on
    healthy tissue next to a tumor stays healthy, because the hull does not reach into it."""
    n, labels, stats, _ = components(mask)
    out = mask.copy()
    H, W = mask.shape
    for k in range(1, n):
        x, y, w, h = (int(stats[k, i]) for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH,
                                                  cv2.CC_STAT_HEIGHT))
        y0, y1, x0, x1 = max(y - 2, 0), min(y + h + 2, H), max(x - 2, 0), min(x + w + 2, W)
        reg = labels[y0:y1, x0:x1] == k
        g = glare[y0:y1, x0:x1]
        touch = cv2.dilate(reg.astype(np.uint8), structuring_disc(5)).astype(bool) & g
        if not touch.any():
            continue
        cs, _ = cv2.findContours(reg.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        hull = np.zeros(reg.shape, np.uint8)
        cv2.fillPoly(hull, [cv2.convexHull(np.vstack(cs))], 1)
        out[y0:y1, x0:x1] |= hull.astype(bool) & g
    return out


def fit_background(image: np.ndarray, valid: np.ndarray, *, factor: int = 8, iterations: int = 6,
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
        Au = A[use]
        try:  # the normal equations: 6 unknowns, a well-posed basis on [-1, 1], and far faster than lstsq
            coef = np.linalg.solve(Au.T @ Au, Au.T @ logv[use])
        except np.linalg.LinAlgError:  # too few distinct places to fit a quadratic by
            coef, *_ = np.linalg.lstsq(Au, logv[use], rcond=None)
        use = logv - A @ coef < cut  # the lower tail stays in: background is what is not bright
    fit = np.exp(basis @ coef).astype(np.float32)
    return cv2.resize(fit, (w, h), interpolation=cv2.INTER_LINEAR)
