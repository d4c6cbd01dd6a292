"""Move, check, correct (thesis §5.3.1, Fig. 5.7): robot motion closed on the stereo tracker.

The robot moves to the target as it believes it; the tracker then measures where the tool
tip really is, and corrective moves follow until the tracked tip lies within a sphere of
``tol_mm`` around the target. Inside that sphere, error and tracker noise cannot be told
apart, so the loop stops there. Each check restarts the tracker's filters (the tool moved)
and averages ``frames_per_check`` frames. When the tracker loses the markers the loop stops
and says so: it never moves on a guess.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validate import as_finite_float, as_int, as_points, as_positive_float, as_vector3
from .reasons import MoveReason

__all__ = ["MoveResult", "move_check_correct", "settle"]


@dataclass(frozen=True)
class MoveIteration:
    """One check of Fig. 5.7: where the robot believed, and the tracker saw, the tip."""

    commanded: tuple
    believed: tuple
    tracked: tuple
    error_mm: float
    time: float


@dataclass(frozen=True)
class MoveResult:
    """What one move-check-correct achieved.

    Attributes
    ----------
    reached : bool
        The tracked tip ended within ``tol_mm`` of the target.
    corrections : int
        Corrective moves sent after the first move.
    error_mm : float
        Final tracked distance to the target (NaN when the markers were lost).
    tracked : (3,) ndarray or None
        Final tracked tip.
    reason : MoveReason
        ``REACHED``, ``MAX_CORRECTIONS``, ``MARKERS_LOST`` or ``STOPPED`` (equal to their text,
        "reached", "max corrections", "markers lost", "stopped").
    iterations : tuple of MoveIteration
    offset : (3,) ndarray or None
        Believed minus tracked tip at the last check: the robot's local error, which the next
        nearby move can subtract in advance (``feedforward``).
    """

    reached: bool
    corrections: int
    error_mm: float
    tracked: np.ndarray | None
    reason: MoveReason
    iterations: tuple = field(default_factory=tuple)
    offset: np.ndarray | None = None


def settle(tracker, frames: int = 6, *, max_misses: int = 3):
    """Restart the tracker's filters for a tool at rest and track ``frames`` fresh pairs: the last
    pose, or None.

    A frame without all markers counts as a miss; ``max_misses`` in a row give None.
    """
    tracker.reset(at_rest=True)
    pose, misses, got = None, 0, 0
    while got < frames:
        p = tracker.measure()
        if p is None:
            misses += 1
            if misses >= max_misses:
                return None
            continue
        misses = 0
        got += 1
        pose = p
    return pose


def move_check_correct(robot, tracker, target, *, tol_mm: float = 0.5, max_corrections: int = 10,
                       frames_per_check: int = 6, max_misses: int = 3, gain: float = 1.0,
                       feedforward=None, speed_mm_s: float | None = None, should_stop=None,
                       aim_mm: float | None = 0.25, refinements: int = 1) -> MoveResult:
    """Bring the tracked tool tip to ``target`` (world, mm) within ``tol_mm`` (Fig. 5.7).

    Parameters
    ----------
    robot : toolkit.robot.Robot
    tracker : StereoTracker
        Measures the tip (``measure()``, ``reset()``).
    target : (3,) array_like
    tol_mm : float
        Radius of the spherical threshold (the thesis' 0.5 mm).
    max_corrections : int
        Corrective moves allowed after the first.
    frames_per_check : int
        Frames the tracker filters at each check.
    max_misses : int
        Consecutive frames without all markers that end the move ("markers lost").
    gain : float
        Share of the tracked error each correction removes.
    feedforward : (3,) array_like, optional
        The robot's error measured nearby (a previous ``MoveResult.offset``): the first move
        aims at ``target + feedforward``. The error model is smooth, so along a path this
        puts the first move within a few tenths of a millimetre, and the tool does not dip
        into the wall before the first check.
    speed_mm_s : float, optional
        Move in a straight line at this speed limit (``robot.follow_path``), as tool-down moves
        must; default the robot's own point-to-point motion (``robot.move_to``).
    should_stop : callable, optional
        Checked before every motion; True ends the move (reason "stopped").
    aim_mm : float or None
        A tip found within ``tol_mm`` but farther than this is corrected once more (up to
        ``refinements`` times) before it is accepted: the sphere says when the tip is good
        enough, the aim where it should be. Without it a tip is accepted anywhere in the
        sphere; on 300 held-out moves that left 0.12 mm mean and 0.49 mm worst along the
        webcams' depth axis (``benchmarks/control.py``, part 6). None: the thesis' rule alone.
    refinements : int
        At most this many corrections towards ``aim_mm`` (each costs a check).
    """
    p = as_points(np.atleast_2d(np.asarray(target, float)), "target", dim=3)[0]
    tol = as_positive_float(tol_mm, "tol_mm")
    g = as_finite_float(gain, "gain")
    if not 0 < g <= 1.5:
        raise ValueError(f"gain must be in (0, 1.5], got {g}")
    max_corrections = as_int(max_corrections, "max_corrections", min=0)
    aim = tol if aim_mm is None else min(tol, as_positive_float(aim_mm, "aim_mm"))
    refinements = as_int(refinements, "refinements", min=0)
    refined = 0
    stop = should_stop or (lambda: False)
    if speed_mm_s is None:
        go = robot.move_to
    else:
        v = as_positive_float(speed_mm_s, "speed_mm_s")

        def go(point):
            robot.follow_path(np.asarray(point, float)[None], speed_mm_s=v)

    iterations = []
    command = p.copy()
    if feedforward is not None:
        ff = as_vector3(feedforward, "feedforward")
        command = command + ff
    if stop():
        return MoveResult(False, 0, float("nan"), None, MoveReason.STOPPED, ())
    go(command)
    corrections = 0
    while True:
        pose = settle(tracker, frames_per_check, max_misses=max_misses)
        if pose is None:
            robot.stop()
            return MoveResult(False, corrections, float("nan"), None, MoveReason.MARKERS_LOST, tuple(iterations))
        err = p - pose.tip
        e = float(np.linalg.norm(err))
        iterations.append(MoveIteration(tuple(command), tuple(robot.tip_position()), tuple(pose.tip), e,
                                        float(robot.time)))
        offset = robot.tip_position() - pose.tip
        if e <= aim or (e <= tol and (refined >= refinements or corrections >= max_corrections)):
            return MoveResult(True, corrections, e, pose.tip, MoveReason.REACHED, tuple(iterations), offset)
        if e <= tol:
            refined += 1
        if corrections >= max_corrections:
            return MoveResult(False, corrections, e, pose.tip, MoveReason.MAX_CORRECTIONS, tuple(iterations), offset)
        if stop():
            return MoveResult(False, corrections, e, pose.tip, MoveReason.STOPPED, tuple(iterations), offset)
        # the robot's error is smooth: shift its belief by what the tracker saw
        command = robot.tip_position() + g * err
        go(command)
        corrections += 1
