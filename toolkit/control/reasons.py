"""Why a move and an execution ended: two enums, compared by member, never by spelling.

Each is a ``StrEnum``, so a reason prints, logs and stores (JSON, Parquet) as its plain text
("markers lost") and still equals it. What varies from one stop to the next (which motion the
robot refused, and why) is not in the reason but in the result's ``detail``.

Examples
--------
>>> MoveReason.MARKERS_LOST == "markers lost", str(ExecutionReason.REFUSED)
(True, 'refused')
>>> MoveReason.STOPPED.ends_execution, MoveReason.MAX_CORRECTIONS.ends_execution
(True, False)
>>> ExecutionReason.of_move(MoveReason.MARKERS_LOST)
<ExecutionReason.MARKERS_LOST: 'markers lost'>
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["ExecutionReason", "MoveReason"]


class MoveReason(StrEnum):
    """Why :func:`~toolkit.control.move_check_correct` ended (``MoveResult.reason``)."""

    REACHED = "reached"  # the tracked tip within the sphere
    MAX_CORRECTIONS = "max corrections"  # still outside after the last correction: the path goes on
    MARKERS_LOST = "markers lost"  # too many frames in a row without every marker
    STOPPED = "stopped"  # should_stop() said so

    @property
    def ends_execution(self) -> bool:
        """Whether a plan's execution ends on it (the tracker lost, or a stop asked for)."""
        return self in (MoveReason.MARKERS_LOST, MoveReason.STOPPED)


class ExecutionReason(StrEnum):
    """Why :func:`~toolkit.control.execute_plan` ended (``Execution.reason``)."""

    DONE = "done"  # every via-point visited
    STOPPED = "stopped"  # a stop asked for (the surgeon's halt, the tree's cancel)
    MARKERS_LOST = "markers lost"  # the tracker lost the adapter; ``detail`` says where
    REFUSED = "refused"  # the robot refused a motion (its gate, an E-stop); ``detail`` says why

    @classmethod
    def of_move(cls, reason: MoveReason) -> "ExecutionReason":
        """The execution's reason for a move that ended it (``reason.ends_execution``)."""
        if reason == MoveReason.STOPPED:
            return cls.STOPPED
        if reason == MoveReason.MARKERS_LOST:
            return cls.MARKERS_LOST
        raise ValueError(f"reason must end an execution (markers lost or stopped), got {reason!r}")
