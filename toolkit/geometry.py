"""Geometry core: polygons, planes, rigid transforms and the pinhole camera.

Everything is in millimetres and radians. Points are ``(N, 2)`` or ``(N, 3)`` float arrays;
polygons are counter-clockwise ``(N, 2)`` arrays without a repeated last vertex (functions
accept either orientation and a repeated closing vertex, and normalise). Camera frames follow
OpenCV: x right, y down, z along the optical axis; a pose ``world_from_camera`` maps camera
coordinates into the world.

References
----------
Thesis section 3.2.2 (circularity, eq. 3.2; area by Green's theorem, eq. 3.3), appendix A
(derivation of eq. 3.3), section 4.3 (pinhole model and ray function, eq. 4.16).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ._validate import as_array, as_finite_float, as_points, as_positive_float, as_transform, as_vector3

__all__ = [
    # polygons
    "signed_area",
    "polygon_area",
    "polygon_perimeter",
    "circularity",
    "polygon_centroid",
    "is_ccw",
    "orient_ccw",
    # planes
    "Plane",
    "fit_plane",
    # rigid transforms
    "rigid_transform",
    "invert_transform",
    "apply_transform",
    "rotation_about",
    "look_at",
    "fit_similarity",
    "fit_rigid",
    # pinhole camera
    "Intrinsics",
    "Rays",
    "distort_normalized",
    "undistort_normalized",
    "project_points",
    "pixel_rays",
]


# --------------------------------------------------------------------------------------------
# Polygons
# --------------------------------------------------------------------------------------------


def _as_polygon(points, name: str = "points") -> np.ndarray:
    """Validated ``(N, 2)`` polygon with the repeated closing vertex (if any) dropped."""
    poly = as_points(points, name, dim=2, min_points=3)
    if poly.shape[0] > 3 and np.array_equal(poly[0], poly[-1]):
        poly = poly[:-1]
    return poly


def _green_area(poly: np.ndarray) -> float:
    """Signed area by Green's theorem, thesis eq. 3.3 / A.6: sum (x_k+1 + x_k)(y_k+1 - y_k) / 2."""
    x, y = poly[:, 0], poly[:, 1]
    # Subtracting the first vertex keeps the sum exact for polygons far from the origin.
    x = x - x[0]
    y = y - y[0]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    return float(np.sum((xn + x) * (yn - y)) / 2.0)


def signed_area(points) -> float:
    """Signed area of a polygon [mm^2]: positive when counter-clockwise.

    Parameters
    ----------
    points : (N, 2) array_like
        Polygon vertices [mm], N >= 3, without or with a repeated closing vertex.

    Returns
    -------
    float
        Area by Green's theorem (thesis eq. 3.3), positive for counter-clockwise order.

    Examples
    --------
    >>> signed_area([[0, 0], [1, 0], [1, 1], [0, 1]])
    1.0
    >>> signed_area([[0, 0], [0, 1], [1, 1], [1, 0]])
    -1.0
    """
    return _green_area(_as_polygon(points))


def polygon_area(points) -> float:
    """Area of a polygon [mm^2] by Green's theorem, positive for either orientation.

    Parameters
    ----------
    points : (N, 2) array_like
        Polygon vertices [mm], N >= 3, in either orientation.

    Returns
    -------
    float
        ``abs`` of the signed area of thesis eq. 3.3.

    Notes
    -----
    Green's theorem with L = 0, M = x turns the area integral into the line integral
    ``A = \\oint x dy``; on a straight edge from vertex k to k+1 that integral is
    ``(x_{k+1} + x_k)(y_{k+1} - y_k) / 2`` (thesis appendix A, eqs. A.1-A.6).

    References
    ----------
    Thesis section 3.2.2, eq. 3.3; appendix A.

    Examples
    --------
    >>> polygon_area([[0, 0], [0, 1], [1, 1], [1, 0]])
    1.0
    """
    return abs(signed_area(points))


def polygon_perimeter(points) -> float:
    """Perimeter of a closed polygon [mm], closing edge included.

    Examples
    --------
    >>> polygon_perimeter([[0, 0], [1, 0], [1, 1], [0, 1]])
    4.0
    """
    poly = _as_polygon(points)
    return float(np.sum(np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1)))


def circularity(points) -> float:
    """Circularity ``4 pi A / P^2`` of a polygon (thesis eq. 3.2): 1 for a circle, less otherwise.

    Parameters
    ----------
    points : (N, 2) array_like
        Polygon vertices [mm], N >= 3.

    Returns
    -------
    float
        In [0, 1] for a simple polygon.

    Notes
    -----
    Pixel noise inflates the perimeter, so compute circularity on a smoothed outline.

    Examples
    --------
    >>> round(circularity([[0, 0], [1, 0], [1, 1], [0, 1]]), 6)  # pi / 4
    0.785398
    """
    poly = _as_polygon(points)
    perimeter = float(np.sum(np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1)))
    if perimeter == 0.0:
        raise ValueError("points must span a polygon of non-zero perimeter, got coincident points")
    return 4.0 * np.pi * abs(_green_area(poly)) / perimeter**2


def polygon_centroid(points) -> np.ndarray:
    """Area centroid ``(x, y)`` of a polygon [mm].

    Raises ``ValueError`` for a polygon of zero area.

    Examples
    --------
    >>> polygon_centroid([[0, 0], [2, 0], [2, 2], [0, 2]]).tolist()
    [1.0, 1.0]
    """
    poly = _as_polygon(points)
    origin = poly[0]
    p = poly - origin
    x, y = p[:, 0], p[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    if abs(area) <= 1e-15 * max(1.0, float(np.abs(p).max()) ** 2):
        raise ValueError("points must enclose a non-zero area to have a centroid")
    cx = np.sum((x + xn) * cross) / (6.0 * area)
    cy = np.sum((y + yn) * cross) / (6.0 * area)
    return np.array([cx, cy]) + origin


def split_edges(points, pieces, *, closed: bool = False) -> np.ndarray:
    """Split edge i of a polyline into ``pieces[i]`` equal parts (vectorised).

    Parameters
    ----------
    points : (N, D) ndarray
        Vertices, in order.
    pieces : (N - 1,) or, closed, (N,) int array_like
        Parts per edge, each >= 1; edge i runs from vertex i to vertex i + 1 (closed: the last
        edge back to vertex 0).
    closed : bool
        A closed ring: the result does not repeat vertex 0 at the end.

    Returns
    -------
    (M, D) ndarray
        The original vertices with the new points between them, in order; an open polyline
        keeps its last vertex. Vertex i lands at index ``sum(pieces[:i])``.

    Examples
    --------
    >>> split_edges(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]]), [2, 1]).tolist()
    [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0]]
    """
    pts = np.asarray(points, float)
    n = np.asarray(pieces, int)
    nxt = np.roll(pts, -1, axis=0) if closed else pts[1:]
    start = pts if closed else pts[:-1]
    idx = np.repeat(np.arange(len(n)), n)
    t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    out = start[idx] + t[:, None] * (nxt[idx] - start[idx])
    return out if closed else np.vstack([out, pts[-1:]])


def is_ccw(points) -> bool:
    """True when the polygon is counter-clockwise (positive signed area)."""
    return signed_area(points) > 0


def orient_ccw(points) -> np.ndarray:
    """Return the polygon counter-clockwise, as a new float array without a closing vertex.

    Examples
    --------
    >>> orient_ccw([[0, 0], [0, 1], [1, 1], [1, 0], [0, 0]]).tolist()
    [[1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]]
    """
    poly = _as_polygon(points).copy()
    return poly[::-1].copy() if _green_area(poly) < 0 else poly


# --------------------------------------------------------------------------------------------
# Planes
# --------------------------------------------------------------------------------------------


def _unit(vector, name: str) -> np.ndarray:
    vec = as_vector3(vector, name)
    norm = np.linalg.norm(vec)
    if norm < 1e-12:
        raise ValueError(f"{name} must be non-zero, got {vec.tolist()}")
    return vec / norm


@dataclass(frozen=True, eq=False)
class Plane:
    """An oriented plane with an in-plane orthonormal frame.

    Attributes
    ----------
    origin : (3,) ndarray
        A point on the plane [mm]; the origin of the plane's 2D coordinates.
    normal : (3,) ndarray
        Unit normal.
    u, v : (3,) ndarray
        Unit in-plane axes with ``cross(u, v) == normal``. ``u`` is the world x axis projected
        into the plane (the world y axis when the normal is nearly along x), so a horizontal
        plane's 2D coordinates are world x and y.

    Examples
    --------
    >>> plane = Plane.from_point_normal([0, 0, -7], [0, 0, 1])
    >>> plane.plane_from_world([[1.0, 2.0, -5.0]]).tolist()
    [[1.0, 2.0]]
    >>> plane.world_from_plane([[1.0, 2.0]]).tolist()
    [[1.0, 2.0, -7.0]]
    """

    origin: np.ndarray
    normal: np.ndarray
    u: np.ndarray = field(repr=False)
    v: np.ndarray = field(repr=False)

    @classmethod
    def from_point_normal(cls, origin, normal) -> "Plane":
        """Plane through ``origin`` [mm] perpendicular to ``normal`` (need not be unit)."""
        o = as_vector3(origin, "origin")
        n = _unit(normal, "normal")
        ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = ref - np.dot(ref, n) * n
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        return cls(o.copy(), n, u, v)

    def plane_from_world(self, points) -> np.ndarray:
        """2D plane coordinates ``(N, 2)`` of world points ``(N, 3)``, projected orthogonally."""
        p = as_points(points, "points", dim=3) - self.origin
        return np.column_stack([p @ self.u, p @ self.v])

    def world_from_plane(self, uv, *, offset: float = 0.0) -> np.ndarray:
        """World points ``(N, 3)`` of plane coordinates ``(N, 2)``, ``offset`` mm along the normal."""
        q = as_points(uv, "uv", dim=2)
        off = as_finite_float(offset, "offset")
        return self.origin + np.outer(q[:, 0], self.u) + np.outer(q[:, 1], self.v) + off * self.normal

    def signed_distance(self, points) -> np.ndarray:
        """Signed distance [mm] of world points ``(N, 3)`` from the plane, positive along the normal."""
        return (as_points(points, "points", dim=3) - self.origin) @ self.normal

    def project(self, points) -> np.ndarray:
        """Orthogonal projection of world points ``(N, 3)`` onto the plane."""
        p = as_points(points, "points", dim=3)
        return p - np.outer((p - self.origin) @ self.normal, self.normal)


def fit_plane(points, *, up=(0.0, 0.0, 1.0)) -> Plane:
    """Least-squares plane through 3D points, its normal oriented towards ``up``.

    Parameters
    ----------
    points : (N, 3) array_like
        At least 3 points [mm], not all on one line.
    up : (3,) array_like
        The normal is flipped, if needed, to have a non-negative dot product with ``up``
        (default world +z, out of the cavity towards the tool).

    Returns
    -------
    Plane
        Through the centroid; normal = singular vector of the smallest singular value.

    Examples
    --------
    >>> plane = fit_plane([[0, 0, 1], [1, 0, 1], [0, 1, 1], [1, 1, 1]])
    >>> plane.normal.tolist(), plane.origin.tolist()
    ([0.0, 0.0, 1.0], [0.5, 0.5, 1.0])
    """
    p = as_points(points, "points", dim=3, min_points=3)
    hint = _unit(up, "up")
    centroid = p.mean(axis=0)
    _, s, vt = np.linalg.svd(p - centroid, full_matrices=False)
    if s.shape[0] < 2 or s[1] <= 1e-9 * max(1.0, s[0]):
        raise ValueError("points must not all lie on one line to define a plane")
    normal = vt[-1]
    if np.dot(normal, hint) < 0:
        normal = -normal
    normal = np.where(np.abs(normal) < 1e-15, 0.0, normal)
    return Plane.from_point_normal(centroid, normal)


# --------------------------------------------------------------------------------------------
# Rigid transforms (4x4 homogeneous)
# --------------------------------------------------------------------------------------------


def rigid_transform(rotation=None, translation=None) -> np.ndarray:
    """4x4 transform from a 3x3 rotation (default identity) and a translation [mm].

    Examples
    --------
    >>> rigid_transform(translation=[1, 2, 3])[:3, 3].tolist()
    [1.0, 2.0, 3.0]
    """
    T = np.eye(4)
    if rotation is not None:
        R = as_array(rotation, "rotation")
        if R.shape != (3, 3):
            raise ValueError(f"rotation must have shape (3, 3), got {R.shape}")
        if not np.all(np.isfinite(R)) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ValueError("rotation must be a proper rotation matrix (orthonormal, det +1)")
        T[:3, :3] = R
    if translation is not None:
        t = as_vector3(translation, "translation")
        T[:3, 3] = t
    return T


def invert_transform(transform) -> np.ndarray:
    """Inverse of a rigid 4x4 transform, using ``R^T`` (exact for rigid motions).

    Examples
    --------
    >>> T = rigid_transform(rotation_about([0, 0, 1], np.pi / 2), [1, 0, 0])
    >>> np.allclose(invert_transform(T) @ T, np.eye(4))
    True
    """
    T = as_transform(transform, "transform")
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def apply_transform(transform, points) -> np.ndarray:
    """Apply a 4x4 rigid transform to ``(N, 3)`` points.

    Examples
    --------
    >>> apply_transform(rigid_transform(translation=[0, 0, 5]), [[1, 2, 3]]).tolist()
    [[1.0, 2.0, 8.0]]
    """
    T = as_transform(transform, "transform")
    p = as_points(points, "points", dim=3)
    return p @ T[:3, :3].T + T[:3, 3]


def rotation_about(axis, angle: float) -> np.ndarray:
    """3x3 rotation by ``angle`` [rad] about ``axis`` (right-hand rule).

    Examples
    --------
    >>> np.round(rotation_about([0, 0, 1], np.pi / 2) @ [1, 0, 0], 12).tolist()
    [0.0, 1.0, 0.0]
    """
    a = _unit(axis, "axis")
    theta = as_finite_float(angle, "angle")
    return Rotation.from_rotvec(a * theta).as_matrix()


def look_at(eye, target, *, up=None) -> np.ndarray:
    """Pose ``world_from_camera`` of an OpenCV camera at ``eye`` looking at ``target``.

    Parameters
    ----------
    eye, target : (3,) array_like
        Camera centre and a point on its optical axis [mm].
    up : (3,) array_like, optional
        World direction that should appear upwards in the image (image -y). Defaults to
        world +y when the camera looks within 45 degrees of straight down (or up), so that
        such views all show world x to the right and world y up, like a map; otherwise world +z.

    Examples
    --------
    >>> T = look_at([0, 0, 10], [0, 0, 0])
    >>> (T[:3, :3].round(12) + 0.0).tolist()  # x_cam = +x, y_cam = -y, z_cam = -z
    [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]
    """
    e = as_vector3(eye, "eye")
    z = _unit(as_array(target, "target").reshape(-1) - e, "target - eye")
    if up is None:
        up_vec = np.array([0.0, 1.0, 0.0]) if abs(z[2]) > np.sqrt(0.5) else np.array([0.0, 0.0, 1.0])
    else:
        up_vec = _unit(up, "up")
    y = -(up_vec - np.dot(up_vec, z) * z)
    if np.linalg.norm(y) < 1e-9:
        raise ValueError("up must not be parallel to the viewing direction")
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = e
    return T


def fit_similarity(source, target):
    """Scale, rotation and translation with ``target ~ scale * R @ source + t`` (Umeyama 1991).

    Least squares over corresponding points, e.g. camera layouts, where a scan reconstructed
    from images alone is fixed only up to a similarity.

    Examples
    --------
    >>> a = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> s, R, t = fit_similarity(a, 2.0 * a + [1.0, 2.0, 3.0])
    >>> round(s, 9), np.allclose(R, np.eye(3)), t.round(9).tolist()
    (2.0, True, [1.0, 2.0, 3.0])
    """
    A, B = _corresponding(source, target)
    ma, mb = A.mean(axis=0), B.mean(axis=0)
    A0, B0 = A - ma, B - mb
    R, S, D = _kabsch(A0, B0)
    var = float((A0**2).sum(axis=1).mean())
    if var <= 0:
        raise ValueError("source must not be a single repeated point")
    scale = float(np.trace(np.diag(S) @ D) / var)
    return scale, R, mb - scale * R @ ma


def fit_rigid(source, target) -> tuple[np.ndarray, float]:
    """(4x4 ``target_from_source``, RMS residual [mm]): the least-squares rigid fit (Kabsch).

    Like :func:`fit_similarity` without the scale, e.g. a marker model fitted to tracked markers.

    Examples
    --------
    >>> a = np.array([[0.0, 0, 0], [1, 0, 0], [0, 2, 0]])
    >>> T, rms = fit_rigid(a, a + [1.0, 2.0, 3.0])
    >>> T[:3, 3].round(9).tolist(), round(rms, 9)
    ([1.0, 2.0, 3.0], 0.0)
    """
    A, B = _corresponding(source, target)
    ma, mb = A.mean(axis=0), B.mean(axis=0)
    R, _, _ = _kabsch(A - ma, B - mb)
    t = mb - R @ ma
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    rms = float(np.sqrt(np.mean(np.sum((A @ R.T + t - B) ** 2, axis=1))))
    return T, rms


def _corresponding(source, target) -> tuple[np.ndarray, np.ndarray]:
    A = as_points(source, "source", dim=3, min_points=3)
    B = as_points(target, "target", dim=3, min_points=3)
    if A.shape != B.shape:
        raise ValueError(f"source and target must have the same shape, got {A.shape} and {B.shape}")
    return A, B


def _kabsch(A0: np.ndarray, B0: np.ndarray):
    """(rotation R with B0 ~ A0 R^T, singular values, reflection guard D) of centred point sets."""
    U, S, Vt = np.linalg.svd(B0.T @ A0 / len(A0))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt, S, D


# --------------------------------------------------------------------------------------------
# Pinhole camera (thesis eq. 4.16) with OpenCV's distortion model
# --------------------------------------------------------------------------------------------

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

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        """Distortion coefficients as a float array, as OpenCV takes them."""
        return np.array(self.distortion, dtype=np.float64)

    @classmethod
    def from_matrix(cls, matrix, distortion=(), *, width=None, height=None) -> "Intrinsics":
        """Build from a 3x3 camera matrix K and OpenCV distortion coefficients."""
        K = as_array(matrix, "matrix")
        if K.shape != (3, 3):
            raise ValueError(f"matrix must have shape (3, 3), got {K.shape}")
        return cls(K[0, 0], K[1, 1], K[0, 2], K[1, 2], tuple(np.ravel(distortion)), width, height)

    def without_distortion(self) -> "Intrinsics":
        """The same camera with its distortion removed."""
        return Intrinsics(self.fx, self.fy, self.cx, self.cy, (), self.width, self.height)

    def to_dict(self) -> dict:
        """Plain dict for JSON."""
        return {
            "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
            "distortion": list(self.distortion), "width": self.width, "height": self.height,
        }

    @classmethod
    def from_dict(cls, data: dict) -> "Intrinsics":
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(data["fx"], data["fy"], data["cx"], data["cy"], tuple(data.get("distortion", ())),
                       data.get("width"), data.get("height"))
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
