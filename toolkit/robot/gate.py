"""The safety gate: every increment the hardware cell would send passes it first.

``SafetyGate.check(current, next, now) -> Verdict`` looks at the tool tip where the tracker
sees it (``current``), where the next increment would take it (``next``) and the time. In this
order, it refuses (motion stops, and the refusal is logged with its reason):

1. a position that is not finite (NaN, inf) or not a 3-vector;
2. tracker feedback older than ``feedback_timeout_s`` (``note_feedback(t)`` tells the gate when
   the tracker last saw the markers): the robot is never moved blind;
3. a jump beyond ``reject_jump_mm`` from the current position (CRTK ``servo_cp`` practice: a
   set-point that far away is a bug, not a move);
4. a target outside the workspace box (the cavity plus a margin);
5. a target inside a forbidden zone (:mod:`toolkit.zones`), up to ``zone_ceiling_mm`` above
   its plane (higher, the tool passes over it in the cavity's air); with a ``tool``, a target
   whose disc (the tool's radius around the tip) would reach into one.

Then it limits: a step longer than ``max_step_mm`` is clamped to it, and so is a step faster
than ``max_speed_mm_s`` since the last check. The step is then cut to what the packet can
carry: by default whole ``quantum_mm`` per axis, towards zero (the protocol's micron); a cell
whose increments travel in the arm's ITP frame passes ``carry``, the world step its packet
will make (:meth:`toolkit.robot.ItpRegistration.packet`). So the target it passes, and checks
against the box and the zones, is exactly the one the packet will carry. A clamped step is allowed (``Verdict.clamped``);
nothing is dropped silently: every verdict that is not a plain pass goes to ``gate.log``.

Examples
--------
>>> gate = SafetyGate(((-20, -20, -10), (20, 20, 20)), max_step_mm=0.5, max_speed_mm_s=10.0,
...                   feedback_timeout_s=0.5)
>>> gate.note_feedback(0.0)
>>> v = gate.check([0, 0, 0], [0.2, 0, 0], 0.1)
>>> v.ok, v.clamped
(True, False)
>>> v = gate.check([0, 0, 0], [3.0, 0, 0], 0.2)       # too long a step: clamped
>>> v.ok, v.clamped, v.target.tolist()
(True, True, [0.5, 0.0, 0.0])
>>> gate.check([0, 0, 0], [0, 0, 30.0], 0.3).reason    # out of the box
'target outside the workspace'
>>> gate.check([0, 0, 0], [0.1, 0, 0], 0.9).reason     # the tracker went quiet
'tracker feedback is 0.90 s old (timeout 0.50 s)'
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import as_positive_float
from ..tool import as_tool
from ..zones import as_zones, zone_contains

__all__ = ["SafetyGate", "Verdict"]


@dataclass(frozen=True)
class Verdict:
    """What the gate decided about one increment.

    Attributes
    ----------
    ok : bool
        The increment may go out (to ``target``).
    target : (3,) ndarray or None
        Where the tip may go (the clamped target); None when refused.
    reason : str
        Why it was refused or clamped ("" for a plain pass).
    clamped : bool
        The step was shortened (``max_step_mm`` or ``max_speed_mm_s``).
    time : float
    """

    ok: bool
    target: np.ndarray | None
    reason: str = ""
    clamped: bool = False
    time: float = 0.0


def _box(workspace) -> tuple[np.ndarray, np.ndarray]:
    lo = getattr(workspace, "lo", None)
    hi = getattr(workspace, "hi", None)
    if lo is None or hi is None:
        try:
            lo, hi = workspace
        except (TypeError, ValueError):
            raise TypeError(f"workspace must be ((xmin, ymin, zmin), (xmax, ymax, zmax)) [mm], got {workspace!r}") \
                from None
    lo, hi = np.asarray(lo, float).reshape(-1), np.asarray(hi, float).reshape(-1)
    if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))) \
            or np.any(hi <= lo):
        raise ValueError(f"workspace must be two finite 3-vectors with max > min, got {lo.tolist()}, {hi.tolist()}")
    return lo, hi


class SafetyGate:
    """Checks every increment before it is encoded (see the module notes for the rules).

    Parameters
    ----------
    workspace : ((xmin, ymin, zmin), (xmax, ymax, zmax))
        The box the tip may be in [mm]: the cavity plus a margin.
    forbidden_zones : sequence of ForbiddenZone
    max_step_mm : float
        Longest step per increment.
    max_speed_mm_s : float
        Fastest the tip may be commanded to go.
    reject_jump_mm : float
        A target this far from the current tip is refused outright.
    feedback_timeout_s : float
        Tracker feedback older than this stops motion.
    quantum_mm : float
        The resolution of an increment (ITP: a micron).
    zone_ceiling_mm : float
        A zone forbids its prism up to this height above its plane (the wall, for a zone drawn
        on a residue's guidance plane): above it the tool is in the cavity's air, and may cross
        over a vessel between segments. ``inf`` forbids the whole column.
    tool : Tool, optional
        The tool in the arm (:class:`toolkit.tool.Tool`): its disc may not enter a zone, the
        rule the planner and the executor keep with room to spare (the planner keeps the
        tool's ``zone_margin_mm`` more). None: the tip alone may not. The cell sets the plan's
        tool for each plan it sends (:func:`toolkit.cell.send_plan`).
    """

    def __init__(self, workspace, *, forbidden_zones=(), max_step_mm: float = 0.5, max_speed_mm_s: float = 5.0,
                 reject_jump_mm: float = 75.0, feedback_timeout_s: float = 0.5, quantum_mm: float = 0.001,
                 zone_ceiling_mm: float = 2.0, tool=None):
        self.lo, self.hi = _box(workspace)
        self.zones = as_zones(forbidden_zones)
        self.max_step_mm = as_positive_float(max_step_mm, "max_step_mm")
        self.max_speed_mm_s = as_positive_float(max_speed_mm_s, "max_speed_mm_s")
        self.reject_jump_mm = as_positive_float(reject_jump_mm, "reject_jump_mm")
        self.feedback_timeout_s = as_positive_float(feedback_timeout_s, "feedback_timeout_s")
        self.quantum_mm = as_positive_float(quantum_mm, "quantum_mm")
        self.zone_ceiling_mm = float(zone_ceiling_mm)
        if not self.zone_ceiling_mm == self.zone_ceiling_mm:
            raise ValueError(f"zone_ceiling_mm must be a number of mm (inf: the whole column), got {zone_ceiling_mm!r}")
        self.tool = None if tool is None else as_tool(tool)
        self.log: list = []  # every refusal and clamp, as dicts
        self._feedback_t = None
        self._last_t = None

    def _in_zone(self, points) -> bool:
        within = 0.0 if self.tool is None else self.tool.radius_mm
        return bool(self.zones) and bool(np.any(zone_contains(points, self.zones, ceiling_mm=self.zone_ceiling_mm,
                                                              within_mm=within)))

    def _zone_reason(self) -> str:
        if self.tool is None:
            return "target inside a forbidden zone"
        return f"the tool's disc (radius {self.tool.radius_mm:.2f} mm) would enter a forbidden zone"

    def note_feedback(self, t: float) -> None:
        """The tracker saw the markers at time ``t`` [s]."""
        self._feedback_t = float(t)

    def _refuse(self, reason: str, now: float, current, nxt) -> Verdict:
        self.log.append({"t": now, "verdict": "refused", "reason": reason, "current": _list(current),
                         "next": _list(nxt)})
        return Verdict(False, None, reason, False, now)

    def check_target(self, current, target, now) -> Verdict:
        """Rules 1-5 for a move's final ``target``, before its first increment: a move to a
        target the gate would refuse is refused before it starts (no limits applied, nothing
        passed; an accepted target is not logged)."""
        return self._judge(current, target, float(now), limit=False)

    def check(self, current, next, now, *, carry=None) -> Verdict:  # noqa: A002 - the issue's name for it
        """May the tip go from ``current`` to ``next`` [mm] at time ``now`` [s]?

        ``carry(step) -> step``, optional: the world step [mm] a packet asked to make ``step``
        really carries (never longer); default each axis cut to whole ``quantum_mm``."""
        return self._judge(current, next, float(now), limit=True, carry=carry)

    def _judge(self, current, next, now: float, *, limit: bool, carry=None) -> Verdict:  # noqa: A002
        try:
            c, n = np.asarray(current, float).reshape(-1), np.asarray(next, float).reshape(-1)
        except (TypeError, ValueError):
            return self._refuse("position not a finite 3-vector", now, current, next)
        if c.shape != (3,) or n.shape != (3,) or not (np.all(np.isfinite(c)) and np.all(np.isfinite(n))):
            return self._refuse("position not a finite 3-vector", now, current, next)
        if self._feedback_t is None:
            return self._refuse("no tracker feedback yet", now, c, n)
        age = now - self._feedback_t
        if age > self.feedback_timeout_s:
            return self._refuse(f"tracker feedback is {age:.2f} s old (timeout {self.feedback_timeout_s:.2f} s)",
                                now, c, n)
        step = n - c
        length = float(np.linalg.norm(step))
        if length > self.reject_jump_mm:
            return self._refuse(f"jump of {length:.1f} mm (limit {self.reject_jump_mm:.1f} mm)", now, c, n)
        if not limit:
            if np.any(n < self.lo) or np.any(n > self.hi):
                return self._refuse("target outside the workspace", now, c, n)
            if self._in_zone(n[None]):
                return self._refuse(self._zone_reason(), now, c, n)
            return Verdict(True, n, "", False, now)
        bound, why = self.max_step_mm, "step"
        if self._last_t is not None and now > self._last_t:
            by_speed = self.max_speed_mm_s * (now - self._last_t)
            if by_speed < bound:
                bound, why = by_speed, "speed"
        clamped = length > bound * (1.0 + 1e-9) + 1e-12  # a step of exactly the limit is not clamped
        allowed = step * (bound / length) if clamped else step
        if carry is None:
            target = c + np.trunc(allowed / self.quantum_mm + 1e-9 * np.sign(allowed)) * self.quantum_mm
        else:
            target = c + np.asarray(carry(allowed), float).reshape(3)
        ends = np.vstack([n, target])  # the target asked for, and the step towards it
        if np.any(ends < self.lo) or np.any(ends > self.hi):
            return self._refuse("target outside the workspace", now, c, n)
        if self._in_zone(ends):
            return self._refuse(self._zone_reason(), now, c, n)
        self._last_t = now
        if clamped:
            reason = f"{why} limit: {length:.3f} mm clamped to {bound:.3f} mm"
            self.log.append({"t": now, "verdict": "clamped", "reason": reason, "current": _list(c),
                             "next": _list(n)})
            return Verdict(True, target, reason, True, now)
        return Verdict(True, target, "", False, now)


def _list(v):
    try:
        return [float(x) for x in np.asarray(v, float).reshape(-1)]
    except (TypeError, ValueError):
        return repr(v)
