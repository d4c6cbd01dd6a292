"""Geometry core: polygons, planes, rigid transforms and the pinhole camera, one module each
(:mod:`.polygon`, :mod:`.plane`, :mod:`.transform`, :mod:`.camera`), every name re-exported here.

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

from .camera import Intrinsics, Rays, distort_normalized, pixel_rays, project_points, undistort_normalized
from .plane import Plane, fit_plane
from .polygon import (circularity, is_ccw, orient_ccw, polygon_area, polygon_centroid, polygon_perimeter, signed_area,
                      split_edges)
from .transform import (apply_transform, fit_rigid, fit_similarity, invert_transform, look_at, rigid_transform,
                        rotation_about)

__all__ = [
    # polygons
    "signed_area",
    "polygon_area",
    "polygon_perimeter",
    "circularity",
    "polygon_centroid",
    "is_ccw",
    "orient_ccw",
    "split_edges",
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
