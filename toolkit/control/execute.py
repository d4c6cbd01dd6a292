"""Executing an approved plan with vision feedback (thesis §5.3.3, Fig. 5.11).

For every via-point of every tool-down segment: if an SFE is given, its fluorescence frame
may first move the via-point onto the visible tumor (:func:`correct_target`; the frame is a
look frame taken before the segment, with memory of the tumor already treated and the plan's
inset kept, see :mod:`toolkit.control.sfe_view` for why); then the tool goes there under
move-check-correct (:func:`move_check_correct`). The robot's error that the
last check measured is subtracted from the next command in advance (it is smooth along the
path), so the tool never dips into the wall before it is checked: open loop, the first move
can be a millimetre deep. Between segments the tool
retracts along the guidance plane's normal. Every via-point is logged: planned, corrected,
commanded, believed, tracked and (when a ``truth`` callable is given, in the simulator) the
true tip. The run can be stopped from another thread (``stop()``), and ends within one
control cycle.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy import ndimage

from .._validate import as_finite_float, as_int, as_positive_float, options_with, set_checked
from ..executable import executable
from ..geometry import project_points
from ..imaging.field import field_of_view
from ..robot.interface import MotionRefused
from ..zones import as_zones, zone_clearance
from .motion import move_check_correct
from .reasons import ExecutionReason
from .sfe_correction import correct_target
from .sfe_view import inside_distance_mm, look_position, plan_insets_mm, register_outline, warp_mask

__all__ = ["Execution", "ExecuteOptions", "ViaPoint", "PlanExecution", "execute_open_loop", "execute_plan"]


FOLLOW_STEP_MM = 0.3  # the most the tissue is taken to move between two looks at one residue
#: the least share of a residue's unburnt outline a look must see as tumor, near it, to say where
#: the tissue went: an edge fitted to a fragment lies anywhere along the fragment's arc (trial 770:
#: a spot 3 % seen, under a vessel and glare, "moved" 0.98 mm; the fits kept on ten trials saw 79-104 %)
FOLLOW_MIN_SEEN = 0.25


@dataclass(frozen=True)
class ViaPoint:
    """The log of one via-point."""

    segment: int
    index: int
    planned: tuple
    target: tuple  # after the SFE correction (the planned point when none)
    believed: tuple
    tracked: tuple | None
    true: tuple | None
    corrections: int
    reached: bool
    time: float


@dataclass(frozen=True)
class Execution:
    """How a plan was executed.

    Attributes
    ----------
    via_points : tuple of ViaPoint
    path_rms_mm : float
        RMS distance of the tracked tip from the via-points it was sent to (the plan's, lifted,
        after any SFE correction) [mm]: how well the robot followed the path.
    true_path_rms_mm : float
        The same for the true tip (NaN without ``truth``).
    plan_deviation_mm : float
        RMS distance of the true tip (tracked without ``truth``) from the plan as planned: what
        the SFE correction changed, on top of the following error.
    time_s : float
        Robot time taken [s] (wall time for robots without a clock).
    reason : ExecutionReason
        ``DONE``, ``STOPPED``, ``MARKERS_LOST``, or ``REFUSED`` when the robot refused a motion
        (:class:`toolkit.robot.MotionRefused`: its safety gate, an E-stop, stale tracking); equal
        to their text ("done", "stopped", "markers lost", "refused").
    corrected : int
        Via-points the SFE moved.
    rejected : int
        SFE corrections not made because they would have moved a via-point farther than
        ``max_correction_mm``.
    tissue_shift_mm : (3,) tuple
        The tissue's shift from the plan's map in use at the end [mm] (``follow_tissue``): the
        last believed look's, or the ``tissue_shift_mm`` the run started from when none was
        believed. The next plan made from the same map starts from it.
    followed, unfollowed : int
        Look frames whose measured shift of the tissue the plan followed (``follow_tissue``),
        and look frames whose fit was not believed (it fitted badly, needed more than
        ``max_correction_mm``, or moved the tissue more than ``FOLLOW_STEP_MM`` since the last).
    looks : tuple of dict
        The SFE look frames (one per segment with ``correct_with_sfe``): ``frame`` (with the
        tracked SFE pose), ``seen`` (its tumor mask), ``mask`` (seen and remembered tumor),
        ``inside_mm`` (how far each pixel lies inside ``mask``), ``distance_mm`` (from the SFE
        to the plan's centre), and with ``follow_tissue`` ``shift_mm`` (the tissue's shift from
        the plan, in use after this look [mm]).
    detail : str
        What the reason alone does not say: the robot's refusal (the gate's words), or where the
        markers were lost ("" when done).
    """

    via_points: tuple
    path_rms_mm: float
    true_path_rms_mm: float
    time_s: float
    reason: ExecutionReason
    corrected: int = 0
    looks: tuple = ()
    plan_deviation_mm: float = float("nan")
    rejected: int = 0
    followed: int = 0
    unfollowed: int = 0
    detail: str = ""
    tissue_shift_mm: tuple = (0.0, 0.0, 0.0)

    @property
    def completed(self) -> bool:
        return self.reason == ExecutionReason.DONE

    @property
    def why(self) -> str:
        """The reason with its detail, for people: "refused: E-stop pressed", "done"."""
        return f"{self.reason}: {self.detail}" if self.detail else str(self.reason)


@dataclass(frozen=True)
class ExecuteOptions:
    """How :func:`execute_plan` executes a plan: the tuning knobs, validated when made (a wrong
    type is a ``TypeError``, a value out of range a ``ValueError``, each naming the field), as
    the reconstruction's options are. ``execute_plan``'s keywords of the same names override
    the fields of the ``options`` it is given.

    Attributes
    ----------
    correct_with_sfe : bool
        Correct each via-point with the fluorescence frame (§5.3.2), when an SFE is given.
    tol_mm : float
        Spherical threshold of move-check-correct [mm].
    speed_mm_s : float
        Speed limit of the tool-down moves [mm/s].
    lift_mm : float
        How far above the wall the tool works, along the guidance plane's normal [mm] (plus the
        plan's ``clearance_mm`` where it has one).
    retract_mm : float
        How far the tool rises above a segment's ends before and after it [mm].
    frames_per_check : int
        Tracker frames averaged per check of move-check-correct.
    max_corrections : int
        Corrections at most per move.
    sfe_margin_mm : float
        How much of each via-point's planned clearance inside the tumor the SFE correction may
        give up [mm].
    offset_gain : float
        The share of each check's measured robot error that updates the feed-forward, in
        (0, 1]; below 1 it low-passes the checks' noise, and lags the error.
    max_correction_mm : float
        An SFE correction that would move a via-point farther is not made [mm] (1.5, the tool's
        radius: the tracking error and the tissue's drift are smaller, and the wall's height far
        from the plan is not known).
    aim_mm : float or None
        A tip found inside the sphere but farther than this is corrected once more
        (``move_check_correct(aim_mm=)``); None keeps the thesis' sphere alone.
    follow_tissue : bool
        Each look frame measures how far the tissue has moved since the plan, from the tumor's
        own edge against the plan's outline (:func:`~toolkit.control.sfe_view.register_outline`),
        and every later via-point follows it before its own correction; the thesis' correction
        only pulls a via-point in, so where the tumor moved outwards nothing followed it.
    zone_margin_mm : float or None
        An SFE correction may not bring the tool nearer a zone than the tool radius plus this,
        unless the plan itself is nearer [mm]. None: the plan's tool's (``Tool.zone_margin_mm``).
    spot_tol_mm : float or None
        The threshold at a spot, a one-point segment, when below ``tol_mm`` [mm]: a spot is a
        single disc, so its error is not averaged with neighbouring discs. None: the plan's
        tool's (``Tool.spot_tol_mm``).

    Examples
    --------
    >>> ExecuteOptions(tol_mm=0.3).tol_mm
    0.3
    >>> ExecuteOptions.of(None, lift_mm=0.0).lift_mm
    0.0
    >>> ExecuteOptions(offset_gain=2.0)
    Traceback (most recent call last):
    ...
    ValueError: offset_gain must be in (0, 1], got 2.0
    """

    correct_with_sfe: bool = True
    tol_mm: float = 0.5
    speed_mm_s: float = 2.0
    lift_mm: float = 0.5
    retract_mm: float = 3.0
    frames_per_check: int = 6
    max_corrections: int = 10
    sfe_margin_mm: float = 0.0
    offset_gain: float = 1.0
    max_correction_mm: float = 1.5
    aim_mm: float | None = 0.25
    follow_tissue: bool = True
    zone_margin_mm: float | None = None
    spot_tol_mm: float | None = None

    def __post_init__(self):
        set_checked(self, "correct_with_sfe", bool(self.correct_with_sfe))
        set_checked(self, "follow_tissue", bool(self.follow_tissue))
        for name in ("tol_mm", "speed_mm_s", "retract_mm", "max_correction_mm"):
            set_checked(self, name, as_positive_float(getattr(self, name), name))
        for name in ("lift_mm", "sfe_margin_mm", "offset_gain"):
            set_checked(self, name, as_finite_float(getattr(self, name), name))
        if not 0.0 < self.offset_gain <= 1.0:
            raise ValueError(f"offset_gain must be in (0, 1], got {self.offset_gain!r}")
        set_checked(self, "frames_per_check", as_int(self.frames_per_check, "frames_per_check", min=1))
        set_checked(self, "max_corrections", as_int(self.max_corrections, "max_corrections", min=0))
        for name in ("aim_mm", "spot_tol_mm"):
            if getattr(self, name) is not None:
                set_checked(self, name, as_positive_float(getattr(self, name), name))
        if self.zone_margin_mm is not None:
            set_checked(self, "zone_margin_mm", as_finite_float(self.zone_margin_mm, "zone_margin_mm"))

    @classmethod
    def of(cls, options=None, **overrides) -> "ExecuteOptions":
        """``options`` (default the defaults) with ``overrides`` of its fields; an unknown
        keyword is a ``TypeError`` that names it and the fields there are."""
        return options_with(cls, options, overrides, "execute_plan")


def _seen_share(seen, outline_uv, where, reach_px: float) -> float:
    """The tumor ``seen`` within ``reach_px`` of the outline ``outline_uv`` [px], as a share of the
    outline's area, both counted only ``where`` (the field of view, less the burns).

    >>> seen = np.zeros((40, 40), bool); seen[10:20, 10:15] = True   # half the square's area, 2 px off
    >>> round(_seen_share(seen, [[12, 10], [21, 10], [21, 19], [12, 19]], np.ones((40, 40), bool), 3.0), 2)
    0.5
    """
    s = np.asarray(seen).astype(bool)
    inside = np.zeros(s.shape, np.uint8)
    cv2.fillPoly(inside, [np.round(np.asarray(outline_uv, float)).astype(np.int32).reshape(-1, 1, 2)], 1)
    near = cv2.distanceTransform(1 - inside, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) <= max(float(reach_px), 0.0)
    where = np.asarray(where).astype(bool)
    expected = np.count_nonzero(inside.astype(bool) & where)
    return float(np.count_nonzero(s & near & where) / expected) if expected else 0.0


class PlanExecution:
    """A plan being executed; ``run()`` does it, ``stop()`` (any thread) ends it within a cycle.

    Parameters are those of :func:`execute_plan`.
    """

    def __init__(self, robot, tracker, plan, *, sfe=None, options: "ExecuteOptions | None" = None,
                 segment_fluorescence=None, truth=None, on_via_point=None, forbidden_zones=(), tool=None,
                 tissue_shift_mm=None, **overrides):
        o = ExecuteOptions.of(options, **overrides)
        self.options = o
        plan = executable(plan, tool)  # what it lacks filled in, in one place
        segs = plan.segments
        self.tool = plan.tool
        self.zones = tuple(plan.forbidden_zones) + as_zones(forbidden_zones)
        self.robot, self.tracker, self.plan = robot, tracker, plan
        self.sfe = sfe
        self.correct_with_sfe = o.correct_with_sfe and sfe is not None
        self.tol_mm = o.tol_mm
        self.spot_tol_mm = min(self.tol_mm, self.tool.spot_tol_mm if o.spot_tol_mm is None else o.spot_tol_mm)
        self.aim_mm = o.aim_mm
        self.speed_mm_s = o.speed_mm_s
        self.lift_mm = o.lift_mm
        self.retract_mm = o.retract_mm
        self.frames_per_check = o.frames_per_check
        self.max_corrections = o.max_corrections
        self.truth = truth
        self.on_via_point = on_via_point
        if segment_fluorescence is None:
            from ..imaging.segmentation import segment_fluorescence as segment_fluorescence
        self.segment = segment_fluorescence
        self.normal = _lift_direction(plan)
        self.plan_plane = plan.plane
        self._surface_points = np.vstack([np.asarray(g, float).reshape(-1, 3) for g in segs])
        self.sfe_margin_mm = o.sfe_margin_mm
        self.offset_gain = o.offset_gain
        self.insets_mm = np.maximum(plan_insets_mm(plan) - self.sfe_margin_mm, 0.0)
        self._plane_uvw = None
        self._wall = [np.asarray(g, float).reshape(-1, 3) for g in segs]  # the via-points on the wall, as corrected
        self._first = np.cumsum([0] + [len(g) for g in self._wall])
        self.tool_radius = self.tool.radius_mm
        if self.zones:
            _refuse_zone_entry(segs, self.zones, self.tool_radius)
        self.zone_guarded = 0
        self.zone_margin_mm = self.tool.zone_margin_mm if o.zone_margin_mm is None else o.zone_margin_mm
        self.max_correction_mm = o.max_correction_mm
        self.rejected = 0  # SFE corrections larger than max_correction_mm, not made
        self._intrinsics = None
        self._memory = None
        self._looks = []
        # following the tissue: its shift from the plan as the last look measured it [mm], the
        # size difference of the two segmentations [mm], and the wall points ablated so far
        self.follow_tissue = o.follow_tissue and self.correct_with_sfe
        self._outline = self._outline_wall = None
        if self.follow_tissue and plan.outline is not None and self.plan_plane is not None:
            self._outline = np.asarray(plan.outline, float).reshape(-1, 2)
        self._shift = np.zeros(3)
        if tissue_shift_mm is not None and self.follow_tissue:  # where another plan of this map left the tissue
            start = np.asarray(tissue_shift_mm, float).reshape(-1)
            if start.shape != (3,) or not np.all(np.isfinite(start)):
                raise ValueError(f"tissue_shift_mm must be a finite (3,) shift [mm], got {tissue_shift_mm!r}")
            if np.linalg.norm(start) > self.max_correction_mm:
                raise ValueError(f"tissue_shift_mm must be within max_correction_mm ({self.max_correction_mm} mm), "
                                 f"got {np.linalg.norm(start):.3f} mm")
            self._shift = start.copy()
        self._size_mm = None
        self._ablated = []
        self.followed = 0  # looks whose fit moved the plan with the tissue
        self.unfollowed = 0  # looks whose fit was not believed
        self._stop = threading.Event()

    def stop(self) -> None:
        """Ask the run to end; the robot stops at once."""
        self._stop.set()
        try:
            self.robot.stop()
        except Exception:  # a robot that cannot stop now still sees the flag at the next cycle
            pass

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    def _clock(self) -> float:
        return float(self.robot.time)  # the robot's clock (Robot.time)

    def _look(self, offset):
        """Rise to the look position, take a fluorescence frame there with the tracked SFE pose,
        and return the look (frame, seen-and-remembered mask, eroded mask), or None if lost."""
        if self._intrinsics is None:
            self._intrinsics = self.sfe.capture(fluorescence=True).intrinsics
        K = self._intrinsics
        res = None
        for _ in range(2):  # the second pass corrects for the orientation change of the first move
            tip, d = look_position(self._surface_points, self.robot.tip_pose(), self.tracker.tool_from_sfe, K)
            res = move_check_correct(self.robot, self.tracker, tip, tol_mm=self.tol_mm,
                                     max_corrections=self.max_corrections, frames_per_check=self.frames_per_check,
                                     feedforward=offset, should_stop=lambda: self.stopped, aim_mm=self.aim_mm)
            if res.tracked is None:
                return None, res
        pose = self.tracker.last.world_from_sfe
        frame = replace(self.sfe.capture(fluorescence=True), world_from_camera=pose)
        seen = self._this_residue(self._mask(frame.image), frame)
        mask = seen.copy()
        if self._memory is not None and self.plan_plane is not None:
            old_mask, old_pose = self._memory
            mask |= warp_mask(old_mask, old_pose, pose, K, self.plan_plane)
        self._memory = (mask, pose)
        depth = float((self._surface_points.mean(axis=0) - pose[:3, 3]) @ pose[:3, 2])
        look = {"frame": frame, "seen": seen, "mask": mask, "inside_mm": inside_distance_mm(mask, depth, K),
                "distance_mm": depth}
        if self._outline is not None:
            look["shift_mm"] = self._follow(look)
        self._looks.append(look)
        return look, res

    def _outline_on_wall(self) -> np.ndarray:
        """The plan's outline on the wall its via-points sample, as planned [mm] (N, 3).

        The outline lies beyond the outer via-points, so the wall is extrapolated there: a
        quadratic in the plane's coordinates fitted to every via-point (a cavity wall curves;
        the nearest via-points' height alone misplaces a sloped outline by a tenth of a
        millimetre in the look frame, measured on the dot), or the nearest via-points' height
        when there are too few to fit one."""
        plane = self.plan_plane
        uv = plane.plane_from_world(self._surface_points)
        w = (self._surface_points - plane.origin) @ plane.normal

        def basis(q):
            return np.column_stack([np.ones(len(q)), q, q ** 2, q[:, 0] * q[:, 1]])

        A = basis(uv)
        if len(uv) >= 6 and np.linalg.matrix_rank(A) == 6:
            heights = basis(self._outline) @ np.linalg.lstsq(A, w, rcond=None)[0]
        else:
            flat = plane.world_from_plane(self._outline)
            heights = np.array([self._wall_height(p, planned=True) for p in flat])
        return plane.world_from_plane(self._outline) + heights[:, None] * plane.normal

    def _follow(self, look) -> np.ndarray:
        """Measure where the tissue has moved since the plan, from the tumor edge ``look`` sees
        (:func:`register_outline`), and keep it as the shift every later via-point follows.

        The tumor's edge is the seen mask's boundary away from where the tool has ablated (there
        the edge is the burn's). The size difference of the two segmentations is fitted while
        most of the edge is seen (the first look of a residue) and kept after, when only part of
        it is. A fit that needs more than ``max_correction_mm``, or fits badly, leaves the last
        shift as it was (counted in ``unfollowed``). The shift is measured at the outline's centre
        and taken in the rim plane, lifted where the guidance plane would lift it (below).
        Returns the shift in use [mm] (3,)."""
        frame = look["frame"]
        K, pose, depth = frame.intrinsics, frame.world_from_camera, look["distance_mm"]
        px_per_mm = K.fx / depth
        if self._outline_wall is None:  # the plan's, fixed for the run
            self._outline_wall = self._outline_on_wall()
        wall = self._outline_wall
        uv = project_points(wall, pose, K, distort=False)
        # the burn reaches the tool's radius around where the tool truly was: the tracking error wider
        done = self._discs(np.asarray(self._ablated).reshape(-1, 3), look, grow_mm=0.5)
        field = field_of_view(frame.image)
        if _seen_share(look["seen"], uv, field & ~done, self.max_correction_mm * px_per_mm) < FOLLOW_MIN_SEEN:
            self.unfollowed += 1  # a fragment of the residue: too little to say where it went
            return self._shift.copy()
        known = self._size_mm is not None
        common = dict(max_shift_px=self.max_correction_mm * px_per_mm, field=field,
                      exclude=done, cap_px=max(3.0, 0.3 * px_per_mm))
        # once a fit is made, a later one needs more of the edge: what the burns leave of it is
        # short and often the burn's own
        common["min_coverage"] = 0.4 if self.followed else 0.2
        fit = register_outline(look["seen"], uv, offset_px=self._size_mm * px_per_mm if known else None, **common)
        if fit is None:
            return self._shift.copy()
        if not known and fit.coverage < 0.6:  # too little edge to tell a size from a shift
            fit = register_outline(look["seen"], uv, offset_px=0.0, **common)
            if fit is None:
                return self._shift.copy()
        if fit.rms_px > 0.2 * px_per_mm:  # the edge is not the outline's shape: something else is seen
            self.unfollowed += 1
            return self._shift.copy()
        if not known and fit.coverage >= 0.6:
            self._size_mm = fit.offset_px / px_per_mm
        # the outline's centre, shifted in the image: the ray to it, met with the guidance plane
        # and with the rim plane through the centre (below)
        c = wall.mean(axis=0)
        u, v = project_points(c[None], pose, K, distort=False)[0] + fit.shift_px
        ray = pose[:3, :3] @ np.array([(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0])
        n = self.plan_plane.normal
        if abs(ray @ n) < 1e-6:
            return self._shift.copy()
        # The frame shows the shift across the view, not along it. Two ways of moving fit it: the
        # tissue sliding along the wall (the guidance plane) or in the rim plane, where the head
        # is clamped. Across, both agree within a few hundredths of a millimetre; their heights
        # differ by the shift times the wall's slope (0.5 mm on trial 129's sloped dot, the
        # plane's way down, which ran the tool into a wall its model already had 0.55 mm low).
        # The via-points take the rim plane's shift and the higher of the two heights: following
        # never costs clearance (the tool clears up to 1 mm above the wall, and works 0.5 mm above it).
        o = pose[:3, 3]
        along = o + ((c - o) @ n) / (ray @ n) * ray - c
        along -= (along @ n) * n
        if abs(ray[2]) < 1e-6:
            return self._shift.copy()
        across = o + (c[2] - o[2]) / ray[2] * ray - c
        shift = np.array([across[0], across[1], max(along[2], 0.0)])
        # the tissue moves slowly: past the first look of a residue, a fit that would move it
        # more than FOLLOW_STEP_MM since the last is an edge the burn left, not the tumor's
        step = np.linalg.norm(shift - self._shift) if self.followed else 0.0
        if np.linalg.norm(shift) > self.max_correction_mm or step > FOLLOW_STEP_MM:
            self.unfollowed += 1
            return self._shift.copy()
        self._shift = shift
        self.followed += 1
        return self._shift.copy()

    def _discs(self, points, look, grow_mm: float = 0.0) -> np.ndarray:
        """The tool's discs at ``points`` (on the wall), ``grow_mm`` wider, drawn in the look frame."""
        frame = look["frame"]
        h, w = look["mask"].shape
        out = np.zeros((h, w), np.uint8)
        if not len(points):
            return out.astype(bool)
        uv = project_points(points, frame.world_from_camera, frame.intrinsics, distort=False)
        r = int(round((self.tool_radius + grow_mm) * frame.intrinsics.fx / look["distance_mm"]))
        for u, v in uv:
            if -r <= u < w + r and -r <= v < h + r:
                cv2.circle(out, (int(round(u)), int(round(v))), r, 1, -1)
        return out.astype(bool)

    def _correct_segment(self, s: int, look) -> np.ndarray:
        """Segment ``s``'s via-points on the wall, corrected with ``look`` (see the module notes).

        Each via-point must keep its planned clearance (less ``sfe_margin_mm``) inside the tumor
        the SFE sees and remembers. A moved via-point is put back if that would leave seen tumor
        that the plan as it stands covered and the corrected plan no longer does: the correction
        never uncovers tumor the SFE sees.
        """
        planned = np.asarray(self.plan.segments[s], float).reshape(-1, 3) + self._shift  # following the tissue
        insets = self.insets_mm[self._first[s]:self._first[s + 1]]
        moved = planned.copy()
        for i, p in enumerate(planned):
            keep = look["mask"] & (look["inside_mm"] >= insets[i] - 1e-9)
            q = correct_target(p, look["frame"], keep)
            if np.linalg.norm(q - p) > self.max_correction_mm:
                # more than the tracking error and the tissue's drift can account for: the SFE
                # saw something else (the inset kept only a far corner of the tumor, another
                # residue, glare), and the wall's height there is not known from the plan
                self.rejected += 1
                continue
            if np.linalg.norm(q - p) > 1e-9:
                moved[i] = self._onto_wall(q, look["frame"].world_from_camera[:3, 3])
        changed = np.flatnonzero(np.linalg.norm(moved - planned, axis=1) > 1e-9)
        if len(changed):
            others = np.vstack([self._wall[j] if j < s else self._wall[j] + self._shift
                                for j in range(len(self._wall)) if j != s] or [np.zeros((0, 3))])
            before = look["seen"] & (self._discs(others, look) | self._discs(planned, look))
            rest = look["seen"] & self._discs(others, look)
            for _ in range(len(changed)):
                lost = before & ~(rest | self._discs(moved, look))
                if not lost.any():
                    break
                # put back the moved via-point whose planned disc held the most of what was lost
                counts = [np.count_nonzero(lost & self._discs(planned[i:i + 1], look)) if np.any(moved[i] != planned[i])
                          else -1 for i in changed]
                if max(counts) <= 0:
                    break
                i = changed[int(np.argmax(counts))]
                moved[i] = planned[i]
        self._wall[s] = moved
        return moved

    def _wall_height(self, point: np.ndarray, planned: bool = False) -> float:
        """Height of the wall above the guidance plane under ``point``, from the plan's own via-points
        (inverse-distance weights of the four nearest, in the plane), moved with the tissue
        (``planned``: where the plan had it)."""
        lift = 0.0
        if not planned:  # the wall moved with the tissue
            point, lift = point - self._shift, float(self._shift @ self.plan_plane.normal)
        if self._plane_uvw is None:
            uv = self.plan_plane.plane_from_world(self._surface_points)
            w = (self._surface_points - self.plan_plane.origin) @ self.plan_plane.normal
            self._plane_uvw = (uv, w)
        uv, w = self._plane_uvw
        q = self.plan_plane.plane_from_world(point[None])[0]
        d = np.linalg.norm(uv - q, axis=1)
        k = np.argsort(d)[:4]
        wt = 1.0 / np.maximum(d[k], 1e-6)
        return float(np.sum(wt * w[k]) / wt.sum()) + lift

    def _onto_wall(self, point: np.ndarray, eye: np.ndarray) -> np.ndarray:
        """``point`` slid along the SFE's line of sight (from ``eye``) onto the wall the plan's
        via-points sample. :func:`correct_target` moves a target sideways at the SFE's depth,
        which on a sloped wall changes its height; the tool must stay ``lift_mm`` above the wall
        to ablate, and along the line of sight the point still shows where the SFE saw it."""
        if self.plan_plane is None:
            return point
        n = self.plan_plane.normal
        ray = point - eye
        ray = ray / np.linalg.norm(ray)
        p = point.copy()
        for _ in range(4):
            gap = (p - self.plan_plane.origin) @ n - self._wall_height(p)
            if abs(gap) < 1e-4 or abs(ray @ n) < 1e-3:
                break
            p = p - gap / (ray @ n) * ray
        return p

    def _this_residue(self, mask: np.ndarray, frame) -> np.ndarray:
        """Only the tumor this plan treats: the connected regions that the plan's via-points fall on
        (or, if none does, the region nearest to the plan's centre). Another residue in view would
        pull the centroid of §5.3.2 towards itself."""
        labels, n = ndimage.label(mask)
        if n <= 1:
            return mask
        h, w = mask.shape
        uv = np.round(project_points(self._surface_points, frame.world_from_camera, frame.intrinsics,
                                     distort=False)).astype(int)
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        hit = np.unique(labels[uv[ok, 1], uv[ok, 0]])
        hit = hit[hit > 0]
        if not len(hit):
            c = project_points(self._surface_points.mean(axis=0)[None], frame.world_from_camera, frame.intrinsics,
                               distort=False)[0]
            d = ndimage.distance_transform_edt(labels == 0, return_indices=True)[1]
            r, q = int(np.clip(round(c[1]), 0, h - 1)), int(np.clip(round(c[0]), 0, w - 1))
            hit = np.array([labels[d[0][r, q], d[1][r, q]]])
        return np.isin(labels, hit)

    def _mask(self, image) -> np.ndarray:
        """The tumor the SFE sees, holes filled (glare and dark speckle inside a tumor are tumor,
        and a hole would make a via-point next to it look close to the edge)."""
        seg = self.segment(image)
        return ndimage.binary_fill_holes(np.asarray(getattr(seg, "mask", seg)).astype(bool))

    def run(self) -> Execution:
        t0 = self._clock()
        log, counts = [], [0]
        try:
            reason, detail = self._run(log, counts)
        except MotionRefused as exc:  # the robot refused a motion (its safety gate): stop, report why
            reason, detail = ExecutionReason.REFUSED, str(exc)
        return replace(_summary(log, self.truth is not None, self._clock() - t0, reason, counts[0],
                                tuple(self._looks), self.rejected), followed=self.followed, unfollowed=self.unfollowed,
                       detail=detail, tissue_shift_mm=tuple(float(v) for v in self._shift))

    def _run(self, log: list, counts: list) -> tuple:
        """Every segment in turn: ``(reason, detail)``, why it ended and where."""
        reason, detail = ExecutionReason.DONE, ""
        offset = None
        for s, seg in enumerate(self.plan.segments):
            seg = np.asarray(seg, float).reshape(-1, 3)
            lifts = _lifts(self.plan, s, len(seg), self.lift_mm)[:, None]
            path = seg + lifts * self.normal
            if self.stopped:
                reason = ExecutionReason.STOPPED
                break
            look = None
            if self.correct_with_sfe:
                look, res = self._look(offset)
                if look is None:
                    reason = ExecutionReason.of_move(res.reason) if res.reason.ends_execution \
                        else ExecutionReason.MARKERS_LOST
                    detail = f"at the look frame of segment {s}"
                    break
                offset = res.offset if res.offset is not None else offset
                targets = self._correct_segment(s, look) + lifts * self.normal
            # above the segment's start, checked there: what the tracker sees of the robot's error on
            # the way down is subtracted in advance from every move after it (feed-forward)
            start, end = (targets[0], targets[-1]) if look is not None else (path[0], path[-1])
            above = move_check_correct(self.robot, self.tracker, start + self.retract_mm * self.normal,
                                       tol_mm=self.tol_mm, max_corrections=self.max_corrections,
                                       frames_per_check=self.frames_per_check, feedforward=offset,
                                       should_stop=lambda: self.stopped, aim_mm=self.aim_mm)
            if above.reason.ends_execution:
                reason, detail = ExecutionReason.of_move(above.reason), f"above the start of segment {s}"
                break
            offset = above.offset
            for i, planned in enumerate(path):
                if self.stopped:
                    reason = ExecutionReason.STOPPED
                    break
                target = planned
                if look is not None:  # the via-point kept on the tumor the SFE saw
                    target = targets[i]
                    if self.zones and np.linalg.norm(target - planned) > 1e-9:
                        # a correction never takes the disc nearer a forbidden zone than the plan's margin
                        near = zone_clearance(np.vstack([target, planned]), self.zones)
                        if near[0] < min(near[1], self.tool_radius + self.zone_margin_mm):
                            target = planned
                            self.zone_guarded += 1
                    if np.linalg.norm(target - planned) > 1e-9:
                        counts[0] += 1
                res = move_check_correct(self.robot, self.tracker, target,
                                         tol_mm=self.spot_tol_mm if len(path) == 1 else self.tol_mm,
                                         max_corrections=self.max_corrections, frames_per_check=self.frames_per_check,
                                         feedforward=offset, speed_mm_s=self.speed_mm_s,
                                         should_stop=lambda: self.stopped, aim_mm=self.aim_mm)
                if res.offset is not None:  # low-pass along the path: the error is smooth, the checks are noisy
                    offset = res.offset if offset is None else offset + self.offset_gain * (res.offset - offset)
                true = tuple(np.asarray(self.truth(), float)) if self.truth is not None else None
                vp = ViaPoint(s, i, tuple(planned), tuple(target), tuple(self.robot.tip_position()),
                              None if res.tracked is None else tuple(res.tracked), true, res.corrections,
                              res.reached, self._clock())
                log.append(vp)
                if self.on_via_point is not None:
                    self.on_via_point(vp)
                if res.reason.ends_execution:
                    reason, detail = ExecutionReason.of_move(res.reason), f"at via-point {i} of segment {s}"
                    break
            if look is not None:
                self._ablated.extend(self._wall[s])
            if reason != ExecutionReason.DONE:
                break
            retract = end + self.retract_mm * self.normal
            self.robot.move_to(retract + (offset if offset is not None else 0.0))  # retract
        return reason, (detail if reason == ExecutionReason.MARKERS_LOST else "")


def _lifts(plan, s: int, n: int, lift: float) -> np.ndarray:
    """How high above the wall segment ``s``'s ``n`` via-points are followed [mm]: ``lift`` plus
    the plan's clearance where its wall model is uncertain (``Plan.clearance_mm``)."""
    clear = plan.clearance_mm
    extra = np.asarray(clear[s], float).reshape(-1) if s < len(clear) else np.zeros(0)
    if len(extra) != n:
        if len(extra):
            raise ValueError(f"plan.clearance_mm[{s}] must have one value per via-point ({n}), got {len(extra)}")
        extra = np.zeros(n)
    return lift + extra


def _lift_direction(plan) -> np.ndarray:
    """The guidance plane's normal, turned away from the wall into the cavity (world z without a plane)."""
    if plan.plane is None:
        return np.array([0.0, 0.0, 1.0])
    normal = np.asarray(plan.plane.normal, float)
    return -normal if normal[2] < 0 else normal


def _refuse_zone_entry(segments, zones, tool_radius: float) -> None:
    """Raise if a via-point is inside a forbidden zone or within the tool radius of one."""
    from ..zones import first_too_close

    found = first_too_close(segments, zones, tool_radius)
    if found is not None:
        k, i, point, d, z = found
        name = f" {z.label!r}" if z.label else ""
        raise ValueError(f"execute_plan refuses the plan: via-point {i} of segment {k} at "
                         f"{np.round(point, 2).tolist()} mm is {d:.2f} mm from forbidden zone{name}, "
                         f"within the tool radius {tool_radius:.2f} mm (plan again with the zone)")


def _summary(log, with_truth: bool, time_s: float, reason: ExecutionReason, corrected: int = 0, looks=(),
             rejected: int = 0) -> Execution:
    """The :class:`Execution` of a via-point log: the RMS figures computed one way for every executor."""
    def rms(a, b):
        d = np.sum((a - b) ** 2, axis=1)
        return float(np.sqrt(np.mean(d[np.isfinite(d)]))) if np.isfinite(d).any() else float("nan")

    planned = np.array([v.planned for v in log]).reshape(-1, 3)
    target = np.array([v.target for v in log]).reshape(-1, 3)
    tracked = np.array([v.tracked if v.tracked is not None else (np.nan,) * 3 for v in log]).reshape(-1, 3)
    true = np.array([v.true for v in log]).reshape(-1, 3) if with_truth else np.full_like(target, np.nan)
    deviation = rms(true if with_truth else tracked, planned)
    return Execution(tuple(log), rms(tracked, target), rms(true, target), time_s, reason, corrected, tuple(looks),
                     deviation, rejected)


def execute_open_loop(robot, plan, *, lift_mm: float = 0.5, retract_mm: float = 3.0, speed_mm_s: float = 2.0,
                      truth=None) -> Execution:
    """Execute ``plan`` as the robot believes it, with no feedback: the baseline of §6.2.2.

    The same path as :func:`execute_plan` (``lift_mm`` above the wall along the guidance plane's
    normal, plus the plan's ``clearance_mm`` where it has one, above each segment first, back ``retract_mm`` after it), with the tool-down moves at
    ``speed_mm_s``, so the tissue is sampled along the path. On a perfect robot this is the
    plan as planned. ``truth()`` (simulator only) logs the true tip.
    """
    plan = executable(plan)
    segs = plan.segments
    lift = as_finite_float(lift_mm, "lift_mm")
    retract = as_positive_float(retract_mm, "retract_mm")
    speed = as_positive_float(speed_mm_s, "speed_mm_s")
    normal = _lift_direction(plan)
    clock = lambda: float(robot.time)  # noqa: E731 - the robot's clock (Robot.time)
    t0, log = clock(), []
    for s, seg in enumerate(segs):
        seg = np.asarray(seg, float).reshape(-1, 3)
        path = seg + _lifts(plan, s, len(seg), lift)[:, None] * normal
        robot.move_to(path[0] + retract * normal)
        for i, p in enumerate(path):
            robot.follow_path(p[None], speed_mm_s=speed)
            true = tuple(np.asarray(truth(), float)) if truth is not None else None
            log.append(ViaPoint(s, i, tuple(p), tuple(p), tuple(robot.tip_position()), None, true, 0, True, clock()))
        robot.move_to(path[-1] + retract * normal)
    return _summary(log, truth is not None, clock() - t0, ExecutionReason.DONE)


def execute_plan(robot, tracker, plan, *, sfe=None, options: ExecuteOptions | None = None, **overrides) -> Execution:
    """Execute ``plan`` with stereo feedback (and SFE correction when ``sfe`` is given).

    Parameters
    ----------
    robot : toolkit.robot.Robot
    tracker : StereoTracker
    plan : Plan
        Its ``segments`` (on the surface) are followed ``lift_mm`` above the wall, along the
        guidance plane's normal, plus the plan's ``clearance_mm`` per via-point where it has
        one (where its wall model is uncertain, :func:`toolkit.planning.clearance_mm`).
    sfe : object, optional
        With ``capture(fluorescence=True) -> Frame`` (e.g. ``toolkit.sim.World``).
    options : ExecuteOptions, optional
        The tuning knobs (:class:`ExecuteOptions`: ``correct_with_sfe``, ``tol_mm``,
        ``speed_mm_s``, ``lift_mm``, ``retract_mm``, ``frames_per_check``, ``max_corrections``,
        ``sfe_margin_mm``, ``offset_gain``, ``max_correction_mm``, ``aim_mm``, ``follow_tissue``,
        ``zone_margin_mm``, ``spot_tol_mm``); a keyword of the same name overrides its field.
    **overrides
        Those fields, and what the run needs besides them: ``tool`` (:class:`toolkit.tool.Tool`:
        default the plan's own, ``plan.tool``; the default tool for a plan without one),
        ``forbidden_zones`` (ForbiddenZone objects, on top of ``plan.forbidden_zones``),
        ``segment_fluorescence`` (callable: image -> mask or Segmentation), ``truth`` (callable
        returning the true tip, simulator only, for the log), ``on_via_point`` (callback),
        ``cancel`` (a ``threading.Event`` that stops the run when set) and ``tissue_shift_mm``
        (with ``follow_tissue``: the tissue's shift from the plan's map believed at the start,
        (3,) [mm], as another plan of the same map left it in ``Execution.tissue_shift_mm``;
        the tissue drifts as a whole, and a residue whose own edge the SFE cannot fit, a
        faint spot, would otherwise be treated where the scan saw it).

    Raises
    ------
    ValueError
        When a via-point of the plan is inside a forbidden zone or within the tool radius of
        one: the plan is refused before the robot moves. An SFE correction that would take a
        target there is dropped (the planned via-point is used).
    """
    cancel = overrides.pop("cancel", None)
    run = PlanExecution(robot, tracker, plan, sfe=sfe, options=options, **overrides)
    if cancel is not None:
        run._stop = cancel
    return run.run()
