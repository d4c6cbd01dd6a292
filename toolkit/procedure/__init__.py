"""The whole procedure (thesis §2.3, §5.4, §6.2.3-6.2.4): the tree of Fig. 2.4 on the real functions.

:func:`procedure_tree` builds the tree for any :class:`toolkit.robot.Robot` and a
:class:`Instruments` (the SFE and the stereo tracker); :func:`run_procedure` builds it on a
simulated ``World`` (or a bench), runs it to the end and returns a :class:`ProcedureResult`.
The surgeon decides at the select action (:class:`Surgeon`: :class:`AutoSurgeon`,
:class:`TerminalSurgeon`, and the widget :class:`toolkit.viz.PlanChooser`, which lives above
this package: it imports :mod:`toolkit.decision`, not the procedure). Nothing here imports the
simulator or the ground truth: :func:`toolkit.evaluation.judged_procedure` runs the procedure on a
simulated world and judges it after the run.
"""

from .check import CheckResult, check_residue
from .run import ProcedureResult, run_procedure
from .surgeon import AutoSurgeon, Decision, Surgeon, TerminalSurgeon
from .tree import ACTIONS, Instruments, ProcedureOptions, procedure_tree
from .worker import WorkerAction



__all__ = [
    "ACTIONS",
    "AutoSurgeon",
    "Instruments",
    "CheckResult",
    "Decision",
    "ProcedureOptions",
    "ProcedureResult",
    "Surgeon",
    "TerminalSurgeon",
    "WorkerAction",
    "check_residue",
    "procedure_tree",
    "run_procedure",
]
