"""The hardware cell: surgeon-approved plans to a RAVEN II over ITP (thesis §5.1), a room above
the control room.

:func:`send_plan` is the cell's one call: it executes a plan on a
:class:`toolkit.robot.RavenItpRobot` only with a matching :class:`toolkit.robot.Approval`, with
move-check-correct (:func:`toolkit.control.execute_plan`), the plan's tool set on the safety
gate. :func:`cell_executor` hands it to :func:`toolkit.procedure.run_procedure`, and
``python -m toolkit.cell`` sends one approved plan from the command line (:mod:`toolkit.cell.__main__`).
"""

from __future__ import annotations

import threading

import numpy as np

from ..control import execute_plan
from ..robot.approval import Approval
from ..robot.itp_robot import RavenItpRobot
from ..tool import tool_of

__all__ = ["NotApproved", "send_plan", "cell_executor"]


class NotApproved(PermissionError):
    """The plan has no approval that matches it (it was changed after approval, or never approved)."""


def send_plan(robot: RavenItpRobot, plan, approval, *, tracker, sfe=None, **options):
    """Execute ``plan`` through the cell, if ``approval`` is its approval: the cell's one call.

    Checks the approval (:class:`NotApproved` when the plan is not, to the last bit, the one
    approved) and the via-points (ValueError for one that is not finite), moves to the start through the gate and runs the plan with move-check-correct
    (:func:`toolkit.control.execute_plan`, given ``sfe`` and ``**options``). Armed, ``tracker``
    is also the cell's own for the plan, so that the executor's checks and the cell's frames
    are one filter's. In a dry run the tracker is the cell's virtual one and no SFE correction is made. Returns the
    :class:`toolkit.control.Execution`; its ``reason`` starts with "refused:" when the gate,
    the tracker or an E-stop stopped it.
    """
    if not isinstance(robot, RavenItpRobot):
        raise TypeError(f"robot must be a RavenItpRobot (the cell), got {type(robot).__name__}")
    if not isinstance(approval, Approval):
        raise TypeError(f"approval must be a toolkit.robot.Approval, got {type(approval).__name__}")
    now = robot.time
    if not approval.matches(plan):
        robot.log.write(now, "refused", reason="plan does not match its approval", approval=approval.digest)
        robot.counts["refused"] += 1
        raise NotApproved(f"the plan does not match the approval by {approval.approved_by} at {approval.approved_at} "
                          f"(digest {approval.digest[:12]}...): it was changed after approval, or is another plan")
    for k, seg in enumerate(plan.segments):
        seg = np.asarray(seg, float).reshape(-1, 3) if np.size(seg) % 3 == 0 else np.full((1, 3), np.nan)
        bad = np.flatnonzero(~np.isfinite(seg).all(axis=1))
        if len(bad) or not len(seg):
            why = f"via-point {int(bad[0]) if len(bad) else 0} of segment {k} is not a finite 3-vector"
            robot.log.write(now, "refused", reason=why, approval=approval.digest)
            robot.counts["refused"] += 1
            raise ValueError(f"send_plan refuses the plan before any motion: {why}")
    robot.log.write(now, "plan", digest=approval.digest, approved_by=approval.approved_by,
                    approved_at=approval.approved_at, pattern=approval.pattern,
                    via_points=int(sum(len(np.asarray(s).reshape(-1, 3)) for s in plan.segments)),
                    dry_run=robot.dry_run)
    if robot.dry_run:
        tracker, sfe = robot.virtual_tracker(), None
    own, gate_tool = robot.tracker, robot.gate.tool
    if not robot.dry_run and tracker is not own:
        robot.tracker = tracker  # one tracker for the cell's frames and the executor's checks
    robot.gate.tool = tool_of(plan, options.get("tool"))  # the disc this plan was made for may not enter a zone
    try:
        ex = execute_plan(robot, tracker, plan, sfe=sfe, correct_with_sfe=sfe is not None, **options)
    finally:
        robot.tracker, robot.gate.tool = own, gate_tool
    robot.log.write(robot.time, "plan end", reason=ex.reason, detail=ex.detail, via_points=len(ex.via_points),
                    path_rms_mm=ex.path_rms_mm)
    return ex


def cell_executor(cell: RavenItpRobot):
    """An executor for :func:`toolkit.procedure.run_procedure`: each approved plan goes through
    :func:`send_plan` on ``cell``, with the decision's approval. A halt of the procedure
    (``cancel``) stops the cell's motion at once."""
    if not isinstance(cell, RavenItpRobot):
        raise TypeError(f"cell must be a RavenItpRobot, got {type(cell).__name__}")

    def execute(plan, approval, *, tracker, sfe=None, cancel=None, **options):
        if approval is None:
            cell.log.write(cell.time, "refused", reason="no approval")
            raise NotApproved("the plan has no approval: the cell executes only approved plans")
        done = threading.Event()
        if cancel is not None:
            def watch():
                while not done.is_set():
                    if cancel.wait(0.02):
                        cell.stop()
                        return
            threading.Thread(target=watch, name="cell-cancel", daemon=True).start()
        try:
            return send_plan(cell, plan, approval, tracker=tracker, sfe=sfe, cancel=cancel, **options)
        finally:
            done.set()

    return execute
