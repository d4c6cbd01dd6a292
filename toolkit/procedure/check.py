"""The check action (thesis §1.5, Table 6.1 "result verification via SFE image").

Each treated residue is re-imaged in fluorescence mode from the scan height, with the SFE's
optical axis through the residue and its pose measured by the stereo tracker. The frame is
segmented (:func:`toolkit.imaging.segment_fluorescence`); the tumor that counts is what lies
where the residue was, grown by the tool's radius (an uncleaned rim can only be there). The
residue is clean when less than ``clean_area_mm2`` of it is seen.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy import ndimage

from ..geometry import project_points
from ..tool import as_tool
from ..zones import as_zones

__all__ = ["CheckResult", "check_residue"]


@dataclass(frozen=True)
class CheckResult:
    """What the check saw of one treated residue.

    Attributes
    ----------
    residue_id : int
    clean : bool
        Less than the threshold of tumor seen where the residue was.
    residual_mm2 : float
        Tumor seen there [mm^2], at the residue's distance from the SFE.
    frame : Frame
        The fluorescence frame, with the tracked SFE pose.
    mask : (H, W) bool ndarray
        The tumor counted.
    region : (H, W) bool ndarray
        Where it was looked for (the residue, grown by the tool's radius, less what forbidden
        zones put out of reach).
    excluded_mm2 : float
        Tumor seen out of reach of the forbidden zones, not counted [mm^2].
    aim_miss_mm : float
        How far the tracked optical axis passed from the residue's centroid [mm] (the aim stops
        within 0.3 mm, or after four tries).
    """

    residue_id: int
    clean: bool
    residual_mm2: float
    frame: object
    mask: np.ndarray
    region: np.ndarray
    excluded_mm2: float = 0.0
    aim_miss_mm: float = float("nan")


def _view_position(residue, world_from_tool, tool_from_sfe, height_mm: float, extent_mm: float,
                   fov_tan: float) -> np.ndarray:
    """Tool tip with the SFE's optical axis through the residue's centroid, at ``height_mm`` above
    the rim or farther, so that ``extent_mm`` around the centroid fits in the field (``fov_tan``:
    the tangent of the field's half-angle), for the orientation ``world_from_tool``."""
    R = np.asarray(world_from_tool, float)[:3, :3]
    s = np.asarray(tool_from_sfe, float)
    axis = R @ s[:3, 2]
    offset = R @ s[:3, 3]
    c = residue.centroid
    d = (c[2] - offset[2] - height_mm) / axis[2] if abs(axis[2]) > 1e-6 else 10.0
    d = max(d, extent_mm / fov_tan)
    return c - d * axis - offset


def _aim(robot, tracker, residue, *, height_mm, extent_mm, fov_tan, tol_mm, aim_tol_mm=0.3, max_aims=4):
    """Move until the tracked optical axis passes within ``aim_tol_mm`` of the residue's centroid:
    the tracked SFE pose, and how far the axis passed from the centroid [mm].

    The tool's orientation changes as it moves (about the remote centre of motion), so the
    viewing position worked out at the start misses by millimetres at the scan height: each
    aim starts again from the orientation tracked at the last one.
    """
    from ..control import move_check_correct

    tool_from_sfe = np.asarray(tracker.tool_from_sfe, float)
    world_from_tool = robot.tip_pose()
    c = residue.centroid
    miss = np.full(3, np.nan)
    for _ in range(max_aims):
        target = _view_position(residue, world_from_tool, tool_from_sfe, height_mm, extent_mm, fov_tan)
        res = move_check_correct(robot, tracker, target, tol_mm=tol_mm)
        if res.tracked is None or tracker.last is None:
            raise RuntimeError(f"check of residue {residue.id}: the stereo tracker lost the markers ({res.reason})")
        pose = np.asarray(tracker.last.world_from_sfe, float)
        o, a = pose[:3, 3], pose[:3, 2]
        miss = (c - o) - ((c - o) @ a) * a
        if np.linalg.norm(miss) <= aim_tol_mm:
            break
        world_from_tool = pose @ np.linalg.inv(tool_from_sfe)
    return pose, float(np.linalg.norm(miss))


def check_residue(robot, sfe, tracker, residue, *, height_mm: float = 5.0, clean_area_mm2: float = 0.1,
                  tol_mm: float = 0.5, tool=None, segment=None, forbidden_zones=()) -> CheckResult:
    """Re-image ``residue`` in fluorescence from ``height_mm`` and say whether it is clean.

    Parameters
    ----------
    robot : toolkit.robot.Robot
    sfe : object
        With ``capture(fluorescence=True) -> Frame``.
    tracker : StereoTracker
        Measures the SFE's pose (the frame's pose is the tracked one).
    residue : Residue
        The residue as localized (the map's frame).
    height_mm : float
        Tool-tip height above the rim plane (the scan's).
    clean_area_mm2 : float
        Clean below this much seen tumor.
    tool : Tool, optional
        The tool the residue was treated with (:class:`toolkit.tool.Tool`, default the default
        tool): the check looks its radius around the residue, where the disc reached, and leaves
        out tumor within its ``out_of_reach_mm`` of a forbidden zone.
    segment : callable, optional
        ``image -> mask or Segmentation``; default :func:`toolkit.imaging.segment_fluorescence`.
    forbidden_zones : sequence of ForbiddenZone
        Tumor the surgeon put out of reach (in a zone, or within ``tool.out_of_reach_mm`` of one) is
        not counted: it is left on purpose (``excluded_mm2``).

    Raises
    ------
    RuntimeError
        When the tracker cannot see the markers at the viewing pose (the check never judges
        from a guessed pose).
    """
    tool = as_tool(tool)
    if segment is None:
        from ..imaging import segment_fluorescence as segment
    K = getattr(sfe, "intrinsics", None)
    # the field is the frame's inscribed disc (the SFE's is circular), less a tenth for the aim
    fov_tan = (0.9 * min(K.cx, K.cy, K.width - K.cx, K.height - K.cy) / max(K.fx, K.fy)) if K is not None else 0.5
    c = residue.centroid
    extent = float(np.max(np.linalg.norm(residue.contour - c, axis=1))) + tool.radius_mm
    pose, aim_miss = _aim(robot, tracker, residue, height_mm=float(height_mm), extent_mm=extent, fov_tan=fov_tan,
                tol_mm=tol_mm)
    frame = replace(sfe.capture(fluorescence=True), world_from_camera=pose)
    K = frame.intrinsics
    seg = segment(frame.image)
    seen = ndimage.binary_fill_holes(np.asarray(getattr(seg, "mask", seg)).astype(bool))
    h, w = seen.shape
    distance = float((residue.centroid - pose[:3, 3]) @ pose[:3, 2])
    uv = project_points(residue.contour, pose, K, distort=False)
    region = np.zeros((h, w), np.uint8)
    cv2.fillPoly(region, [np.round(uv).astype(np.int32).reshape(-1, 1, 2)], 1)
    grow = int(round(tool.radius_mm * K.fx / max(distance, 1e-6)))
    if grow > 0:
        region = cv2.dilate(region, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow + 1, 2 * grow + 1)))
    region = region.astype(bool)
    px_mm2 = (distance / K.fx) * (distance / K.fy)
    excluded = 0.0
    zones = as_zones(forbidden_zones)
    if zones:  # out of the tool's reach by design: the zone, grown by the tool's out_of_reach_mm
        out = np.zeros((h, w), np.uint8)
        for z in zones:
            zuv = project_points(z.outline_world(), pose, K, distort=False)
            cv2.fillPoly(out, [np.round(zuv).astype(np.int32).reshape(-1, 1, 2)], 1)
        reach = int(round(tool.out_of_reach_mm * K.fx / max(distance, 1e-6)))
        if reach > 0:
            out = cv2.dilate(out, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * reach + 1, 2 * reach + 1)))
        out = out.astype(bool)
        excluded = float(np.count_nonzero(seen & region & out)) * px_mm2
        region &= ~out
    counted = seen & region
    area = float(np.count_nonzero(counted)) * px_mm2
    return CheckResult(residue.id, area < clean_area_mm2, area, frame, counted, region, excluded, aim_miss)
