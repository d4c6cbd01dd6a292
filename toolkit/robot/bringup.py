"""Bringing a cell up: :func:`register_itp` measures the arm's ITP frame through the cell itself.

Above both the frames (:mod:`toolkit.robot.registration`: the registration, its fit) and the
driver (:class:`~toolkit.robot.RavenItpRobot`): it drives the one to measure the other.
"""

from __future__ import annotations

import numpy as np

from .._validate import as_positive_float
from .itp_robot import RavenItpRobot
from .mapping import BUILDS
from .registration import ItpRegistration, RegistrationFailed, fit_registration

__all__ = ["register_itp"]


def register_itp(cell, tracker, *, probe_mm: float = 2.0, preload_mm: float = 0.5, speed_mm_s: float = 1.0,
                 settle_frames: int = 8, max_gain: float = 1.5, margin_mm: float = 0.5, build: str | None = None,
                 max_residual_mm: float = 0.5) -> ItpRegistration:
    """Measure the world-from-ITP rotation of ``cell``'s arm with small, slow, gated probes.

    Opens the link itself (the cell must be disarmed, and is left disarmed), sets
    ``cell.registration`` and returns it. See :mod:`toolkit.robot.registration` for the method.

    Parameters
    ----------
    cell : RavenItpRobot
    tracker : object
        ``measure()`` and ``reset(at_rest=...)``, the cell's tracker.
    probe_mm : float
        Length of each measured leg [mm].
    preload_mm : float
        The preload before each leg, in the same direction [mm] (takes up the backlash).
    speed_mm_s : float
        Probe speed (at most the gate's).
    settle_frames : int
        Frames averaged at rest before and after each leg.
    max_gain : float
        The largest world motion per ITP millimetre accepted: the probes' ball has radius
        ``max_gain * (probe_mm + preload_mm) + margin_mm``.
    build : str, optional
        The RAVEN's build, for the truncation the cell predicts (default the cell's).
    max_residual_mm : float
        A fit that leaves more is refused (:class:`RegistrationFailed`).

    Raises
    ------
    RegistrationFailed
        The probes' ball is not inside the workspace or clear of a zone, the tracker lost
        the markers, the tip left the ball, or the fit is unusable (mirrored, an axis that
        did not move, too large a residual).
    """
    if not isinstance(cell, RavenItpRobot):
        raise TypeError(f"cell must be a RavenItpRobot, got {type(cell).__name__}")
    probe = as_positive_float(probe_mm, "probe_mm")
    preload = float(preload_mm)
    if not 0.0 <= preload <= probe:
        raise ValueError(f"preload_mm must be in [0, probe_mm], got {preload_mm!r}")
    speed = min(as_positive_float(speed_mm_s, "speed_mm_s"), cell.gate.max_speed_mm_s)
    gain = as_positive_float(max_gain, "max_gain")
    build = cell.build if build is None else build
    if build not in BUILDS:
        raise ValueError(f"build must be one of {BUILDS}, got {build!r}")
    if cell.armed:
        raise RegistrationFailed("register_itp needs a disarmed cell: it opens the link for its own probes only")
    radius = gain * (probe + preload) + float(margin_mm)
    legs_itp, legs_world = [], []
    with cell._probing(tracker, radius) as probe_link:
        start = probe_link.settled(settle_frames)
        for axis in range(3):
            for sign in (1.0, -1.0):
                e = np.zeros(3)
                e[axis] = sign
                if preload > 0:
                    probe_link.stream(e * preload, speed)
                before = probe_link.settled(settle_frames)
                sent = probe_link.stream(e * probe, speed)
                after = probe_link.settled(settle_frames)
                legs_itp.append(sent)
                legs_world.append(after - before)
        reg = fit_registration(legs_itp, legs_world, arm=cell.arm_index, build=build)
        # back where it started: the net ITP motion was zero, and the backlash left the rest
        back = start - probe_link.settled(1)
        if reg.residual_mm <= max_residual_mm and 0.05 < np.linalg.norm(back) < radius:
            probe_link.stream(reg.itp_from_world(back), speed)
    if reg.residual_mm > max_residual_mm:
        raise RegistrationFailed(f"the probe legs leave {reg.residual_mm:.3f} mm RMS against the fitted rotation "
                                 f"(limit {max_residual_mm} mm): the arm does not move rigidly, or the tracker is off")
    cell.registration = reg
    return reg
