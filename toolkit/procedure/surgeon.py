"""The surgeon's part: the ``select`` action asks a :class:`Surgeon` (thesis §2.3.2, step 4,
"surgeon authorization").

A surgeon sees a residue and its ranked plans and returns a :class:`Decision`: approve one
plan, reject them (re-plan with other options, or skip the residue), or halt the procedure.
:class:`AutoSurgeon` decides by rank, for batch runs and tests; :class:`TerminalSurgeon` asks
at the terminal, as the thesis' prompt did.
"""

from __future__ import annotations

import builtins
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from .._validate import as_int
from ..robot.approval import Approval
from ..zones import as_zones

__all__ = ["Decision", "Surgeon", "AutoSurgeon", "TerminalSurgeon"]

ACTIONS = ("approve", "replan", "skip", "halt")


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
        cell (:func:`toolkit.robot.send_plan`) executes the plan only with it.
    """

    action: str
    plan: object = None
    reason: str = ""
    options: dict = field(default_factory=dict)
    forbidden_zones: tuple = ()
    approval: object = None

    def __post_init__(self):
        if self.action not in ACTIONS:
            raise ValueError(f"action must be one of {ACTIONS}, got {self.action!r}")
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


class AutoSurgeon:
    """Approves the plan of rank ``rank`` (1: the best), or the last one when there are fewer;
    skips a residue without plans."""

    def __init__(self, rank: int = 1):
        rank = as_int(rank, "rank", min=1)
        self.rank = rank

    def choose(self, residue, plans, context) -> Decision:
        if not plans:
            return Decision.skip("no plan")
        return Decision.approve(plans[min(self.rank, len(plans)) - 1], f"rank {min(self.rank, len(plans))}",
                                approved_by=repr(self))

    def __repr__(self) -> str:
        return f"AutoSurgeon(rank={self.rank})"


class TerminalSurgeon:
    """Asks at the terminal, as the thesis' procedure did: the plans' metrics, then a prompt.

    Answers: a plan's number approves it; ``r`` re-plans (then asks for a stepover in mm),
    ``s`` skips the residue, ``h`` halts. ``input`` and ``output`` can be replaced (tests).
    An approval is signed with ``name`` (the surgeon's).
    """

    def __init__(self, *, name: str = "surgeon at the terminal", input=None, output=None):
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f"name must name the surgeon, got {name!r}")
        self.name = name
        self.input = builtins.input if input is None else input
        self.output = print if output is None else output

    def choose(self, residue, plans, context) -> Decision:
        out = self.output
        area = getattr(residue, "area_mm2", float("nan"))
        out(f"\nRound {context.get('round', 1)}, residue {getattr(residue, 'id', '?')} ({area:.1f} mm^2): "
            f"{len(plans)} plan(s)")
        for k, p in enumerate(plans, 1):
            m = p.metrics
            out(f"  [{k}] {p.pattern:<17} {m.n_via:4d} via-points, {m.n_retractions} retractions, "
                f"{m.length_mm:6.1f} mm, about {m.est_time_s:5.0f} s, healthy swept {m.over_cover_mm2:5.2f} mm^2")
        while True:
            answer = str(self.input(f"approve 1-{len(plans)}, r = re-plan, s = skip, h = halt: ")).strip().lower()
            if answer.isdigit() and 1 <= int(answer) <= len(plans):
                return Decision.approve(plans[int(answer) - 1], "approved at the terminal", approved_by=self.name)
            if answer == "s":
                return Decision.skip("skipped at the terminal")
            if answer == "h":
                return Decision.halt("halted at the terminal")
            if answer == "r":
                value = str(self.input("stepover in mm (empty: the default): ")).strip()
                try:
                    options = {"stepover": float(value)} if value else {}
                except ValueError:
                    out(f"not a number: {value!r}")
                    continue
                return Decision.replan("re-plan asked at the terminal", **options)
            out(f"not an answer: {answer!r}")
