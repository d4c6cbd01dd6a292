"""Long actions that stay RUNNING across ticks (thesis §5.4: ROS action client and server).

:class:`WorkerAction` runs its job in a thread when the node starts, returns RUNNING while the
job runs (so the tree keeps ticking, and progress shows on the blackboard), and the job's
result when it ends. When the tree abandons the node (a halt, a reset, a parent that moved
on), the job's ``cancel`` event is set and the robot is told to stop, so the job ends within a
control cycle; the node waits for it before the tree goes on. An exception in the job fails
the node with its traceback, as any action's would.

The blackboard belongs to the tree's thread. A job reads it as it was when it started, plus
its own writes; its writes are queued and applied at the node's next tick, in the tree's
thread, so the blackboard's activity log names the node that wrote them.
"""

from __future__ import annotations

import queue
import threading

from ..bt import Action, BlackboardClient, Status

__all__ = ["WorkerAction"]

_DELETED = object()


class _Outbox:
    """The blackboard as a job sees it: reads fall through, writes wait for the tree's thread."""

    def __init__(self, blackboard):
        self._bb = blackboard
        self._own: dict = {}
        self.queue: queue.SimpleQueue = queue.SimpleQueue()

    def __getitem__(self, key):
        if key in self._own:
            value = self._own[key]
            if value is _DELETED:
                raise KeyError(f"blackboard has no key {key!r}")
            return value
        return self._bb[key]

    def __contains__(self, key) -> bool:
        if key in self._own:
            return self._own[key] is not _DELETED
        return key in self._bb

    def get(self, key, default=None):
        return self[key] if key in self else default

    def setdefault(self, key, default=None):
        if key not in self:
            self[key] = default
        return self[key]

    def __setitem__(self, key, value) -> None:
        self._own[key] = value
        self.queue.put((key, value))

    def __delitem__(self, key) -> None:
        if key not in self:
            raise KeyError(f"blackboard has no key {key!r} to delete")
        self._own[key] = _DELETED
        self.queue.put((key, _DELETED))


class WorkerAction(Action):
    """An action whose ``job(blackboard, cancel) -> bool`` runs in a worker thread.

    Parameters
    ----------
    name : str
    job : callable
        ``job(blackboard, cancel)``; ``cancel`` is a ``threading.Event`` it must honour. It
        returns True (SUCCESS) or False (FAILURE), or raises.
    on_cancel : callable, optional
        Called (in the tree's thread) when the node is abandoned, after ``cancel`` is set:
        typically ``robot.stop``.
    join_s : float
        How long an abandoned node waits for its job to end.
    """

    def __init__(self, name: str, job, *, on_cancel=None, join_s: float = 30.0, **kwargs):
        if not callable(job):
            raise TypeError(f"job must be callable, got {type(job).__name__}")
        self.job = job
        self.on_cancel = on_cancel
        self.join_s = float(join_s)
        self._thread = None
        self._cancel = threading.Event()
        self._result = None
        self._error = None
        super().__init__(name, self._poll, **kwargs)

    def initialise(self) -> None:
        self._cancel = threading.Event()
        self._result, self._error = None, None
        bb = self._outbox = _Outbox(self._ctx.blackboard)
        if self.declared:  # the job sees only the keys the node declares, as the node itself does
            bb = BlackboardClient(bb, self.name, self.reads, self.writes)

        def run():
            try:
                self._result = bool(self.job(bb, self._cancel))
            except BaseException as exc:  # handed to the tree's thread, which fails the node
                self._error = exc

        self._thread = threading.Thread(target=run, name=f"worker: {self.name}", daemon=True)
        self._thread.start()

    def _deliver(self, bb) -> None:
        box = getattr(self, "_outbox", None)
        while box is not None and not box.queue.empty():
            key, value = box.queue.get()
            if value is _DELETED:
                if key in bb:
                    del bb[key]
            else:
                bb[key] = value

    def _poll(self, bb) -> Status:
        alive = self.working
        self._deliver(bb)
        if alive:
            return Status.RUNNING
        if self._error is not None:
            raise self._error
        return Status.SUCCESS if self._result else Status.FAILURE

    def terminate(self, new_status: Status) -> None:
        if new_status is Status.INVALID and self.working:
            self._cancel.set()
            if self.on_cancel is not None:
                self.on_cancel()
            self._thread.join(self.join_s)
        self._deliver(self._ctx.blackboard)

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    @property
    def working(self) -> bool:
        """Is the job still running in its worker thread?"""
        return self._thread is not None and self._thread.is_alive()
