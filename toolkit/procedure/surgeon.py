"""The surgeon's part: the ``select`` action asks a :class:`Surgeon` (thesis §2.3.2, step 4,
"surgeon authorization").

A surgeon sees a residue and its ranked plans and returns a :class:`Decision`: approve one
plan, reject them (re-plan with other options, or skip the residue), or halt the procedure
(both defined in :mod:`toolkit.decision`, a low room the plan chooser shares).
:class:`AutoSurgeon` decides by rank, for batch runs and tests; :class:`TerminalSurgeon` asks
at the terminal, as the thesis' prompt did.
"""

from __future__ import annotations

import builtins

from .._validate import as_int
from ..decision import Decision, Surgeon

__all__ = ["Decision", "Surgeon", "AutoSurgeon", "TerminalSurgeon"]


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
