"""The pinhole camera (thesis eq. 4.16) with OpenCV's distortion model: intrinsics, projection,
pixel rays, and distortion both ways. Camera frames follow OpenCV: x right, y down, z along the
optical axis; a pose ``world_from_camera`` maps camera coordinates into the world."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validate import as_array, as_finite_float, as_points, as_positive_float, as_transform

__all__ = ["Intrinsics", "Rays", "distort_normalized", "pixel_rays", "project_points", "undistort_normalized"]


_DISTORTION_LENGTHS = (0, 4, 5, 8)


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels, with OpenCV distortion coefficients.

    Attributes
    ----------
    fx, fy : float
        Focal lengths [px].
    cx, cy : float
        Principal point [px] (column, row).
    distortion : tuple of float
        OpenCV order ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``; empty for none.
    width, height : int or None
        Image size [px], when known.
    rms_px : float or None
        The RMS reprojection error of the calibration that measured it [px], when one did
        (not compared by ``==``).

    Examples
    --------
    >>> K = Intrinsics(520.0, 520.0, 300.0, 300.0)
    >>> K.matrix.tolist()
    [[520.0, 0.0, 300.0], [0.0, 520.0, 300.0], [0.0, 0.0, 1.0]]
    """

    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple = ()
    width: int | None = None
    height: int | None = None
    rms_px: float | None = field(default=None, compare=False)

    def __post_init__(self):
        for name in ("fx", "fy"):
            object.__setattr__(self, name, as_positive_float(getattr(self, name), name))
        for name in ("cx", "cy"):
            object.__setattr__(self, name, as_finite_float(getattr(self, name), name))
        dist = as_array(self.distortion, "distortion").reshape(-1)
        if dist.shape[0] not in _DISTORTION_LENGTHS:
            raise ValueError(
                f"distortion must have 0, 4, 5 or 8 coefficients (k1, k2, p1, p2[, k3[, k4, k5, k6]]), "
                f"got {dist.shape[0]}"
            )
        if not np.all(np.isfinite(dist)):
            raise ValueError("distortion must be finite, got NaN or inf")
        if np.all(dist == 0):
            dist = dist[:0]
        object.__setattr__(self, "distortion", tuple(float(d) for d in dist))
        for name in ("width", "height"):
            val = getattr(self, name)
            if val is not None:
                if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val <= 0:
                    raise ValueError(f"{name} must be a positive int or None, got {val!r}")
                object.__setattr__(self, name, int(val))
        if self.rms_px is not None:
            object.__setattr__(self, "rms_px", as_finite_float(self.rms_px, "rms_px"))

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        """Distortion coefficients as a float array, as OpenCV takes them."""
        return np.array(self.distortion, dtype=np.float64)

    @classmethod
    def from_matrix(cls, matrix, distortion=(), *, width=None, height=None, rms_px=None) -> "Intrinsics":
        """Build from a 3x3 camera matrix K and OpenCV distortion coefficients."""
        K = as_array(matrix, "matrix")
        if K.shape != (3, 3):
            raise ValueError(f"matrix must have shape (3, 3), got {K.shape}")
        return cls(K[0, 0], K[1, 1], K[0, 2], K[1, 2], tuple(np.ravel(distortion)), width, height, rms_px)

    def without_distortion(self) -> "Intrinsics":
        """The same camera with its distortion removed."""
        return Intrinsics(self.fx, self.fy, self.cx, self.cy, (), self.width, self.height)

    def to_dict(self) -> dict:
        """Plain dict for JSON."""
        return {
            "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
            "distortion": list(self.distortion), "width": self.width, "height": self.height,
            **({} if self.rms_px is None else {"rms_px": self.rms_px}),
        }

    @classmethod
    def from_dict(cls, data: dict) -> "Intrinsics":
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(data["fx"], data["fy"], data["cx"], data["cy"], tuple(data.get("distortion", ())),
                       data.get("width"), data.get("height"), data.get("rms_px"))
        except KeyError as exc:
            raise ValueError(f"data must hold fx, fy, cx and cy, missing {exc}") from None


@dataclass(frozen=True, eq=False)
class Rays:
    """Pixel rays in the world frame (thesis eq. 4.16).

    Attributes
    ----------
    origins : (N, 3) ndarray
        The optical centre [mm], repeated per ray.
    directions : (N, 3) ndarray
        ``R [(u - cx)/fx, (v - cy)/fy, 1]^T`` after undistortion: *not* unit length. The
        parameter ``t`` of ``origin + t * direction`` is the depth along the optical axis [mm].
        NaN where a pixel could not be undistorted.
    """

    origins: np.ndarray
    directions: np.ndarray

    def point_at(self, depth) -> np.ndarray:
        """Points ``(N, 3)`` at the given depth(s) along the optical axis [mm]."""
        d = np.asarray(depth, dtype=np.float64)
        return self.origins + self.directions * (d[..., None] if d.ndim else d)

    @property
    def unit_directions(self) -> np.ndarray:
        """Directions scaled to unit length."""
        return self.directions / np.linalg.norm(self.directions, axis=1, keepdims=True)


def _pin_distortion(distortion) -> np.ndarray:
    """Distortion coefficients padded to the 8 of the rational model."""
    d = as_array(distortion, "distortion").reshape(-1)
    if d.shape[0] not in _DISTORTION_LENGTHS:
        raise ValueError(f"distortion must have 0, 4, 5 or 8 coefficients, got {d.shape[0]}")
    if not np.all(np.isfinite(d)):
        raise ValueError("distortion must be finite, got NaN or inf")
    out = np.zeros(8)
    out[: d.shape[0]] = d
    return out


def _distort(xy: np.ndarray, k: np.ndarray) -> np.ndarray:
    """OpenCV's radial (rational) plus tangential distortion of normalised coordinates."""
    k1, k2, p1, p2, k3, k4, k5, k6 = k
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.column_stack([xd, yd])


def _distort_jacobian(xy: np.ndarray, k: np.ndarray) -> np.ndarray:
    """(N, 2, 2) Jacobian of :func:`_distort` with respect to (x, y)."""
    k1, k2, p1, p2, k3, k4, k5, k6 = k
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    dnum = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    dden = k4 + r2 * (2 * k5 + 3 * k6 * r2)
    radial = num / den
    dradial = (dnum * den - num * dden) / (den * den)  # d radial / d r2
    J = np.empty((xy.shape[0], 2, 2))
    J[:, 0, 0] = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
    J[:, 0, 1] = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
    J[:, 1, 0] = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
    J[:, 1, 1] = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
    return J


def distort_normalized(xy, distortion) -> np.ndarray:
    """Apply OpenCV's lens distortion to normalised image coordinates ``(x/z, y/z)``.

    Parameters
    ----------
    xy : (N, 2) array_like
        Ideal normalised coordinates.
    distortion : sequence of float
        ``(k1, k2, p1, p2[, k3[, k4, k5, k6]])``, or empty.

    Returns
    -------
    (N, 2) ndarray
        Distorted normalised coordinates.

    Examples
    --------
    >>> distort_normalized([[0.5, 0.0]], (0.1, 0, 0, 0)).tolist()  # 0.5 * (1 + 0.1 * 0.25)
    [[0.5125, 0.0]]
    """
    pts = as_points(xy, "xy", dim=2)
    return _distort(pts, _pin_distortion(distortion))


def undistort_normalized(xy, distortion, *, max_iter: int = 30, tol: float = 1e-12) -> np.ndarray:
    """Invert :func:`distort_normalized` by Newton's method, vectorised over points.

    Points for which the iteration does not converge (far outside the region where the
    distortion model is invertible) come back as NaN: they are reported, never invented.

    Examples
    --------
    >>> undistort_normalized([[0.5125, 0.0]], (0.1, 0, 0, 0)).round(12).tolist()
    [[0.5, 0.0]]
    """
    target = as_points(xy, "xy", dim=2)
    k = _pin_distortion(distortion)
    if not np.any(k):
        return target.copy()
    est = target.copy()
    active = np.arange(target.shape[0])  # Newton steps only on points not yet converged
    for _ in range(max_iter):
        if active.size == 0:
            break
        e, t = est[active], target[active]
        residual = _distort(e, k) - t
        done = np.all(np.abs(residual) <= tol * np.maximum(1.0, np.abs(t)), axis=1)
        e, t, residual, active = e[~done], t[~done], residual[~done], active[~done]
        J = _distort_jacobian(e, k)
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
        safe = np.abs(det) > 1e-12
        det = np.where(safe, det, 1.0)
        step = np.column_stack([(J[:, 1, 1] * residual[:, 0] - J[:, 0, 1] * residual[:, 1]) / det,
                                (-J[:, 1, 0] * residual[:, 0] + J[:, 0, 0] * residual[:, 1]) / det])
        step[~safe] = residual[~safe]  # fall back to a fixed-point step
        est[active] = e - step
    residual = _distort(est, k) - target
    ok = np.all(np.abs(residual) <= 1e-9 * np.maximum(1.0, np.abs(target)), axis=1) & np.all(np.isfinite(est), axis=1)
    # A physical inverse lies on the same sheet as the image centre: positive radial factor and
    # positive Jacobian determinant. Roots beyond a fold of the model are rejected, not returned.
    with np.errstate(invalid="ignore", over="ignore"):
        k1, k2, _, _, k3, k4, k5, k6 = k
        r2 = np.sum(est * est, axis=1)
        radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
        J = _distort_jacobian(np.nan_to_num(est), k)
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
    ok &= (radial > 0) & (det > 0)
    est[~ok] = np.nan
    return est


def _check_intrinsics(intrinsics) -> Intrinsics:
    if not isinstance(intrinsics, Intrinsics):
        raise TypeError(f"intrinsics must be an Intrinsics, got {type(intrinsics).__name__}")
    return intrinsics


def project_points(points, world_from_camera, intrinsics: Intrinsics, *, distort: bool = True) -> np.ndarray:
    """Project world points to pixels ``(u, v)`` (column, row).

    Parameters
    ----------
    points : (N, 3) array_like
        World points [mm].
    world_from_camera : (4, 4) array_like
        Camera pose (OpenCV camera frame).
    intrinsics : Intrinsics
    distort : bool
        Apply the lens distortion (default). With ``False`` the ideal pinhole pixel is returned.

    Returns
    -------
    (N, 2) ndarray
        Pixel coordinates; NaN for points on or behind the camera plane (z <= 0).

    Examples
    --------
    >>> K = Intrinsics(500.0, 500.0, 320.0, 240.0)
    >>> project_points([[1.0, 2.0, 10.0]], np.eye(4), K).tolist()
    [[370.0, 340.0]]
    """
    K = _check_intrinsics(intrinsics)
    T = as_transform(world_from_camera, "world_from_camera")
    p = as_points(points, "points", dim=3)
    cam = (p - T[:3, 3]) @ T[:3, :3]  # camera_from_world applied: R^T (p - t)
    z = cam[:, 2]
    in_front = z > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = cam[:, :2] / np.where(in_front, z, np.nan)[:, None]
    if distort and K.distortion:
        xy = _distort(xy, _pin_distortion(K.distortion))
    return np.column_stack([K.fx * xy[:, 0] + K.cx, K.fy * xy[:, 1] + K.cy])


def pixel_rays(pixels, world_from_camera, intrinsics: Intrinsics, *, undistort: bool = True) -> Rays:
    """Rays through pixels ``(u, v)`` in the world frame (thesis eq. 4.16).

    Parameters
    ----------
    pixels : (N, 2) array_like
        Pixel coordinates (column, row).
    world_from_camera : (4, 4) array_like
    intrinsics : Intrinsics
    undistort : bool
        Remove the lens distortion first (default), so the ray passes through the world point
        whose :func:`project_points` (with ``distort=True``) is the pixel.

    Returns
    -------
    Rays
        ``origins + t * directions`` with ``t`` the depth along the optical axis [mm].

    Examples
    --------
    >>> K = Intrinsics(500.0, 500.0, 320.0, 240.0)
    >>> rays = pixel_rays([[370.0, 340.0]], np.eye(4), K)
    >>> rays.point_at(10.0).tolist()
    [[1.0, 2.0, 10.0]]
    """
    K = _check_intrinsics(intrinsics)
    T = as_transform(world_from_camera, "world_from_camera")
    px = as_points(pixels, "pixels", dim=2)
    xy = np.column_stack([(px[:, 0] - K.cx) / K.fx, (px[:, 1] - K.cy) / K.fy])
    if undistort and K.distortion:
        xy = undistort_normalized(xy, K.distortion)
    cam_dirs = np.column_stack([xy, np.ones(xy.shape[0])])
    directions = cam_dirs @ T[:3, :3].T
    origins = np.broadcast_to(T[:3, 3], directions.shape).copy()
    return Rays(origins, directions)
