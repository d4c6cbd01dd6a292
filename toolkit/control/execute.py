"""Executing an approved plan with vision feedback (thesis §5.3.3, Fig. 5.11).

For every via-point of every tool-down segment: if an SFE is given, its fluorescence frame
may first move the via-point onto the visible tumor (:func:`correct_target`); then the tool
goes there under move-check-correct (:func:`move_check_correct`). The robot's error that the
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
import time as _time
from dataclasses import dataclass, replace

import numpy as np

from .._validate import as_finite_float, as_positive_float
from .motion import move_check_correct
from .sfe_correction import correct_target

__all__ = ["Execution", "ViaPoint", "PlanExecution", "execute_plan"]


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
        RMS distance of the tracked tip from the planned (lifted) via-points [mm].
    true_path_rms_mm : float
        The same for the true tip (NaN without ``truth``).
    time_s : float
        Robot time taken [s] (wall time for robots without a clock).
    reason : str
        "done", "stopped", "markers lost" or "max corrections".
    corrected : int
        Via-points the SFE moved.
    """

    via_points: tuple
    path_rms_mm: float
    true_path_rms_mm: float
    time_s: float
    reason: str
    corrected: int = 0

    @property
    def completed(self) -> bool:
        return self.reason == "done"


class PlanExecution:
    """A plan being executed; ``run()`` does it, ``stop()`` (any thread) ends it within a cycle.

    Parameters are those of :func:`execute_plan`.
    """

    def __init__(self, robot, tracker, plan, *, sfe=None, correct_with_sfe: bool = True, tol_mm: float = 0.5,
                 speed_mm_s: float = 2.0, lift_mm: float = 0.5, retract_mm: float = 3.0, frames_per_check: int = 6,
                 max_corrections: int = 10, segment_fluorescence=None, truth=None, on_via_point=None):
        segs = getattr(plan, "segments", None)
        if segs is None or not len(segs):
            raise ValueError("plan must have at least one tool-down segment (plan.segments)")
        self.robot, self.tracker, self.plan = robot, tracker, plan
        self.sfe = sfe
        self.correct_with_sfe = bool(correct_with_sfe) and sfe is not None
        self.tol_mm = as_positive_float(tol_mm, "tol_mm")
        self.speed_mm_s = as_positive_float(speed_mm_s, "speed_mm_s")
        self.lift_mm = as_finite_float(lift_mm, "lift_mm")
        self.retract_mm = as_positive_float(retract_mm, "retract_mm")
        self.frames_per_check = int(frames_per_check)
        self.max_corrections = int(max_corrections)
        self.truth = truth
        self.on_via_point = on_via_point
        if segment_fluorescence is None:
            from ..imaging.segmentation import segment_fluorescence as segment_fluorescence
        self.segment = segment_fluorescence
        normal = getattr(getattr(plan, "plane", None), "normal", None)
        self.normal = np.array([0.0, 0.0, 1.0]) if normal is None else np.asarray(normal, float)
        if self.normal[2] < 0:
            self.normal = -self.normal  # away from the wall, into the cavity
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
        t = getattr(self.robot, "time", None)
        return float(_time.monotonic() if t is None else t)

    def _sfe_target(self, planned: np.ndarray, last_pose):
        frame = self.sfe.capture(fluorescence=True)
        if last_pose is not None:  # the tracked SFE pose, not the robot's belief
            frame = replace(frame, world_from_camera=last_pose.world_from_sfe)
        seg = self.segment(frame.image)
        return correct_target(planned, frame, seg)

    def run(self) -> Execution:
        t0 = self._clock()
        log, reason, n_corr = [], "done", 0
        last_pose, offset = None, None
        for s, seg in enumerate(self.plan.segments):
            path = np.asarray(seg, float).reshape(-1, 3) + self.lift_mm * self.normal
            if self.stopped:
                reason = "stopped"
                break
            # above the segment's start, checked there: what the tracker sees of the robot's error on
            # the way down is subtracted in advance from every move after it (feed-forward)
            above = move_check_correct(self.robot, self.tracker, path[0] + self.retract_mm * self.normal,
                                       tol_mm=self.tol_mm, max_corrections=self.max_corrections,
                                       frames_per_check=self.frames_per_check, feedforward=offset,
                                       should_stop=lambda: self.stopped)
            if above.reason in ("markers lost", "stopped"):
                reason = above.reason
                break
            offset = above.offset
            for i, planned in enumerate(path):
                if self.stopped:
                    reason = "stopped"
                    break
                target = planned
                if self.correct_with_sfe:
                    target = self._sfe_target(planned, last_pose)
                    if np.linalg.norm(target - planned) > 1e-9:
                        n_corr += 1
                res = move_check_correct(self.robot, self.tracker, target, tol_mm=self.tol_mm,
                                         max_corrections=self.max_corrections, frames_per_check=self.frames_per_check,
                                         feedforward=offset, speed_mm_s=self.speed_mm_s,
                                         should_stop=lambda: self.stopped)
                last_pose = self.tracker.last if res.tracked is not None else None
                if res.offset is not None:
                    offset = res.offset
                true = tuple(np.asarray(self.truth(), float)) if self.truth is not None else None
                vp = ViaPoint(s, i, tuple(planned), tuple(target), tuple(self.robot.tip_position()),
                              None if res.tracked is None else tuple(res.tracked), true, res.corrections,
                              res.reached, self._clock())
                log.append(vp)
                if self.on_via_point is not None:
                    self.on_via_point(vp)
                if res.reason in ("markers lost", "stopped"):
                    reason = res.reason
                    break
            if reason != "done":
                break
            retract = path[-1] + self.retract_mm * self.normal
            self.robot.move_to(retract + (offset if offset is not None else 0.0))  # retract
        planned = np.array([v.planned for v in log]) if log else np.zeros((0, 3))
        tracked = np.array([v.tracked if v.tracked is not None else (np.nan,) * 3 for v in log]) if log else planned
        rms = float(np.sqrt(np.nanmean(np.sum((tracked - planned) ** 2, axis=1)))) if log else float("nan")
        true_rms = float("nan")
        if log and self.truth is not None:
            true = np.array([v.true for v in log])
            true_rms = float(np.sqrt(np.mean(np.sum((true - planned) ** 2, axis=1))))
        return Execution(tuple(log), rms, true_rms, self._clock() - t0, reason, n_corr)


def execute_plan(robot, tracker, plan, *, sfe=None, correct_with_sfe: bool = True, tol_mm: float = 0.5,
                 speed_mm_s: float = 2.0, **options) -> Execution:
    """Execute ``plan`` with stereo feedback (and SFE correction when ``sfe`` is given).

    Parameters
    ----------
    robot : toolkit.robot.Robot
    tracker : StereoTracker
    plan : Plan
        Its ``segments`` (on the surface) are followed ``lift_mm`` above the wall, along the
        guidance plane's normal.
    sfe : object, optional
        With ``capture(fluorescence=True) -> Frame`` (e.g. ``toolkit.sim.World``).
    correct_with_sfe : bool
        Correct each via-point with the fluorescence frame (§5.3.2).
    tol_mm : float
        Spherical threshold of move-check-correct.
    speed_mm_s : float
        Speed limit of the tool-down moves.
    **options
        ``lift_mm`` (0.5), ``retract_mm`` (3), ``frames_per_check`` (6), ``max_corrections`` (10),
        ``segment_fluorescence`` (callable: image -> mask or Segmentation), ``truth`` (callable
        returning the true tip, simulator only, for the log), ``on_via_point`` (callback),
        ``cancel`` (a ``threading.Event`` that stops the run when set).
    """
    cancel = options.pop("cancel", None)
    run = PlanExecution(robot, tracker, plan, sfe=sfe, correct_with_sfe=correct_with_sfe, tol_mm=tol_mm,
                        speed_mm_s=speed_mm_s, **options)
    if cancel is not None:
        run._stop = cancel
    return run.run()
