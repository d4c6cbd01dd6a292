"""Chan-Vese level-set segmentation (thesis section 4.2.2, eqs. 4.3-4.12), compiled with numba.

The level set Φ evolves by the semi-implicit scheme of Getreuer (IPOL 2012, eq. 22), the same
Jacobi update scikit-image uses, with the area term ν of eq. 4.12 added:

    Φ' = (Φ + dt δ(Φ) (μ K - ν - λ1 (f - c1)² + λ2 (f - c2)²)) / (1 + μ dt δ(Φ) ΣC)

where K and the C's are the curvature stencil's neighbour sums and weights, δ(s) = ε / (ε² + s²)
is the regularised Dirac delta with ε = 1, and c1, c2 are the mean intensities where Φ > 0 and
Φ ≤ 0. One pass over the image per iteration does the update, the next c1 and c2, and the
change of Φ, so an iteration on a 608 x 608 image costs about a millisecond.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numba
import numpy as np

from .._validate import as_finite_float, as_int, as_positive_float

__all__ = ["ChanVeseResult", "chan_vese", "initial_level_set"]


@dataclass(frozen=True, eq=False)
class ChanVeseResult:
    """The outcome of :func:`chan_vese`.

    Attributes
    ----------
    mask : (H, W) bool ndarray
        Pixels inside the contour (Φ > 0, eq. 4.5).
    phi : (H, W) float32 ndarray
        The final level set Φ; its zero crossing is the contour C (eq. 4.4).
    n_iter : int
        Iterations run (at most ``max_iter``).
    change : float
        RMS change of Φ in the last iteration (the stopping test compares it with ``tol``).
    c1, c2 : float
        Mean intensity inside and outside, on the rescaled intensities the model saw.
    """

    mask: np.ndarray
    phi: np.ndarray
    n_iter: int
    change: float
    c1: float
    c2: float


@numba.njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _cv_pixel(p, xp, xn, yp, yn, f, mu, nu, lambda1, lambda2, dt, c1, c2, one, half, eta):
    """Eq. 4.12's gradient-descent step for one pixel (Getreuer eq. 22, with the area term ν).

    Every constant arrives typed like the image (float32), so LLVM keeps 8 lanes per vector.
    """
    phix0 = half * (xp - xn)
    phiy0 = half * (yp - yn)
    a = xp - p
    b = p - xn
    c = yp - p
    d = p - yn
    C1 = one / np.sqrt(eta + a * a + phiy0 * phiy0)
    C2 = one / np.sqrt(eta + b * b + phiy0 * phiy0)
    C3 = one / np.sqrt(eta + phix0 * phix0 + c * c)
    C4 = one / np.sqrt(eta + phix0 * phix0 + d * d)
    K = xp * C1 + xn * C2 + yp * C3 + yn * C4
    delta = one / (one + p * p)  # ε = h = 1
    data = -nu - lambda1 * (f - c1) * (f - c1) + lambda2 * (f - c2) * (f - c2)
    return (p + dt * delta * (mu * K + data)) / (one + mu * dt * delta * (C1 + C2 + C3 + C4))


@numba.njit(cache=True, fastmath=True, error_model="numpy")
def _cv_iterate(f, valid, spans, phi, out, mu, nu, lambda1, lambda2, dt, c1, c2, one, half, eta):
    """One Jacobi sweep of Φ; returns Σf and the count inside, Σf and the count of valid pixels,
    and Σ(ΔΦ)².

    ``phi`` and ``out`` carry a one-pixel ring that replicates the edge (scikit-image's
    ``np.pad(mode="edge")``), so the sweep is branch-free and vectorises. Pixels outside
    ``valid`` (0) keep their Φ and count in neither mean; row i is swept only over its valid
    span ``spans[i, 0] <= j < spans[i, 1]`` (a circular field of view skips a fifth of the image).
    """
    h, w = f.shape
    s_in = 0.0
    n_in = 0.0
    s_all = 0.0
    n_all = 0.0
    change = 0.0
    for i in range(h):
        j0, j1 = spans[i, 0], spans[i, 1]
        n = j1 - j0
        if n <= 0:
            continue
        # views from the span's start: indices stay non-negative, so numba drops its
        # wraparound checks and LLVM vectorises the loop
        rowu, row, rowd = phi[i, j0:j1 + 2], phi[i + 1, j0:j1 + 2], phi[i + 2, j0:j1 + 2]
        fr, vr, o = f[i, j0:j1], valid[i, j0:j1], out[i + 1, j0 + 1:j1 + 1]
        for k in range(n):
            p = row[k + 1]
            q = _cv_pixel(p, row[k + 2], row[k], rowd[k + 1], rowu[k + 1], fr[k],
                          mu, nu, lambda1, lambda2, dt, c1, c2, one, half, eta)
            v = vr[k]
            q = p + v * (q - p)
            o[k] = q
            change += (q - p) * (q - p)
            inside = v * (q > 0)
            s_in += inside * fr[k]
            n_in += inside
            s_all += v * fr[k]
            n_all += v
    for k in range(w + 2):
        out[0, k] = out[1, k]
        out[h + 1, k] = out[h, k]
    for i in range(h + 2):
        out[i, 0] = out[i, 1]
        out[i, w + 1] = out[i, w]
    return s_in, n_in, s_all, n_all, change


@numba.njit(cache=True, fastmath=True, error_model="numpy")
def _cv_prepare(f, valid, phi, scale, out):
    """Min-max rescale of ``f`` over the valid pixels into ``out`` (float32); the first c1, c2.

    Φ outside the valid pixels is made negative (at most -1) so they start, and stay, outside.
    """
    h, w = f.shape
    lo = np.inf
    hi = -np.inf
    for i in range(h):
        for j in range(w):
            if valid[i, j] > 0:
                x = f[i, j]
                lo = min(lo, x)
                hi = max(hi, x)
            else:
                phi[i, j] = -max(abs(phi[i, j]), 1.0)
    k = scale / (hi - lo) if hi > lo else 0.0
    s_in = 0.0
    n_in = 0.0
    s_out = 0.0
    n_out = 0.0
    for i in range(h):
        for j in range(w):
            y = (f[i, j] - lo) * k
            out[i, j] = y
            v = valid[i, j]
            inside = v * (phi[i, j] > 0)
            s_in += inside * y
            n_in += inside
            s_out += (v - inside) * y
            n_out += v - inside
    c1 = s_in / n_in if n_in > 0 else 0.0
    c2 = s_out / n_out if n_out > 0 else 0.0
    return c1, c2, n_in + n_out


@numba.njit(cache=True)
def _cv_spans(valid):
    """Per row, the first and one-past-last column with a valid pixel ((0, 0) for none)."""
    h, w = valid.shape
    spans = np.zeros((h, 2), np.int64)
    for i in range(h):
        j0 = 0
        while j0 < w and valid[i, j0] == 0:
            j0 += 1
        j1 = w
        while j1 > j0 and valid[i, j1 - 1] == 0:
            j1 -= 1
        spans[i, 0] = j0
        spans[i, 1] = j1
    return spans


def initial_level_set(shape, init: str = "circle", *, size_px: float = 50.0) -> np.ndarray:
    """The thesis' initial level sets Φ0 (Fig. 4.3).

    Parameters
    ----------
    shape : (int, int)
        Image shape (rows, columns).
    init : {"circle", "chessboard"}
        ``"circle"``: Φ0 = (r0 - d) / r0, positive inside a circle of radius ``size_px`` at the
        image centre (d is the distance to the centre). ``"chessboard"``:
        Φ0 = sin(π x / s) sin(π y / s), squares of width s = ``size_px``.
    size_px : float
        Circle radius or square width [pixels]; the thesis used 50.

    Examples
    --------
    >>> phi = initial_level_set((5, 5), "circle", size_px=1.5)
    >>> (phi > 0).astype(int)
    array([[0, 0, 0, 0, 0],
           [0, 1, 1, 1, 0],
           [0, 1, 1, 1, 0],
           [0, 1, 1, 1, 0],
           [0, 0, 0, 0, 0]])
    """
    if (not isinstance(shape, (tuple, list)) or len(shape) != 2
            or not all(isinstance(s, (int, np.integer)) and s > 0 for s in shape)):
        raise ValueError(f"shape must be two positive integers (rows, columns), got {shape!r}")
    s = as_positive_float(size_px, "size_px")
    h, w = int(shape[0]), int(shape[1])
    y = np.arange(h, dtype=np.float64)[:, None]
    x = np.arange(w, dtype=np.float64)[None, :]
    if init == "circle":
        d = np.sqrt((x - (w - 1) / 2.0) ** 2 + (y - (h - 1) / 2.0) ** 2)
        return (s - d) / s
    if init == "chessboard":
        return np.sin(np.pi * y / s) * np.sin(np.pi * x / s)
    raise ValueError(f"init must be 'circle', 'chessboard' or an array, got {init!r}")


@functools.lru_cache(maxsize=8)
def _cv_initial_cached(shape, init, size_px):
    """Fig. 4.3's Φ0, cached: a stream of SFE frames all start from the same one."""
    return initial_level_set(shape, init, size_px=size_px).astype(np.float32)


def chan_vese(image, *, mu: float = 1.0, nu: float = 125.0, lambda1: float = 2.0, lambda2: float = 2.1,
              dt: float = 0.1, max_iter: int = 50, tol: float = 0.1, init="circle",
              init_size_px: float = 50.0, intensity_range: float = 255.0, mask=None) -> ChanVeseResult:
    """Two-phase Chan-Vese segmentation by level-set evolution (thesis eq. 4.12).

    Parameters
    ----------
    image : (H, W) array_like
        Grey image (any real dtype). It is rescaled to ``[0, intensity_range]`` first, so the
        weights mean the same on every image.
    mu : float
        Weight of the contour length (μ ≥ 0).
    nu : float
        Weight of the enclosed area (ν ≥ 0). Positive ν shrinks the inside.
    lambda1, lambda2 : float
        Weights of the squared deviation from the mean inside (c1) and outside (c2).
    dt : float
        Time step of the gradient descent.
    max_iter : int
        Most iterations to run.
    tol : float
        Stop once the RMS change of Φ in one iteration falls below this (the thesis' L2
        tolerance, normalised by the number of pixels as in scikit-image).
    init : {"circle", "chessboard"} or (H, W) array_like
        Initial level set Φ0 (Fig. 4.3); see :func:`initial_level_set`.
    init_size_px : float
        Radius of the initial circle, or width of the chessboard's squares [pixels].
    intensity_range : float
        Intensities are min-max rescaled to ``[0, intensity_range]``. The default 255 is the
        8-bit range the thesis tuned ν = 125 and λ1, λ2 on; 1.0 reproduces scikit-image's scale.
    mask : (H, W) bool array_like, optional
        Pixels to segment (for example the SFE's circular field of view). Pixels outside stay
        outside the contour and count in neither mean.

    Returns
    -------
    ChanVeseResult
        ``mask`` (Φ > 0), ``phi``, ``n_iter``, the last ``change``, and ``c1``, ``c2``.

    Notes
    -----
    The defaults are the thesis' (Fig. 4.5): μ = 1, ν = 125, λ1 = 2.0, λ2 = 2.1, dt = 0.1 and
    h = 1. h is the grid spacing of the finite differences: derivatives are taken per pixel,
    and, as in Chan and Vese's paper, the Heaviside and delta functions are regularised with
    ε = h = 1 (δ(s) = 1 / (1 + s²)). Without ν this is exactly scikit-image's
    ``chan_vese`` scheme, which is the test oracle.

    References
    ----------
    Thesis section 4.2.2; T. Chan and L. Vese, "Active contours without edges", IEEE TIP 10(2),
    2001; P. Getreuer, "Chan-Vese segmentation", IPOL 2 (2012).

    Examples
    --------
    >>> img = np.zeros((40, 40)); img[10:30, 10:30] = 1.0
    >>> r = chan_vese(img, init_size_px=5)
    >>> int(r.mask.sum()), bool(r.mask[20, 20]), bool(r.mask[2, 2])
    (400, True, False)
    """
    f = np.asarray(image)
    if f.dtype == bool or not (np.issubdtype(f.dtype, np.integer) or np.issubdtype(f.dtype, np.floating)):
        raise TypeError(f"image must be a real-valued array, got dtype {f.dtype}")
    if f.ndim != 2 or f.size == 0:
        raise ValueError(f"image must be a non-empty 2D (H, W) grey image, got shape {f.shape}")
    f = np.ascontiguousarray(f, dtype=np.float64 if f.dtype == np.float64 else np.float32)
    if not np.isfinite(f.sum(dtype=np.float64)):
        raise ValueError("image must be finite, got NaN or inf")
    mu_ = as_finite_float(mu, "mu")
    nu_ = as_finite_float(nu, "nu")
    l1 = as_finite_float(lambda1, "lambda1")
    l2 = as_finite_float(lambda2, "lambda2")
    if mu_ < 0 or nu_ < 0 or l1 <= 0 or l2 <= 0:
        raise ValueError(f"need mu >= 0, nu >= 0, lambda1 > 0 and lambda2 > 0, got mu={mu_}, nu={nu_}, "
                         f"lambda1={l1}, lambda2={l2}")
    dt_ = as_positive_float(dt, "dt")
    tol_ = as_finite_float(tol, "tol")
    max_iter = as_int(max_iter, "max_iter", min=0)
    scale = as_positive_float(intensity_range, "intensity_range")

    if isinstance(init, str):
        phi = _cv_initial_cached(f.shape, init, float(as_positive_float(init_size_px, "init_size_px"))).copy()
    else:
        phi = np.array(init, dtype=np.float32)
        if phi.shape != f.shape:
            raise ValueError(f"init must be 'circle', 'chessboard' or an array of shape {f.shape}, "
                             f"got shape {phi.shape}")
        if not np.all(np.isfinite(phi)):
            raise ValueError("init must be finite, got NaN or inf")
    T = np.float32
    if mask is None:
        valid = np.ones(f.shape, T)
    else:
        m = np.asarray(mask)
        if m.shape != f.shape:
            raise ValueError(f"mask must have shape {f.shape}, got {m.shape}")
        m = m.astype(bool)
        if not m.any():
            raise ValueError("mask must select at least one pixel, got none")
        valid = m.astype(T)

    f32 = np.empty(f.shape, T)
    c1, c2, n_all = _cv_prepare(f, valid, phi, scale, f32)
    buf = np.pad(phi, 1, mode="edge")
    out = buf.copy()  # pixels outside the spans are never swept: both buffers hold their Φ
    spans = _cv_spans(valid)
    consts = tuple(T(x) for x in (mu_, nu_, l1, l2, dt_))
    n = 0
    change = np.inf
    while n < max_iter and change > tol_:
        s_in, n_in, s_all, n_all, sq = _cv_iterate(f32, valid, spans, buf, out, *consts, T(c1), T(c2),
                                                    T(1.0), T(0.5), T(1e-16))
        buf, out = out, buf
        c1 = s_in / n_in if n_in > 0 else 0.0
        c2 = (s_all - s_in) / (n_all - n_in) if n_all > n_in else 0.0
        change = float(np.sqrt(sq / n_all))
        n += 1
    phi = np.ascontiguousarray(buf[1:-1, 1:-1])
    inside = phi > 0
    if mask is not None:
        inside &= valid > 0
    return ChanVeseResult(mask=inside, phi=phi, n_iter=n, change=float(change), c1=c1, c2=c2)
