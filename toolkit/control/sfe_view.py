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
- **Following the tissue.** The thesis' correction pulls a via-point in when it has come off
  the tumor, never out: where the tissue moved (it drifts between the scan and the ablation,
  and the reconstruction has its own error), the tumor on the side it moved towards goes past
  the outer ring and keeps a sliver there, too thin for the check to see. Each look frame
  therefore also measures the tissue's shift from the plan: the tumor's own edge (away from
  what the tool has burnt and from the field's rim) against the plan's outline
  (:func:`register_outline`), and the rest of the plan moves with it before each via-point's
  own correction. After the first look at a residue, what the burns leave of the edge is short
  and partly the burn's own, so a later fit needs more of it, and may move the tissue only a
  little from the last (``execute.FOLLOW_STEP_MM``).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .._validate import as_finite_float, as_positive_float
from ..executable import executable
from ..geometry import project_points

__all__ = ["look_position", "warp_mask", "plan_insets_mm", "inside_distance_mm", "register_outline", "OutlineFit"]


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
    plan = executable(plan)
    segs = [np.asarray(s, float).reshape(-1, 3) for s in plan.segments]
    n = sum(len(s) for s in segs)
    outline, plane = plan.outline, plan.plane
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


@dataclass(frozen=True)
class OutlineFit:
    """How the plan's outline lies on the tumor a look frame sees (:func:`register_outline`).

    Attributes
    ----------
    shift_px : (2,) ndarray
        The image shift (u, v) that lays the projected outline on the seen edge [px].
    offset_px : float
        How far the seen edge lies outside the shifted outline, along its normal [px] (the
        segmentations of the scan and of the look differ in size, not in place).
    edge_px : int
        Seen edge pixels the fit used.
    coverage : float
        ``edge_px`` over the outline's perimeter (1: the whole edge was seen).
    rms_px : float
        RMS of the edge's distance from the shifted, offset outline (each capped at ``cap_px``) [px].
    """

    shift_px: np.ndarray
    offset_px: float
    edge_px: int
    coverage: float
    rms_px: float


def register_outline(seen, outline_uv, *, max_shift_px: float, field=None, exclude=None, offset_px=None,
                     cap_px: float = 8.0, min_coverage: float = 0.2) -> OutlineFit | None:
    """The image shift that lays a planned outline on the edge of the tumor a frame sees.

    The tissue moves between the scan and the ablation (it drifts, and the reconstruction has
    its own error), and the thesis' per-target correction (§5.3.2) only pulls a via-point in
    when it has come off the tumor: where the tumor moved outwards, past the outline, nothing
    follows it. This finds the translation of the whole outline, so that every via-point can
    follow the tissue, on both sides.

    Only the *tumor's own edge* counts: the boundary pixels of ``seen`` away from the field of
    view's rim, outside ``exclude`` (where the tool has ablated, so the edge there is the
    burn's, not the tumor's) and within reach of the outline (another residue's edge is not). The fit minimises the mean squared signed distance of those pixels
    from the shifted outline, less an ``offset_px`` that absorbs a uniform difference in size
    (fitted when not given: give it when only part of the edge is seen, since a partial edge
    cannot tell a shift from a size), each capped at ``cap_px`` so stray edges (glare, another
    residue's rim) do not pull. A search on a 3 px grid within ``max_shift_px``, refined to 1 px.

    Parameters
    ----------
    seen : (H, W) bool array_like
        The tumor the frame sees (holes filled).
    outline_uv : (N, 2) array_like
        The plan's outline projected into the frame [px].
    max_shift_px : float
        The largest shift searched [px].
    field, exclude : (H, W) bool array_like, optional
        Pixels in the field of view (None: all); pixels whose edge does not count.
    offset_px : float, optional
        The size difference to assume [px] (None: fitted).
    cap_px : float
        The most one edge pixel adds to the cost [px].
    min_coverage : float
        The least share of the outline's perimeter that must be seen as edge.

    Returns
    -------
    OutlineFit or None
        None when too little of the tumor's edge is seen to say.

    Examples
    --------
    >>> seen = np.zeros((80, 80), bool); seen[30:50, 34:54] = True   # the tumor, 4 px right
    >>> square = [[30, 30], [49, 30], [49, 49], [30, 49]]
    >>> fit = register_outline(seen, square, max_shift_px=10)
    >>> fit.shift_px.tolist(), round(fit.rms_px, 2)
    ([4.0, 0.0], 0.0)
    """
    s = np.asarray(seen).astype(bool)
    if s.ndim != 2:
        raise ValueError(f"seen must be an (H, W) mask, got shape {s.shape}")
    uv = np.asarray(outline_uv, float).reshape(-1, 2)
    if len(uv) < 3 or not np.all(np.isfinite(uv)):
        raise ValueError(f"outline_uv must be three or more finite (u, v) points, got {len(uv)}")
    max_shift_px = as_finite_float(max_shift_px, "max_shift_px")
    if max_shift_px < 0:
        raise ValueError(f"max_shift_px must be >= 0, got {max_shift_px!r}")
    cap_px = as_positive_float(cap_px, "cap_px")
    offset_px = None if offset_px is None else as_finite_float(offset_px, "offset_px")
    min_coverage = as_finite_float(min_coverage, "min_coverage")
    if not 0.0 <= min_coverage <= 1.0:
        raise ValueError(f"min_coverage must be in [0, 1], got {min_coverage!r}")
    h, w = s.shape
    poly = np.round(uv).astype(np.int32).reshape(-1, 1, 2)
    inside = np.zeros((h, w), np.uint8)
    cv2.fillPoly(inside, [poly], 1)
    if not inside.any():
        return None
    # signed distance from the outline [px], positive outside
    sdf = (cv2.distanceTransform(1 - inside, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
           - cv2.distanceTransform(inside, cv2.DIST_L2, cv2.DIST_MASK_PRECISE))
    edge = s & ~cv2.erode(s.astype(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT,
                          borderValue=0).astype(bool)
    if field is not None:
        edge &= cv2.erode(np.asarray(field).astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    if exclude is not None:
        edge &= ~np.asarray(exclude).astype(bool)
    edge &= np.abs(sdf) <= max_shift_px + cap_px + abs(offset_px or 0.0)  # farther, it is not this outline's edge
    ey, ex = np.nonzero(edge)
    perimeter = float(cv2.arcLength(uv.astype(np.float32).reshape(-1, 1, 2), True))
    coverage = min(1.0, len(ey) / max(perimeter, 1.0))
    if len(ey) < 12 or coverage < min_coverage:
        return None
    cap2 = float(cap_px) ** 2

    def costs(shifts):
        # the outline shifted by t: an edge pixel e lies sdf(e - t) from it
        yy = ey[None, :] - shifts[:, 1:2]
        xx = ex[None, :] - shifts[:, 0:1]
        ok = (yy >= 0) & (yy < h) & (xx >= 0) & (xx < w)
        d = np.where(ok, sdf[np.clip(yy, 0, h - 1), np.clip(xx, 0, w - 1)], cap_px + abs(offset_px or 0.0))
        off = np.median(d, axis=1, keepdims=True) if offset_px is None else np.full((len(shifts), 1), offset_px)
        return np.mean(np.minimum((d - off) ** 2, cap2), axis=1), off[:, 0]

    reach = int(np.ceil(max_shift_px))
    grid = np.arange(-reach, reach + 1, 3)
    shifts = np.array(np.meshgrid(grid, grid)).reshape(2, -1).T
    shifts = shifts[np.hypot(shifts[:, 0], shifts[:, 1]) <= max_shift_px + 1e-9]
    c, _ = costs(shifts)
    best = shifts[int(np.argmin(c))]
    fine = best + np.array(np.meshgrid(np.arange(-2, 3), np.arange(-2, 3))).reshape(2, -1).T
    fine = fine[np.hypot(fine[:, 0], fine[:, 1]) <= max_shift_px + 1e-9]
    c, off = costs(fine)
    k = int(np.argmin(c))
    return OutlineFit(fine[k].astype(float), float(off[k]), int(len(ey)), coverage, float(np.sqrt(c[k])))
