"""A mosaic of the scan's SFE frames on a residue's guidance plane: what the surgeon looks at
when choosing a plan (thesis §2.3.2 step 4), in the plane coordinates the plans are drawn in.

Each mosaic pixel is a point of the guidance plane, lifted onto the reconstructed surface
along the plane's normal, projected into every frame with its refined pose, and coloured
from the frame that sees it nearest its image centre (the SFE's field is sharpest and least
distorted there).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .._validate import as_positive_float
from ..geometry import Plane, project_points

__all__ = ["Mosaic", "plane_mosaic"]


@dataclass(frozen=True, eq=False)
class Mosaic:
    """An image on a plane.

    Attributes
    ----------
    image : (H, W, 3) uint8 ndarray
        Row 0 is the largest v (so ``imshow(image, extent=extent)`` draws it upright).
    extent : tuple
        (u_min, u_max, v_min, v_max) [mm] on ``plane``, as matplotlib's ``extent``.
    plane : Plane
    seen : (H, W) bool ndarray
        Pixels some frame saw.
    """

    image: np.ndarray
    extent: tuple
    plane: Plane
    seen: np.ndarray

    @property
    def px_mm(self) -> float:
        return (self.extent[1] - self.extent[0]) / self.image.shape[1]


def plane_mosaic(frames, plane: Plane, bounds, *, surface=None, px_mm: float = 0.05,
                 field_fraction: float = 0.9) -> Mosaic:
    """Mosaic ``frames`` onto ``plane`` over ``bounds``.

    Parameters
    ----------
    frames : sequence of Frame
        With the poses to trust (``Reconstruction.refined_frames``).
    plane : Plane
    bounds : (u_min, v_min, u_max, v_max)
        On the plane [mm] (shapely's ``bounds`` order).
    surface : Surface, optional
        Plane points are lifted onto it (``height(x, y)``) along the normal; default the plane.
    px_mm : float
        Mosaic pixel size [mm].
    field_fraction : float
        Only the central part of each frame is used: within this share of
        ``min(width, height) / 2`` of its principal point (the SFE's round field).
    """
    if not isinstance(plane, Plane):
        raise TypeError(f"plane must be a toolkit.geometry.Plane, got {type(plane).__name__}")
    frames = list(frames)
    if not frames:
        raise ValueError("frames must hold at least one Frame")
    u0, v0, u1, v1 = (float(b) for b in bounds)
    if not (u1 > u0 and v1 > v0):
        raise ValueError(f"bounds must be (u_min, v_min, u_max, v_max) with max > min, got {bounds!r}")
    px = as_positive_float(px_mm, "px_mm")
    w, h = max(1, int(round((u1 - u0) / px))), max(1, int(round((v1 - v0) / px)))
    if w * h > 4_000_000:
        raise ValueError(f"bounds / px_mm give a {w}x{h} mosaic; use a larger px_mm")
    uu, vv = np.meshgrid(u0 + (np.arange(w) + 0.5) * px, v1 - (np.arange(h) + 0.5) * px)
    pts = plane.world_from_plane(np.column_stack([uu.ravel(), vv.ravel()]))
    if surface is not None:  # onto the surface along the normal (two fixed-point steps)
        n = plane.normal
        for _ in range(2):
            z = surface.height(pts[:, 0], pts[:, 1])
            ok = np.isfinite(z)
            if abs(n[2]) > 1e-6:
                pts[ok] += np.outer((z[ok] - pts[ok, 2]) / n[2], n)
    best = np.full(len(pts), np.inf)
    out = np.zeros((len(pts), 3), np.uint8)
    for f in frames:
        K = f.intrinsics
        uv = project_points(pts, f.world_from_camera, K)
        ih, iw = f.image.shape[:2]
        r = np.hypot(uv[:, 0] - K.cx, uv[:, 1] - K.cy) / (field_fraction * min(iw, ih) / 2)
        take = np.isfinite(r) & (r < 1.0) & (r < best)
        if not take.any():
            continue
        img = f.image if f.image.ndim == 3 else np.repeat(f.image[..., None], 3, axis=2)
        m = uv[take].astype(np.float32)
        sample = cv2.remap(img, m[:, 0].reshape(-1, 1), m[:, 1].reshape(-1, 1), cv2.INTER_LINEAR)
        out[take] = sample.reshape(-1, 3)
        best[take] = r[take]
    return Mosaic(out.reshape(h, w, 3), (u0, u1, v0, v1), plane, np.isfinite(best).reshape(h, w))
