"""The thesis' procedure tree (Fig. 2.4) with scripted actions, for teaching the tree alone.

The actions here (:class:`ScriptedAction`) do not scan, plan or move anything: each one reads
and writes the blackboard the way the real step does, takes a scripted number of ticks, and can
be told to fail, so the tree's logic (sequencing, planning by area, the Recovery node, the
repeat-until-clean loop) can be taught and tested on its own. The tree on the toolkit's real
steps is :func:`toolkit.procedure.procedure_tree`.
"""

from __future__ import annotations

from ..tool import DEFAULT_TOOL
from .composites import Parallel, Selector, Sequence
from .decorators import RepeatUntil
from .node import Action, Condition
from .recovery import Recovery
from .status import Status
from .tree import BehaviorTree

__all__ = ["thesis_procedure_tree", "ScriptedAction"]


class ScriptedAction(Action):
    """A scripted action: RUNNING for ``ticks - 1`` ticks, then ``effect(bb)``.

    ``effect`` returns a Status or bool (None counts as SUCCESS). ``fail_runs`` lists the runs
    (1-based) in which the action fails instead, to rehearse recovery.
    """

    def __init__(self, name: str, effect=None, *, ticks: int = 1, fail_runs=(), **kwargs):
        self.effect = effect
        self.ticks = int(ticks)
        self.fail_runs = set(fail_runs)
        self.runs = 0
        self._left = 0
        super().__init__(name, self._step, **kwargs)

    def initialise(self) -> None:
        self.runs += 1
        self._left = self.ticks

    def _step(self, bb):
        self._left -= 1
        if self._left > 0:
            return Status.RUNNING
        if self.runs in self.fail_runs:
            return Status.FAILURE
        result = self.effect(bb) if self.effect is not None else None
        return Status.SUCCESS if result is None else result


def thesis_procedure_tree(*, tool_area: float = DEFAULT_TOOL.area_mm2, residues=(31.7, 28.0, 4.5), execute_fail_runs=(1,),
                          max_retries: int = 2, max_cycles: int = 5, **tree_options) -> BehaviorTree:
    """Fig. 2.4 with scripted actions: a Recovery node over the scan-plan-execute-check cycle.

    The scripted scenario: the cavity holds ``residues`` (their areas, mm^2). Each cycle
    ablates the largest remaining one. The first execution fails (as trial #9's tool contact
    did), so the recovery side cleans the blackboard and re-initialises the robot, and main
    starts again. The cycle repeats until the check finds no tumor left.
    """
    def scanning(bb):
        bb["frames"] = 49

    def reconstruction(bb):
        bb["points"] = 20_000

    def localization(bb):
        bb["residues"] = sorted(bb["cavity"], reverse=True)

    def smoothing(bb):
        bb["residue_area"] = bb["residues"][0]
        bb["plans"] = []  # this cycle's plans

    def plan(name):
        def effect(bb):
            bb["plans"] = bb["plans"] + [name]
        return effect

    def select(bb):
        bb["approved_plan"] = bb["plans"][0]

    def execute(bb):
        bb["cavity"] = sorted(bb["cavity"], reverse=True)[1:]

    def check(bb):
        bb["tumor_left"] = len(bb["cavity"])

    def clean(bb):
        for key in ("plans", "approved_plan", "residues", "residue_area"):
            if key in bb:
                del bb[key]

    planning = Sequence("plan generation", [
        ScriptedAction("contour smoothing", smoothing),
        Selector("plan by area", [
            Sequence("small residue", [
                Condition("area <= A_t", lambda bb: bb["residue_area"] <= tool_area),
                ScriptedAction("small area planning", plan("small_area")),
            ]),
            Parallel("big residue", [
                ScriptedAction("zigzag planning", plan("zigzag")),
                ScriptedAction("contour-parallel planning", plan("contour_parallel"), ticks=2),
                ScriptedAction("mixed planning", plan("mixed"), ticks=2),
            ], success_fraction=0.6),
        ]),
    ])
    cycle = Sequence("treatment cycle", [
        ScriptedAction("scanning", scanning, ticks=3),
        Sequence("model creation", [
            ScriptedAction("3D reconstruction", reconstruction, ticks=2),
            ScriptedAction("tumor localization", localization),
        ]),
        planning,
        ScriptedAction("select", select),
        ScriptedAction("execute", execute, ticks=3, fail_runs=execute_fail_runs),
        ScriptedAction("check", check),
    ])
    main = RepeatUntil("until no tumor is left", cycle, lambda bb: bb["tumor_left"] == 0, max_iterations=max_cycles,
                       expected_iterations=max(1, len(residues)))  # one cycle per residue
    recovery = Sequence("recovery", [
        ScriptedAction("blackboard cleaning", clean),
        ScriptedAction("robot initialisation", ticks=2),
    ])
    tree = BehaviorTree(Recovery("ablation procedure", main, recovery, max_retries=max_retries), **tree_options)
    tree.blackboard["cavity"] = list(residues)
    return tree
