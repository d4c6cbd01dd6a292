"""The ``Residue`` type: one tumor residue on the cavity wall, the planner's input.

Ground truth (the phantom) and perception (localization on the reconstructed surface) both
produce it, so everything downstream treats simulated and real residues alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ._validate import as_points
from .geometry import Plane, circularity, fit_plane, orient_ccw, polygon_area, polygon_perimeter, signed_area

__all__ = ["Residue"]


@dataclass(frozen=True, eq=False)
class Residue:
    """A tumor residue on the cavity surface.

    Attributes
    ----------
    id : int
        Label of the residue, unique within its phantom or localization.
    contour : (N, 3) ndarray
        Ordered outline points on the surface [mm] (P_c of thesis section 3.2.1),
        counter-clockwise seen from above.
    interior : (M, 3) ndarray
        Surface points inside the outline [mm] (the residue's share of P_s).
    normal : (3,) ndarray or None
        Mean outward surface normal of the residue when known; otherwise estimated from the
        points by a plane fit.
    label : str
        Free text: the shape's name for phantom residues.

    Notes
    -----
    Shape measures are taken on the guidance plane (thesis section 3.2.2), the plane through
    the residue perpendicular to its mean surface normal, where the projection preserves the
    residue's shape best.
    """

    id: int
    contour: np.ndarray
    interior: np.ndarray
    normal: np.ndarray | None = None
    label: str = ""

    def __post_init__(self):
        contour = as_points(self.contour, "contour", dim=3, min_points=3)
        interior = as_points(self.interior, "interior", dim=3, min_points=0) if len(self.interior) else np.empty((0, 3))
        # orient counter-clockwise seen from above (world +z)
        if signed_area(contour[:, :2]) < 0:
            contour = contour[::-1]
        contour = contour.copy()
        contour.setflags(write=False)
        interior = interior.copy()
        interior.setflags(write=False)
        object.__setattr__(self, "contour", contour)
        object.__setattr__(self, "interior", interior)
        if self.normal is not None:
            n = np.asarray(self.normal, dtype=np.float64).reshape(3)
            n = n / np.linalg.norm(n)
            n.setflags(write=False)
            object.__setattr__(self, "normal", n)

    @property
    def polygon(self) -> np.ndarray:
        """The outline in the world XY plane ``(N, 2)``, counter-clockwise [mm]."""
        return orient_ccw(self.contour[:, :2])

    @cached_property
    def guidance_plane(self) -> Plane:
        """Plane through the residue's centre, perpendicular to its mean normal (thesis 3.2.2)."""
        pts = np.vstack([self.contour, self.interior]) if len(self.interior) else self.contour
        centre = pts.mean(axis=0)
        if self.normal is not None:
            return Plane.from_point_normal(centre, self.normal)
        return fit_plane(pts)

    @cached_property
    def outline_2d(self) -> np.ndarray:
        """The contour projected onto the guidance plane ``(N, 2)``, counter-clockwise [mm]."""
        return orient_ccw(self.guidance_plane.plane_from_world(self.contour))

    @property
    def area_mm2(self) -> float:
        """Area on the guidance plane [mm^2], by Green's theorem (eq. 3.3)."""
        return polygon_area(self.outline_2d)

    @property
    def perimeter_mm(self) -> float:
        """Perimeter on the guidance plane [mm]."""
        return polygon_perimeter(self.outline_2d)

    @property
    def equivalent_diameter_mm(self) -> float:
        """Diameter of the circle of equal area [mm]."""
        return float(2.0 * np.sqrt(self.area_mm2 / np.pi))

    @property
    def circularity(self) -> float:
        """``4 pi A / P^2`` on the guidance plane (eq. 3.2)."""
        return circularity(self.outline_2d)

    @property
    def centroid(self) -> np.ndarray:
        """Mean of the contour and interior points [mm]."""
        pts = np.vstack([self.contour, self.interior]) if len(self.interior) else self.contour
        return pts.mean(axis=0)

    def scaled(self, factor: float, *, height=None) -> "Residue":
        """This residue grown (or shrunk) by ``factor`` about its centroid, in the rim plane.

        A map error of a known size: the thesis' 3D model of a Ø6.35 mm tumor came out Ø7.21 mm
        (§5.3.2), ``factor`` 1.14. ``height(x, y) -> z`` puts the points back on the wall (for
        example ``phantom.height``); without it they keep their scaled heights.

        >>> import numpy as np
        >>> sq = Residue(1, np.array([[0, 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0]], float), np.empty((0, 3)))
        >>> round(sq.scaled(1.5).area_mm2, 2)
        9.0
        """
        f = float(factor)
        if not np.isfinite(f) or f <= 0:
            raise ValueError(f"factor must be a positive number, got {factor!r}")
        c = self.centroid

        def grow(p):
            if not len(p):
                return p
            q = c + f * (p - c)
            if height is not None:
                q[:, 2] = np.asarray(height(q[:, 0], q[:, 1]), float)
            return q

        return Residue(self.id, grow(self.contour), grow(self.interior), self.normal, self.label)
