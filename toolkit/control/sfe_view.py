"""What the SFE correction needs around :func:`correct_target` during an execution.

The thesis corrected each via-point with the frame of the moment, and noted that the tool
blocked the SFE's view of the spot under it (Fig. 5.10). On our adapter the SFE's lens sits
1 mm behind the tip and 2.2 mm beside it, with a 60° field: at working height (0.5 mm above
the wall) the spot under the tool is about 2 mm outside the frame, so the frame of the moment
never shows it. Three things make the correction work anyway, and stay true to §5.3.2:

- **A look frame.** Before each tool-down segment the tool rises until the SFE's optical
  axis points at the plan's centre from a distance at which the whole plan, plus a margin,
  fills at most half of the field's width (:func:`look_position`; the fluorescence
  segmentation's background fit copes with a tumor of up to about a third of the field, and
  one that fills a view edge to edge is lost in about one frame in three). The frame is taken there, with the
  SFE pose the tracker measures (never the robot's belief), and corrects every via-point of the
  segment.
- **Memory of what was treated.** Tumor already removed no longer fluoresces, so a later frame
  would pull the next segment's via-points away from the treated area, towards what is left
  (measured: one 1.8 mm jump, and 40 % more healthy tissue removed on the dot). Each look
  frame's tumor mask is therefore the union of what it sees and of what the earlier look
  frames saw, carried over by the homography the guidance plane induces between the two views
  (:func:`warp_mask`).
- **The plan's inset.** Plans keep their outer via-points a clearance inside the outline (the
  planner's offsets), so a map that is too large would only move them off the tumor once the
  error exceeds that clearance. Each via-point is therefore checked against the tumor the SFE
  sees, shrunk by that via-point's own planned distance inside the outline
  (:func:`plan_insets_mm`, :func:`inside_distance_mm`): it keeps from the seen edge the
  clearance the planner gave it from the outline.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..geometry import project_points

__all__ = ["look_position", "warp_mask", "plan_insets_mm", "inside_distance_mm"]


def look_position(points, world_from_tool, tool_from_sfe, intrinsics, *, margin_mm: float = 2.0,
                  fill: float = 0.5, min_distance_mm: float = 4.0, max_distance_mm: float = 20.0):
    """Tool-tip position from which the SFE's optical axis points at the centre of ``points``.

    The SFE stands back along its axis far enough that every point, plus ``margin_mm``, lies
    within ``fill`` of the field's half-width. The tool keeps the orientation of
    ``world_from_tool`` (the robot's present one; it changes a little with the move).

    Returns
    -------
    tip : (3,) ndarray
        Where to send the tool tip [mm].
    distance : float
        From the SFE to the centre along its axis [mm].
    """
    pts = np.asarray(points, float).reshape(-1, 3)
    c = pts.mean(axis=0)
    R = np.asarray(world_from_tool, float)[:3, :3]
    s = np.asarray(tool_from_sfe, float)
    axis = R @ s[:3, 2]
    radial = pts - c - np.outer((pts - c) @ axis, axis)
    r = float(np.max(np.linalg.norm(radial, axis=1))) + margin_mm
    tan_half = min(intrinsics.width / 2.0 / intrinsics.fx, intrinsics.height / 2.0 / intrinsics.fy)
    d = float(np.clip(r / (fill * tan_half), min_distance_mm, max_distance_mm))
    return c - d * axis - R @ s[:3, 3], d


def _plane_points(pixels, world_from_camera, K, plane) -> np.ndarray:
    T = np.asarray(world_from_camera, float)
    dirs = np.column_stack([(pixels[:, 0] - K.cx) / K.fx, (pixels[:, 1] - K.cy) / K.fy, np.ones(len(pixels))])
    dirs = dirs @ T[:3, :3].T
    o = T[:3, 3]
    t = ((plane.origin - o) @ plane.normal) / (dirs @ plane.normal)
    return o + t[:, None] * dirs


def warp_mask(mask, from_pose, to_pose, intrinsics, plane) -> np.ndarray:
    """``mask`` seen from ``from_pose``, as it looks from ``to_pose`` (same intrinsics).

    The mask is taken to lie on ``plane`` (the guidance plane): the two views are related by
    the homography the plane induces, found from the four image corners.
    """
    m = np.asarray(mask).astype(np.uint8)
    h, w = m.shape
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float)
    world = _plane_points(corners, to_pose, intrinsics, plane)
    back = project_points(world, from_pose, intrinsics, distort=False)
    H = cv2.getPerspectiveTransform(corners.astype(np.float32), back.astype(np.float32))  # to-pixel -> from-pixel
    out = cv2.warpPerspective(m, H, (w, h), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP, borderValue=0)
    return out.astype(bool)


def plan_insets_mm(plan) -> np.ndarray:
    """Each via-point's planned distance inside the plan's outline [mm], in execution order.

    Via-points on or outside the outline get 0. A plan without ``outline`` and ``plane`` gives
    zeros, so nothing is held back from the edge.
    """
    segs = [np.asarray(s, float).reshape(-1, 3) for s in plan.segments]
    n = sum(len(s) for s in segs)
    outline = getattr(plan, "outline", None)
    plane = getattr(plan, "plane", None)
    if outline is None or plane is None or n == 0:
        return np.zeros(n)
    pts = plane.plane_from_world(np.vstack(segs))
    poly = np.asarray(outline, np.float32).reshape(-1, 1, 2)
    d = np.array([cv2.pointPolygonTest(poly, (float(x), float(y)), True) for x, y in pts])  # > 0 inside
    return np.maximum(d, 0.0)


def inside_distance_mm(mask, distance_mm: float, intrinsics) -> np.ndarray:
    """How far each pixel of ``mask`` lies inside it [mm], on a wall ``distance_mm`` from the camera
    (0 outside the mask)."""
    m = np.asarray(mask).astype(np.uint8)
    px = cv2.distanceTransform(np.pad(m, 1), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    return px * (distance_mm / intrinsics.fx)
