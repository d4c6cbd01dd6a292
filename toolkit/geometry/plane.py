"""Planes: the guidance plane of thesis section 3.2.2, its frame, and least-squares fits."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validate import as_finite_float, as_points, as_unit_vector3, as_vector3

__all__ = ["Plane", "fit_plane"]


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
        n = as_unit_vector3(normal, "normal")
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
    hint = as_unit_vector3(up, "up")
    centroid = p.mean(axis=0)
    _, s, vt = np.linalg.svd(p - centroid, full_matrices=False)
    if s.shape[0] < 2 or s[1] <= 1e-9 * max(1.0, s[0]):
        raise ValueError("points must not all lie on one line to define a plane")
    normal = vt[-1]
    if np.dot(normal, hint) < 0:
        normal = -normal
    normal = np.where(np.abs(normal) < 1e-15, 0.0, normal)
    return Plane.from_point_normal(centroid, normal)
