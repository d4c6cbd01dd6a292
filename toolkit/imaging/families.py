"""Independent families of synthetic SFE fluorescence frames, for judging segmentation on images
it was not tuned on (issue 31).

The physics is the mmSFE's (thesis §4.2.3-4.2.4): a circular field, black outside; red is the
PpIX emission, the tumor at ``tb_ratio`` times the background autofluorescence; blue and green
collect the tissue's reflectance; laser reflections on the wet surface saturate blue and green
and leak into red. Everything else is drawn by each family from its own code and parameters,
not as variations of :func:`~toolkit.imaging.make_fluorescence_image` (whose images the
defaults were tuned on), and none of it calls that generator's image formation:

============  ===========  ============  ==========================  ====================  ==================
family        margins      tumor         background                  reflections           noise
============  ===========  ============  ==========================  ====================  ==================
``smooth``    sharp        blobs         a smooth gradient           many small            Poisson (photons)
``vascular``  diffuse      tendrils      vessel-shaped               along the vessels     salt and pepper
``speckled``  ragged       many spots    vignetting                  few large             scan-ring artefacts
============  ===========  ============  ==========================  ====================  ==================

The ground truth is where the fluorophore is at least half its core concentration.

Examples
--------
>>> img = make_family_image("vascular", 3, tb_ratio=2.5, size=160)
>>> img.rgb.shape, bool(img.tumor.any()), img.tb_ratio
((160, 160, 3), True, 2.5)
"""

from __future__ import annotations

import cv2
import numpy as np

from .synthetic import SyntheticFluorescence, frame_args

__all__ = ["FAMILIES", "make_family_image"]

FAMILIES = ("smooth", "vascular", "speckled")


def _field(size: int):
    half = (size - 1) / 2.0
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    u, v = (x - half) / half, (y - half) / half
    return x, y, u, v, np.hypot(u, v) <= 1.0 - 2.0 / size


def _noise(rng, size: int, cells: int) -> np.ndarray:
    """A smooth random field in about [-1, 1] (bilinear from a coarse grid, then blurred)."""
    small = rng.normal(0.0, 1.0, (cells, cells)).astype(np.float32)
    big = cv2.resize(small, (size, size), interpolation=cv2.INTER_LINEAR)
    return cv2.GaussianBlur(big, (0, 0), size / cells / 2.0) / 1.5


# ---------------------------------------------------------------- tumor shapes (a binary design)

def _blobs(rng, size, u, v):
    """One or two rotated ellipses."""
    out = np.zeros((size, size), bool)
    for _ in range(int(rng.integers(1, 3))):
        cu, cv_ = rng.uniform(-0.45, 0.45, 2)
        a, b = rng.uniform(0.12, 0.32), rng.uniform(0.08, 0.22)
        t = rng.uniform(0, np.pi)
        du, dv = u - cu, v - cv_
        p, q = du * np.cos(t) + dv * np.sin(t), -du * np.sin(t) + dv * np.cos(t)
        out |= (p / a) ** 2 + (q / b) ** 2 <= 1.0
    return out


def _tendrils(rng, size, u, v):
    """A core with two to five thin random-walk tendrils (3-8 px wide)."""
    img = np.zeros((size, size), np.uint8)
    c = np.array(rng.uniform(0.3, 0.7, 2)) * size
    cv2.circle(img, tuple(int(round(k)) for k in c), int(rng.uniform(0.06, 0.12) * size), 1, -1)
    for _ in range(int(rng.integers(2, 6))):
        p, heading = c.copy(), rng.uniform(0, 2 * np.pi)
        width = int(rng.integers(3, 9))
        for _ in range(int(rng.integers(8, 16))):
            heading += rng.normal(0.0, 0.35)
            q = p + rng.uniform(0.015, 0.03) * size * np.array([np.cos(heading), np.sin(heading)])
            cv2.line(img, tuple(int(round(k)) for k in p), tuple(int(round(k)) for k in q), 1, width)
            p = q
    return img.astype(bool)


def _spots(rng, size, u, v):
    """Six to twenty small discs in a loose cluster."""
    img = np.zeros((size, size), np.uint8)
    c = rng.uniform(0.35, 0.65, 2) * size
    for _ in range(int(rng.integers(6, 21))):
        p = c + rng.normal(0.0, 0.13 * size, 2)
        cv2.circle(img, tuple(int(round(k)) for k in p), int(rng.uniform(0.008, 0.025) * size) + 2, 1, -1)
    return img.astype(bool)


# ---------------------------------------------------------------- margin profiles (design -> concentration)

def _signed_distance(design):
    inside = cv2.distanceTransform(design.astype(np.uint8), cv2.DIST_L2, 5)
    outside = cv2.distanceTransform((~design).astype(np.uint8), cv2.DIST_L2, 5)
    return (inside - outside).astype(np.float32)  # > 0 inside [px]


def _sharp(rng, design, size):
    return cv2.GaussianBlur(design.astype(np.float32), (0, 0), float(rng.uniform(0.8, 1.6)))


def _diffuse(rng, design, size):
    width = float(rng.uniform(4.0, 9.0))  # the logistic's scale [px]: a wide, soft edge
    return 1.0 / (1.0 + np.exp(np.clip(-_signed_distance(design) / width, -60.0, 60.0)))


def _ragged(rng, design, size):
    d = _signed_distance(design) + 4.0 * _noise(rng, size, max(8, size // 6))  # a torn, fine-grained edge
    return 1.0 / (1.0 + np.exp(np.clip(-d / 1.5, -60.0, 60.0)))


# ---------------------------------------------------------------- background: (autofluorescence gain, light)
# Each returns the autofluorescence's own pattern and the share of light the optics deliver and
# collect across the field, which scales every channel alike (the tumor's T/B stays local).

def _vessel_map(rng, size):
    """Branching vessels: (mask of centre lines, soft map in [0, 1])."""
    img = np.zeros((size, size), np.uint8)
    for _ in range(int(rng.integers(2, 5))):
        p = rng.uniform(0, size, 2)
        heading = rng.uniform(0, 2 * np.pi)
        for _ in range(40):
            heading += rng.normal(0.0, 0.2)
            q = p + 0.03 * size * np.array([np.cos(heading), np.sin(heading)])
            cv2.line(img, tuple(int(round(k)) for k in p), tuple(int(round(k)) for k in q), 1,
                     int(rng.integers(4, 10)))
            p = q
    soft = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 2.5)
    return img.astype(bool), np.clip(soft, 0, 1)


def _gradient(rng, size, u, v, vessels):
    """Light falling off across the field (an oblique illumination)."""
    a, b = rng.uniform(-1, 1, 2)
    return 1.0, 1.0 + float(rng.uniform(0.3, 0.6)) * (a * u + b * v) / np.hypot(a, b)


def _vessels(rng, size, u, v, vessels):
    """Red emission dimmer along the vessels, under even light: hemoglobin's Soret band (about
    415 nm) absorbs the 405 nm excitation before it reaches the autofluorophores or the PpIX, so
    both the background and any tumor under a vessel glow less (by 35-65 % on its centre line)."""
    return 1.0 - float(rng.uniform(0.35, 0.65)) * vessels[1], 1.0


def _vignetting(rng, size, u, v, vessels):
    """The optics' fall-off towards the rim of the field."""
    return 1.0, 1.0 - float(rng.uniform(0.3, 0.55)) * (u * u + v * v)


# ---------------------------------------------------------------- laser reflections (glare in [0, 1])

def _many_small(rng, size, x, y, vessels):
    out = np.zeros((size, size), np.float32)
    for _ in range(int(rng.integers(10, 31))):
        cx, cy = rng.uniform(0, size, 2)
        s = float(rng.uniform(1.0, 3.0))
        out += np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * s * s))
    return out


def _few_large(rng, size, x, y, vessels):
    out = np.zeros((size, size), np.float32)
    for _ in range(int(rng.integers(1, 3))):
        cx, cy = rng.uniform(0.2, 0.8, 2) * size
        s1, s2 = rng.uniform(0.02, 0.05) * size, rng.uniform(0.008, 0.02) * size
        t = rng.uniform(0, np.pi)
        p, q = (x - cx) * np.cos(t) + (y - cy) * np.sin(t), -(x - cx) * np.sin(t) + (y - cy) * np.cos(t)
        out += np.exp(-(p * p / (2 * s1 * s1) + q * q / (2 * s2 * s2)))
    return out


def _along_vessels(rng, size, x, y, vessels):
    lines = vessels[0]
    thin = cv2.erode(lines.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=2).astype(np.float32)
    keep = _noise(rng, size, 12) > 0.3  # highlights on parts of the vessels' wet surface
    return cv2.GaussianBlur(thin * keep, (0, 0), 1.2) * 3.0


# ---------------------------------------------------------------- detector noise (on 0-255 floats)

def _poisson(rng, img, u, v):
    gain = float(rng.uniform(0.4, 1.0))  # photons per grey level: about 15-35 photons in the background
    return rng.poisson(np.clip(img, 0, None) * gain).astype(np.float32) / gain


def _salt_pepper(rng, img, u, v):
    share = float(rng.uniform(0.005, 0.02))
    hit = rng.random(img.shape[:2])
    out = img.copy()
    out[hit < share / 2] = 0.0
    out[hit > 1 - share / 2] = 255.0
    return out


def _scan_rings(rng, img, u, v):
    """The spiral scan's artefacts: concentric rings of gain, jittered ring to ring, and read noise."""
    r = np.hypot(u, v)
    period = float(rng.uniform(0.02, 0.05))
    ring = np.floor(r / period).astype(int)
    jitter = rng.normal(0.0, 0.06, ring.max() + 1).astype(np.float32)[ring]
    gain = 1.0 + 0.05 * np.sin(2 * np.pi * r / period + rng.uniform(0, 2 * np.pi)) + jitter
    return img * gain[..., None] + rng.normal(0.0, 3.0, img.shape).astype(np.float32)


_RECIPES = {
    "smooth": dict(vessels=False, shape=_blobs, margin=_sharp, background=_gradient, reflections=_many_small, noise=_poisson,
                   level=(30.0, 45.0), leak=(0.4, 0.7), tissue=(225, 150, 140)),
    "vascular": dict(vessels=True, shape=_tendrils, margin=_diffuse, background=_vessels, reflections=_along_vessels,
                     noise=_salt_pepper, level=(22.0, 35.0), leak=(0.5, 0.9), tissue=(215, 135, 135)),
    "speckled": dict(vessels=False, shape=_spots, margin=_ragged, background=_vignetting, reflections=_few_large,
                     noise=_scan_rings, level=(35.0, 55.0), leak=(0.3, 0.6), tissue=(235, 165, 150)),
}


def make_family_image(family: str, seed: int = 0, *, tb_ratio: float = 3.0, size: int = 608) -> SyntheticFluorescence:
    """A seeded fluorescence frame of one of :data:`FAMILIES`, with its ground truth.

    Parameters
    ----------
    family : str
        "smooth", "vascular" or "speckled" (see the module notes).
    seed : int
    tb_ratio : float
        The fluorophore's tumor-to-background ratio, > 1 (the thesis measured 2.87 ± 1.08).
    size : int
        Width and height [pixels].
    """
    if family not in _RECIPES:
        raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")
    seed, tb, size = frame_args(seed, tb_ratio, size)
    recipe = _RECIPES[family]
    rng = np.random.default_rng([int(seed), 31, FAMILIES.index(family)])
    x, y, u, v, field = _field(size)
    vessels = _vessel_map(rng, size) if recipe["vessels"] else None
    # the tissue's reflectance: its tone, textured at two scales, darker along the vessels
    tone = 0.8 + 0.12 * _noise(rng, size, 5) + 0.06 * _noise(rng, size, 30)
    if vessels is not None:
        tone = tone * (1.0 - 0.35 * vessels[1])
    colour = np.dstack([c * tone for c in recipe["tissue"]]).astype(np.float32)
    design = recipe["shape"](rng, size, u, v) & field
    if not design.any():  # a cluster drawn outside the field: one disc in the middle
        design = (u * u + v * v <= 0.04) & field
    conc = np.clip(recipe["margin"](rng, design, size), 0.0, 1.0).astype(np.float32)
    gain, light = recipe["background"](rng, size, u, v, vessels)
    auto = float(rng.uniform(*recipe["level"])) * gain
    glare = np.clip(recipe["reflections"](rng, size, x, y, vessels), 0.0, 1.0) * field
    leak = float(rng.uniform(*recipe["leak"]))
    grey = colour.mean(axis=2) / 255.0
    img = np.empty((size, size, 3), np.float32)
    img[..., 0] = auto * (1.0 + (tb - 1.0) * conc) * (0.7 + 0.3 * grey) + leak * 400.0 * glare
    img[..., 1] = 0.5 * colour[..., 1] + 400.0 * glare
    img[..., 2] = 0.5 * colour[..., 2] + 400.0 * glare
    img *= np.clip(np.broadcast_to(light, (size, size)), 0.05, None)[..., None].astype(np.float32)
    img = recipe["noise"](rng, img, u, v)
    img[~field] = 0.0
    rgb = np.clip(img, 0, 255).astype(np.uint8)
    return SyntheticFluorescence(rgb=rgb, tumor=(conc >= 0.5) & field, reflections=(400.0 * glare >= 40.0),
                                 field=field, fluorophore=conc, tb_ratio=tb)
