"""Seeded synthetic mmSFE fluorescence images with ground truth (thesis sections 4.2.3-4.2.4).

The image formation follows what the thesis describes of the mmSFE (Figs. 4.5-4.7):

- red is the PpIX emission: tumor at ``tb_ratio`` times the background autofluorescence, with
  diffuse margins; the autofluorescence varies smoothly across the field and with the tissue's
  reflectance;
- blue and green collect the reflectance of the tissue;
- laser reflections on the wet surface saturate blue and green and leak into red, so they look
  like tumor in the red channel alone (Fig. 4.6);
- impulse (salt-and-pepper) noise from the photomultipliers;
- a circular field of view, black outside.

The simulator's fluorescence frames (:mod:`toolkit.sim`) use the same model through
:func:`fluorescence_rgb`; :func:`make_fluorescence_image` draws images directly, with random
tumor blobs and reflections, for accuracy studies such as Dice against T/B.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .._validate import as_finite_float, as_int, as_positive_float

__all__ = ["FluorescenceModel", "SyntheticFluorescence", "dice", "fluorescence_rgb", "make_fluorescence_image"]


@dataclass(frozen=True)
class FluorescenceModel:
    """Parameters of the mmSFE fluorescence image (thesis sections 4.2.3-4.2.4, Figs. 4.6-4.7).

    Red is the PpIX emission: tumor at ``tb_ratio`` times the background autofluorescence
    (``background`` grey levels), which varies smoothly across the field by
    ``background_variation``. Blue and green collect the reflectance, scaled by
    ``reflectance``. Laser reflections on the wet surface saturate blue and green and leak into
    red by ``leak``. ``salt_pepper`` is the share of pixels hit by impulse noise.
    """

    tb_ratio: float = 3.0
    background: float = 35.0
    background_variation: float = 0.35
    reflectance: float = 0.55
    leak: float = 0.6
    salt_pepper: float = 0.01
    seed: int = 0


def fluorescence_rgb(reflectance_rgb, fluorophore, specular, field, model: FluorescenceModel) -> np.ndarray:
    """The mmSFE's RGB fluorescence image (uint8) from the scene's maps.

    Parameters
    ----------
    reflectance_rgb : (H, W, 3) float array
        Tissue colour as the SFE's light shows it, 0-255.
    fluorophore : (H, W) float array
        PpIX concentration in [0, 1] (1 in the tumor core, diffuse at the margins).
    specular : (H, W) float array
        Specular intensity in [0, 1] of the wet surface.
    field : (H, W) bool array
        Pixels inside the field of view (black elsewhere).
    model : FluorescenceModel
    """
    colour = np.asarray(reflectance_rgb, np.float32)
    conc = np.asarray(fluorophore, np.float32)
    spec = np.asarray(specular, np.float32)
    hit = np.asarray(field, bool)
    h, w = conc.shape
    if colour.shape != (h, w, 3) or spec.shape != (h, w) or hit.shape != (h, w):
        raise ValueError(f"reflectance_rgb, fluorophore, specular and field must share the shape {(h, w)}, got "
                         f"{colour.shape}, {conc.shape}, {spec.shape}, {hit.shape}")
    fl = model
    rng = np.random.default_rng([fl.seed, 31])
    u, v = np.meshgrid(np.linspace(-1, 1, w, dtype=np.float32), np.linspace(-1, 1, h, dtype=np.float32))
    a, b, c = rng.uniform(-1, 1, 3)
    auto = fl.background * (1.0 + fl.background_variation * (a * u + b * v + c * (u * u + v * v - 0.66)))
    grey = colour.mean(axis=2)
    red = auto * (1.0 + (fl.tb_ratio - 1.0) * conc) * (0.6 + 0.4 * grey / 255.0)
    glare = 400.0 * spec
    out = np.empty((h, w, 3), np.float32)
    out[..., 0] = red + fl.leak * glare
    out[..., 1] = fl.reflectance * colour[..., 1] + glare
    out[..., 2] = fl.reflectance * colour[..., 2] + glare
    if fl.salt_pepper > 0:
        noise = rng.random((h, w))
        out[noise < fl.salt_pepper / 2] = 0.0
        out[noise > 1 - fl.salt_pepper / 2] = 255.0
    out[~hit] = 0.0
    return np.clip(out, 0, 255).astype(np.uint8)


@dataclass(frozen=True, eq=False)
class SyntheticFluorescence:
    """A generated fluorescence image and its ground truth.

    Attributes
    ----------
    rgb : (H, W, 3) uint8
        The image.
    tumor : (H, W) bool
        True tumor: fluorophore concentration >= 0.5 (the middle of the diffuse margin).
    reflections : (H, W) bool
        Pixels where laser reflections add at least 40 grey levels of glare.
    field : (H, W) bool
        The circular field of view.
    fluorophore : (H, W) float32
        Concentration in [0, 1].
    tb_ratio : float
        Nominal tumor-to-background ratio of the fluorophore (core against background).
    """

    rgb: np.ndarray
    tumor: np.ndarray
    reflections: np.ndarray
    field: np.ndarray
    fluorophore: np.ndarray
    tb_ratio: float


def frame_args(seed, tb_ratio, size) -> tuple:
    """A generated frame's seed, T/B (> 1) and size (>= 64 px), checked: ``(seed, tb, size)``."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an integer, got {type(seed).__name__}")
    tb = as_finite_float(tb_ratio, "tb_ratio")
    if tb <= 1.0:
        raise ValueError(f"tb_ratio must be > 1, got {tb}")
    return int(seed), tb, as_int(size, "size", min=64)


def _syn_smooth_noise(rng, size: int, cells: int) -> np.ndarray:
    """Smooth random field in [-1, 1]: a cells x cells grid upsampled bicubically."""
    small = rng.uniform(-1, 1, (cells, cells)).astype(np.float32)
    return np.clip(cv2.resize(small, (size, size), interpolation=cv2.INTER_CUBIC), -1, 1)


def _syn_blob(rng, size: int, centre, radius: float) -> np.ndarray:
    """A lobed blob: r(θ) = r0 (1 + Σ a_k cos(kθ + φ_k)), k = 2..5."""
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    dx, dy = x - centre[0], y - centre[1]
    theta = np.arctan2(dy, dx)
    r = np.full_like(theta, radius)
    for k in range(2, 6):
        r += radius * rng.uniform(0.0, 0.28 / k) * np.cos(k * theta + rng.uniform(0, 2 * np.pi))
    return np.hypot(dx, dy) <= r


def make_fluorescence_image(seed: int = 0, *, tb_ratio: float = 3.0, size: int = 608, n_tumors: int | None = None,
                            n_reflections: int | None = None, margin_px: float = 6.0, fov: bool = True,
                            **model) -> SyntheticFluorescence:
    """A seeded synthetic mmSFE fluorescence image with tumor blobs, reflections and noise.

    Parameters
    ----------
    seed : int
        Everything random follows from it.
    tb_ratio : float
        Tumor-to-background ratio of the fluorophore, > 1 (the thesis measured 1.95-6.92).
    size : int
        Image width and height [pixels]; the SFE's is about 600.
    n_tumors, n_reflections : int, optional
        Number of tumor blobs (default 1-3) and of laser reflections (default 1-4).
    margin_px : float
        Width (Gaussian sigma) of the tumors' diffuse margins [pixels].
    fov : bool
        Black out everything outside the inscribed circle, as the SFE does.
    **model
        Further :class:`FluorescenceModel` fields (``background``, ``background_variation``,
        ``reflectance``, ``leak``, ``salt_pepper``).

    Examples
    --------
    >>> img = make_fluorescence_image(3, tb_ratio=4.0, size=128)
    >>> img.rgb.shape, img.rgb.dtype, bool(img.tumor.any())
    ((128, 128, 3), dtype('uint8'), True)
    """
    seed, tb, size = frame_args(seed, tb_ratio, size)
    margin = as_positive_float(margin_px, "margin_px")
    unknown = set(model) - {"background", "background_variation", "reflectance", "leak", "salt_pepper"}
    if unknown:
        raise TypeError(f"unknown option(s) {sorted(unknown)}")
    rng = np.random.default_rng([int(seed), 4242])
    size = int(size)
    half = (size - 1) / 2.0
    radius_fov = size / 2.0 - 1.0
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    field = np.hypot(x - half, y - half) <= radius_fov if fov else np.ones((size, size), bool)

    # tissue reflectance: pinkish, with patches at two scales and darker sulci-like bands
    tone = 0.75 + 0.15 * _syn_smooth_noise(rng, size, 6) + 0.08 * _syn_smooth_noise(rng, size, 24)
    bands = np.abs(_syn_smooth_noise(rng, size, 10)) < 0.06
    tone = np.where(bands, tone * 0.7, tone)
    colour = np.dstack([230 * tone, 150 * tone, 140 * tone]).astype(np.float32)

    nt = int(rng.integers(1, 4)) if n_tumors is None else int(n_tumors)
    tumor_sharp = np.zeros((size, size), bool)
    for _ in range(nt):
        r0 = rng.uniform(0.07, 0.22) * size
        rho = rng.uniform(0, 0.62 * radius_fov - r0 * 0.3)
        ang = rng.uniform(0, 2 * np.pi)
        centre = (half + rho * np.cos(ang), half + rho * np.sin(ang))
        tumor_sharp |= _syn_blob(rng, size, centre, r0)
    conc = cv2.GaussianBlur(tumor_sharp.astype(np.float32), (0, 0), margin)
    conc = np.clip(conc + 0.08 * _syn_smooth_noise(rng, size, 40) * conc, 0, 1)  # uneven uptake inside

    nr = int(rng.integers(1, 5)) if n_reflections is None else int(n_reflections)
    spec = np.zeros((size, size), np.float32)
    for _ in range(nr):
        rho = rng.uniform(0, 0.85 * radius_fov)
        ang = rng.uniform(0, 2 * np.pi)
        cx, cy = half + rho * np.cos(ang), half + rho * np.sin(ang)
        s = rng.uniform(0.008, 0.025) * size
        spec += np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * s * s))
    spec = np.clip(spec, 0, 1) * field

    fm = FluorescenceModel(tb_ratio=tb, seed=int(rng.integers(2**31)), **model)
    rgb = fluorescence_rgb(colour, conc, spec, field, fm)
    return SyntheticFluorescence(rgb=rgb, tumor=(conc >= 0.5) & field, reflections=(400.0 * spec >= 40.0) & field,
                                 field=field, fluorophore=conc, tb_ratio=tb)


def dice(a, b) -> float:
    """Dice overlap 2|A ∩ B| / (|A| + |B|) of two masks (1.0 when both are empty).

    Examples
    --------
    >>> dice(np.array([1, 1, 0, 0], bool), np.array([1, 0, 0, 0], bool))
    0.6666666666666666
    """
    m1, m2 = np.asarray(a, bool), np.asarray(b, bool)
    if m1.shape != m2.shape:
        raise ValueError(f"masks must have the same shape, got {m1.shape} and {m2.shape}")
    total = int(m1.sum()) + int(m2.sum())
    return 1.0 if total == 0 else 2.0 * int(np.count_nonzero(m1 & m2)) / total
