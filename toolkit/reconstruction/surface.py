"""The cavity's surface model: a thin-plate-spline surface z = f(x, y) (thesis eq. 4.15).

The thesis solves the TPS's (n + 3) x (n + 3) system by QR: O(n³), two seconds for 2000 points.
Here the same energy,

    E(f) = Σ_i (z_i - f(x_i, y_i))² + λ ∬ (f_xx² + 2 f_xy² + f_yy²) dx dy,

is minimised over the values of f on a regular grid (0.25 mm by default), with f bilinear
between nodes for the data term and second differences for the bending term. That is a sparse,
banded linear system whose size depends on the area, not on the number of points. 20,000 points
fit in about 0.1 s, and the grid is then evaluated by a bicubic spline, vectorised.

For points spaced more widely than the grid this is the thin-plate spline itself, up to the
grid's discretisation. The tests compare it with scipy's ``RBFInterpolator(kernel=
"thin_plate_spline")`` at equal smoothing. scipy's ``smoothing`` is 8πλ in these units, because
r² log r / 8π is the biharmonic Green's function.

Beyond the thesis, two things for the places the points do not reach:

- **A quadratic trend.** The spline's null space is the plane: across a hole in the points (a
  washed-out, feature-sparse patch) and beyond their edge it tends to a plane, while the cavity
  is a dome, and on the rim's steep wall the plane lies below it. By default the least-squares quadric of the points is
  taken out first and the spline fits what is left (a thin-plate spline with a quadratic drift,
  as in universal kriging). Where points are dense the fit is the same; in holes it follows the
  dome's curvature: on five trials' clouds the mean error 3 mm or more from any point fell from
  0.27-1.06 mm to 0.12-0.81 mm. (Trial 80's collision was not this: there the cloud had a
  wrong island, and the tumor masks' heights fixed it, ``heights``.)
- **Support.** :meth:`Surface.support_mm` is the distance from a place within which ten fitted
  points lie (in the dense cloud about 0.3 mm). The error grows with it (mean 0.05 mm on the
  points, about 0.1 + 0.1 mm per mm further), so it is the model's local uncertainty that the
  planner's clearance follows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy import ndimage
from scipy.interpolate import RectBivariateSpline
from scipy.sparse.linalg import splu

from .._validate import as_finite_float, as_int, as_points, as_positive_float

__all__ = ["Surface", "fit_surface"]


@dataclass(frozen=True, eq=False)
class Surface:
    """A fitted height field z = f(x, y) over a rectangle of the world XY plane.

    Attributes
    ----------
    x, y : (nx,), (ny,) ndarray
        Grid node coordinates [mm].
    z : (ny, nx) ndarray
        Height at the nodes [mm].
    smoothing : float
        λ of eq. 4.15.
    rms_residual_mm : float
        RMS of z_i - f(x_i, y_i) over the fitted points.
    n_points : int
        Number of points fitted.
    support : (ny, nx) ndarray or None
        Distance from each node within which ``support_count`` fitted points lie, in the XY
        plane [mm], at most 10 mm (:meth:`support_mm`). None: not known.
    trend : str or None
        "quadratic" if a least-squares quadric was taken out before the spline (see the module
        notes), else None.
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    smoothing: float
    rms_residual_mm: float
    n_points: int
    support: np.ndarray | None = None
    trend: str | None = None

    def __post_init__(self):
        object.__setattr__(self, "_spline", RectBivariateSpline(self.y, self.x, self.z, kx=3, ky=3, s=0))

    @property
    def extent(self) -> tuple:
        """(x_min, x_max, y_min, y_max) [mm]."""
        return float(self.x[0]), float(self.x[-1]), float(self.y[0]), float(self.y[-1])

    def contains(self, x, y) -> np.ndarray:
        """True where (x, y) lies inside the fitted rectangle (elsewhere the model is unknown)."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        return (x >= self.x[0]) & (x <= self.x[-1]) & (y >= self.y[0]) & (y <= self.y[-1])

    def height(self, x, y) -> np.ndarray:
        """f(x, y) [mm], vectorised and broadcasting; NaN outside the fitted rectangle."""
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        out = self._spline.ev(y.ravel(), x.ravel()).reshape(x.shape)
        return np.where(self.contains(x, y), out, np.nan)

    def support_mm(self, x, y) -> np.ndarray:
        """Distance from (x, y) within which ten of the points the surface was fitted to lie [mm]
        (``fit_surface(support_count=...)``), vectorised
        (bilinear between the grid's nodes, so to within about half a node); NaN outside the
        fitted rectangle, and everywhere if the support is not known.

        The model's error grows with it: this is where the surface is measured and where it is
        only interpolated (a feature-sparse patch, beyond the scanned area).
        """
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        if self.support is None:
            return np.full(x.shape, np.nan)
        h = float(self.x[1] - self.x[0])
        fx = np.clip((x - self.x[0]) / h, 0.0, len(self.x) - 1.0)
        fy = np.clip((y - self.y[0]) / h, 0.0, len(self.y) - 1.0)
        out = ndimage.map_coordinates(self.support, [fy.ravel(), fx.ravel()], order=1, mode="nearest")
        return np.where(self.contains(x, y), out.reshape(x.shape), np.nan)

    def gradient(self, x, y) -> tuple:
        """(∂f/∂x, ∂f/∂y), vectorised; NaN outside the fitted rectangle."""
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        inside = self.contains(x, y)
        gx = self._spline.ev(y.ravel(), x.ravel(), dy=1).reshape(x.shape)
        gy = self._spline.ev(y.ravel(), x.ravel(), dx=1).reshape(x.shape)
        return np.where(inside, gx, np.nan), np.where(inside, gy, np.nan)

    def normal(self, x, y) -> np.ndarray:
        """Unit normal ``(..., 3)`` pointing up (out of the tissue), vectorised."""
        gx, gy = self.gradient(x, y)
        n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def grid(self, spacing_mm: float = 0.1):
        """The surface sampled on a regular grid: (X, Y, Z) arrays [mm]."""
        s = as_positive_float(spacing_mm, "spacing_mm")
        xs = np.arange(self.x[0], self.x[-1] + 1e-9, s)
        ys = np.arange(self.y[0], self.y[-1] + 1e-9, s)
        Z = self._spline(ys, xs)
        X, Y = np.meshgrid(xs, ys)
        return X, Y, Z


def _tps_second_differences(ny: int, nx: int):
    """Unscaled second-difference operators D_xx, D_xy, D_yy on an (ny, nx) grid (row-major)."""
    def d2(n):
        return sp.diags([np.ones(n - 2), -2 * np.ones(n - 2), np.ones(n - 2)], [0, 1, 2], shape=(n - 2, n))

    def d1(n):
        return sp.diags([-np.ones(n - 1), np.ones(n - 1)], [0, 1], shape=(n - 1, n))

    Dxx = sp.kron(sp.identity(ny), d2(nx))
    Dyy = sp.kron(d2(ny), sp.identity(nx))
    Dxy = sp.kron(d1(ny), d1(nx))
    return Dxx.tocsr(), Dxy.tocsr(), Dyy.tocsr()


_TRENDS = ("quadratic", None)
_SUPPORT_CAP_MM = 10.0  # the support is not measured farther than this


def _quadric_basis(x, y) -> np.ndarray:
    return np.column_stack([np.ones_like(x), x, y, x * x, x * y, y * y])


def fit_surface(points, *, smoothing: float = 1.0, spacing_mm: float = 0.25, margin_mm: float = 1.0,
                extent=None, trend: str | None = "quadratic", support_points=None,
                support_count: int = 10) -> Surface:
    """Fit the thin-plate-spline surface z = f(x, y) of eq. 4.15 to a point cloud.

    Parameters
    ----------
    points : (N, 3) array_like
        Surface points P_s [mm], N >= 3.
    smoothing : float
        λ >= 0 of eq. 4.15; the thesis used 1. λ = 0 interpolates (up to the grid), and large λ
        tends to the least-squares plane. (The thesis' text has the two ends the other way
        round.)
    spacing_mm : float
        Grid spacing of the solution [mm].
    margin_mm : float
        The grid covers the points' bounding box plus this margin.
    extent : (x_min, x_max, y_min, y_max), optional
        Grid rectangle [mm] instead of the points' bounding box.
    trend : {"quadratic", None}
        "quadratic" (default): the spline fits the points less their least-squares quadric, so
        that holes and edges follow the dome's curvature rather than a plane (module notes).
        None: the thesis' spline alone (eq. 4.15 exactly).
    support_points : (M, 3) or (M, 2) array_like, optional
        The points :meth:`Surface.support_mm` measures the distance to; by default those fitted.
        Give a subset when ``points`` also holds filler that should not count as measured.
    support_count : int
        The support at a place is the distance within which this many of them lie (10: in the
        dense cloud about 0.3 mm; an island of a few points in a hole does not count).

    Returns
    -------
    Surface

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> xy = rng.uniform(-5, 5, (400, 2))
    >>> s = fit_surface(np.column_stack([xy, 0.1 * xy[:, 0] - 2.0]))
    >>> round(float(s.height(1.0, 3.0)), 6), (s.normal(0.0, 0.0).round(3) + 0.0).tolist()
    (-1.9, [-0.1, 0.0, 0.995])
    """
    pts = as_points(points, "points", dim=3, min_points=3)
    lam = as_finite_float(smoothing, "smoothing")
    if lam < 0:
        raise ValueError(f"smoothing must be >= 0, got {lam}")
    h = as_positive_float(spacing_mm, "spacing_mm")
    margin = as_finite_float(margin_mm, "margin_mm")
    if trend not in _TRENDS:
        raise ValueError(f"trend must be one of {_TRENDS}, got {trend!r}")
    if extent is None:
        x0, x1 = pts[:, 0].min() - margin, pts[:, 0].max() + margin
        y0, y1 = pts[:, 1].min() - margin, pts[:, 1].max() + margin
    else:
        try:
            x0, x1, y0, y1 = (float(v) for v in extent)
        except (TypeError, ValueError):
            raise ValueError(f"extent must be (x_min, x_max, y_min, y_max), got {extent!r}") from None
        if not (x1 > x0 and y1 > y0):
            raise ValueError(f"extent must have x_max > x_min and y_max > y_min, got {extent!r}")
    nx = max(int(np.ceil((x1 - x0) / h)) + 1, 4)
    ny = max(int(np.ceil((y1 - y0) / h)) + 1, 4)
    if nx * ny > 4_000_000:
        raise ValueError(f"the grid would have {nx} x {ny} nodes; raise spacing_mm (got {h} mm)")
    xs = x0 + h * np.arange(nx)
    ys = y0 + h * np.arange(ny)

    inside = (pts[:, 0] >= xs[0]) & (pts[:, 0] <= xs[-1]) & (pts[:, 1] >= ys[0]) & (pts[:, 1] <= ys[-1])
    p = pts[inside]
    if len(p) < 3:
        raise ValueError(f"points must have at least 3 points inside extent, got {len(p)}")
    coef = None
    if trend == "quadratic" and len(p) >= 12:
        # centred and scaled, so that the normal equations stay well conditioned at any offset
        c, sc = p[:, :2].mean(axis=0), max(float(np.ptp(p[:, :2])), 1e-9)
        B = _quadric_basis((p[:, 0] - c[0]) / sc, (p[:, 1] - c[1]) / sc)
        if np.linalg.matrix_rank(B) == B.shape[1]:  # points on a line or a conic fit no quadric
            coef = np.linalg.lstsq(B, p[:, 2], rcond=None)[0]
    drift = (lambda x, y: _quadric_basis((x - c[0]) / sc, (y - c[1]) / sc) @ coef) if coef is not None else None
    zp = p[:, 2] - drift(p[:, 0], p[:, 1]) if drift is not None else p[:, 2]
    # bilinear weights of each point on its cell's four nodes
    fx = (p[:, 0] - xs[0]) / h
    fy = (p[:, 1] - ys[0]) / h
    ix = np.clip(np.floor(fx).astype(int), 0, nx - 2)
    iy = np.clip(np.floor(fy).astype(int), 0, ny - 2)
    tx, ty = fx - ix, fy - iy
    rows = np.repeat(np.arange(len(p)), 4)
    cols = np.column_stack([iy * nx + ix, iy * nx + ix + 1, (iy + 1) * nx + ix, (iy + 1) * nx + ix + 1]).ravel()
    vals = np.column_stack([(1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty]).ravel()
    A = sp.csr_matrix((vals, (rows, cols)), shape=(len(p), nx * ny))
    Dxx, Dxy, Dyy = _tps_second_differences(ny, nx)
    # ∬ (f_xx² + 2 f_xy² + f_yy²) ≈ Σ h² (D f / h²)²  =  (1 / h²) Σ (D f)²
    bend = (Dxx.T @ Dxx + 2.0 * (Dxy.T @ Dxy) + Dyy.T @ Dyy) * (1.0 / h**2)
    M = (A.T @ A + max(lam, 1e-9) * bend).tocsc()
    # a tiny pull to the mean keeps nodes far from every point (and from any bending) defined
    M = M + sp.identity(nx * ny, format="csc") * 1e-10
    rhs = A.T @ zp + 1e-10 * float(zp.mean())
    # symmetric positive definite: a symmetric ordering, and no pivoting needed
    z = splu(M, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
             options={"SymmetricMode": True}).solve(rhs).reshape(ny, nx)
    fitted = (A @ z.ravel())
    rms = float(np.sqrt(np.mean((fitted - zp) ** 2)))
    X, Y = np.meshgrid(xs, ys)
    if drift is not None:  # the bicubic spline through the nodes reproduces a quadric exactly
        z = z + drift(X.ravel(), Y.ravel()).reshape(ny, nx)
    # the distance from each node within which ``support_count`` points lie: a few points alone in a
    # hole of the cloud (a fusion artifact, on trial 80 nine points 1.6 mm below the wall) do not
    # make the model there certain
    src = p[:, :2]
    if support_points is not None:
        src = np.asarray(support_points, float)
        if src.ndim != 2 or src.shape[1] not in (2, 3) or not np.all(np.isfinite(src)):
            raise ValueError(f"support_points must be finite (M, 2) or (M, 3) points, got shape {src.shape}")
        src = src[:, :2]
    k = as_int(support_count, "support_count", min=1)
    support = np.full((ny, nx), _SUPPORT_CAP_MM)
    if len(src):
        from scipy.spatial import cKDTree

        d, _ = cKDTree(src).query(np.column_stack([X.ravel(), Y.ravel()]), k=[min(k, len(src))],
                                  distance_upper_bound=_SUPPORT_CAP_MM)
        support = np.minimum(d[:, 0], _SUPPORT_CAP_MM).reshape(ny, nx)
    return Surface(x=xs, y=ys, z=z, smoothing=lam, rms_residual_mm=rms, n_points=int(len(p)), support=support,
                   trend="quadratic" if drift is not None else None)
