"""What a surgeon decides about a residue: a :class:`Decision`, and the :class:`Surgeon` that
makes one (thesis §2.3.2, step 4, "surgeon authorization").

A low room: the procedure's ``select`` action asks a surgeon, and the plan chooser
(:class:`toolkit.viz.PlanChooser`) is one, so both import this and neither imports the other.
The surgeons of batch runs and of the terminal are in :mod:`toolkit.procedure.surgeon`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from .robot.approval import Approval
from .zones import as_zones

__all__ = ["DECISIONS", "Decision", "Surgeon"]

#: what a surgeon may decide for a residue (``Decision.action``)
DECISIONS = ("approve", "replan", "skip", "halt")


@dataclass(frozen=True)
class Decision:
    """What the surgeon decided about one residue.

    Attributes
    ----------
    action : str
        "approve" (execute ``plan``), "replan" (plan again with ``options`` for
        :func:`toolkit.planning.plan_residue`), "skip" (leave this residue) or "halt" (end the
        procedure now).
    plan : Plan or None
        The approved plan.
    reason : str
        Free text, kept in the log.
    options : dict
        Planner options for a re-plan.
    forbidden_zones : tuple of ForbiddenZone
        Zones the surgeon marked (:mod:`toolkit.zones`): no plan may enter them, from now on,
        for every residue. Approving a plan that enters a new zone re-plans with it and asks again.
    approval : toolkit.robot.Approval or None
        For "approve": the digest of the plan approved, who approved it and when. The hardware
        cell (:func:`toolkit.cell.send_plan`) executes the plan only with it.
    """

    action: str
    plan: object = None
    reason: str = ""
    options: dict = field(default_factory=dict)
    forbidden_zones: tuple = ()
    approval: object = None

    def __post_init__(self):
        if self.action not in DECISIONS:
            raise ValueError(f"action must be one of {DECISIONS}, got {self.action!r}")
        if self.action == "approve" and self.plan is None:
            raise ValueError("an 'approve' decision needs the plan it approves")
        if self.approval is not None and not isinstance(self.approval, Approval):
            raise TypeError(f"approval must be a toolkit.robot.Approval, got {type(self.approval).__name__}")
        object.__setattr__(self, "forbidden_zones", as_zones(self.forbidden_zones, "forbidden_zones"))

    @classmethod
    def approve(cls, plan, reason: str = "", *, forbidden_zones=(), approved_by: str = "unnamed surgeon") -> "Decision":
        """Approve ``plan``: the decision carries its :class:`toolkit.robot.Approval` (now, by
        ``approved_by``)."""
        return cls("approve", plan, reason, forbidden_zones=forbidden_zones,
                   approval=Approval.of(plan, approved_by))

    @classmethod
    def replan(cls, reason: str = "", *, forbidden_zones=(), **options) -> "Decision":
        return cls("replan", None, reason, options, forbidden_zones)

    @classmethod
    def skip(cls, reason: str = "") -> "Decision":
        return cls("skip", None, reason)

    @classmethod
    def halt(cls, reason: str = "") -> "Decision":
        return cls("halt", None, reason)


@runtime_checkable
class Surgeon(Protocol):
    """Anything with ``choose(residue, plans, context) -> Decision``.

    ``plans`` are ranked best first. ``context`` is a dict with at least ``round`` (1-based),
    ``attempt`` (re-plans so far for this residue), ``blackboard`` (read only, by convention) and
    ``cancel`` (a ``threading.Event``, set when the procedure is halted: a surgeon that waits on
    a person returns when it is set). ``choose`` runs in a worker thread, so the tree keeps
    ticking while the surgeon thinks.
    """

    def choose(self, residue, plans, context) -> Decision: ...
