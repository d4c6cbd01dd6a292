"""Rigid transforms as 4x4 homogeneous matrices: building, inverting, applying, aiming
(``look_at``), and fitting to corresponding points (Kabsch, with or without scale)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .._validate import as_array, as_finite_float, as_points, as_transform, as_unit_vector3, as_vector3

__all__ = ["apply_transform", "fit_rigid", "fit_similarity", "invert_transform", "look_at", "rigid_transform",
           "rotation_about"]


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
    a = as_unit_vector3(axis, "axis")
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
    z = as_unit_vector3(as_array(target, "target").reshape(-1) - e, "target - eye")
    if up is None:
        up_vec = np.array([0.0, 1.0, 0.0]) if abs(z[2]) > np.sqrt(0.5) else np.array([0.0, 0.0, 1.0])
    else:
        up_vec = as_unit_vector3(up, "up")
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
