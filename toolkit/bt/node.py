"""The node base class and the leaves: Action and Condition (thesis section 2.3.1).

Lifecycle, as in py_trees: when a node is ticked and was not RUNNING, ``initialise`` runs
first; then ``update`` returns the new status; when the node finishes (SUCCESS or FAILURE) or
is abandoned while RUNNING (its parent moved on, a timeout fired, the tree was reset),
``terminate(new_status)`` runs. Long actions (robot motion) start in ``initialise``, poll in
``update`` and cancel in ``terminate``.

An exception inside a hook never escapes: the node fails and keeps the traceback in
``error`` (thesis section 5.4: the tree must not crash).
"""

from __future__ import annotations

import time
import traceback

from .._validate import as_nonnegative_float, as_probability
from .blackboard import Blackboard
from .keys import BlackboardClient, as_keys
from .log import LogEntry
from .status import Status, as_status

__all__ = ["Node", "Action", "Condition", "Context"]

SUCCESS, FAILURE, RUNNING, INVALID = Status.SUCCESS, Status.FAILURE, Status.RUNNING, Status.INVALID
_entry = tuple.__new__  # builds a LogEntry without the Python-level NamedTuple constructor
_NO_CHANGES: dict = {}  # never written: its ``get`` is the no-op ``note`` of a tree without a log


class Context:
    """What the nodes of one tree share: the blackboard, the tick count, the log and the clock."""

    __slots__ = ("blackboard", "tick", "log", "changes", "note", "passed", "messages", "clock", "epoch", "now",
                 "active_tick", "active_node")

    def __init__(self, blackboard: Blackboard | None = None, clock=time.monotonic):
        self.blackboard = Blackboard() if blackboard is None else blackboard
        self.tick = 0
        # who is writing to the blackboard: the tick under way and the node being ticked (None between ticks)
        self.active_tick: int | None = None
        self.active_node: str | None = None
        self.blackboard.attribute_to(self)
        # nodes whose status changed during this tick: uid -> (node, status at the tick's start).
        # ``flush`` turns the net changes into log entries.
        self.changes: dict = {}
        # uid -> the SUCCESS or FAILURE a node reached during this tick and left again in it (a
        # node that failed and was restarted at once): the net change alone would hide them.
        self.passed: dict = {}
        self.keep_log(None)
        self.messages: dict = {}  # uid -> error message of a node that failed by an exception
        self.clock = clock
        self.epoch = time.time()
        self.now = 0.0  # seconds since epoch at the start of the current tick

    def keep_log(self, log: list | None) -> None:
        """Log status changes to ``log`` (a list of LogEntry, the tree's TickLog), or not (None).

        It sets ``note(uid, (node, old))``, the one call by which the engine records that a
        node's status is about to change from ``old``; the first change of a tick counts (the log
        keeps net changes, and the SUCCESS or FAILURE a node left again within the tick, see
        :meth:`flush`). With a log it is the changes dict's own ``setdefault``, else an empty
        dict's ``get``: either way no Python frame on the hot path.
        """
        self.log = log
        self.note = self.changes.setdefault if log is not None else _NO_CHANGES.get

    def leave(self, node: "Node") -> None:
        """Note that ``node`` leaves the SUCCESS or FAILURE it reached earlier in this tick."""
        if self.log is not None and node.uid in self.changes:
            self.passed.setdefault(node.uid, []).append(node.status)

    def flush(self) -> None:
        """Log every node whose status at the end of the tick differs from the start (or that failed
        by an exception), in the order they first changed; forget the tick's changes.

        A node that finished and was restarted or invalidated within the tick logs each step
        (RUNNING -> FAILURE, FAILURE -> INVALID): the failure is not lost in the net change.
        """
        changes = self.changes
        if not changes:
            return
        log, tick, now, messages, passed = self.log, self.tick, self.now, self.messages, self.passed
        for uid, (node, old) in changes.items():
            new = node.status
            if uid in passed:
                path = [old, *passed[uid], new]
                steps = [(a, b) for a, b in zip(path, path[1:]) if a is not b]
                for i, (a, b) in enumerate(steps):
                    message = messages.get(uid) if i == len(steps) - 1 else None
                    log.append(_entry(LogEntry, (tick, uid, node.name, a, b, now, message)))
            elif new is not old or uid in messages:
                log.append(_entry(LogEntry, (tick, uid, node.name, old, new, now, messages.get(uid))))
        changes.clear()
        messages.clear()
        passed.clear()


class Node:
    """Base class of every behavior-tree node.

    Parameters
    ----------
    name : str
        Shown in renderings and logs.
    failure_probability : float, optional
        Probability in [0, 1] that this node fails on its own (for :meth:`BehaviorTree.risk`,
        thesis section 7.1.4).
    severity : float, optional
        How bad such a failure is (any non-negative scale).

    Notes
    -----
    Subclasses override ``update`` (and optionally ``initialise`` and ``terminate``).
    """

    kind = "action"  # "action" for leaves, "logic" for composites and decorators (Fig. 2.4)
    symbol = "()"

    __slots__ = ("name", "status", "children", "failure_probability", "severity", "error", "uid", "_ctx", "reads",
                 "writes", "_client")

    def __init__(self, name: str, *, failure_probability: float | None = None, severity: float | None = None,
                 reads=None, writes=None):
        if not isinstance(name, str) or not name:
            raise TypeError(f"name must be a non-empty str, got {name!r}")
        self.name = name
        # the blackboard keys the node reads and writes (toolkit.bt.keys); None for both: undeclared
        self.reads = as_keys(reads, "reads")
        self.writes = as_keys(writes, "writes")
        if (self.reads is None) != (self.writes is None):
            self.reads, self.writes = self.reads or frozenset(), self.writes or frozenset()
        self._client = None
        self.status = INVALID
        self.children: list[Node] = []
        self.failure_probability = (None if failure_probability is None
                                    else as_probability(failure_probability, "failure_probability"))
        self.severity = None if severity is None else as_nonnegative_float(severity, "severity")
        self.error: str | None = None
        self.uid: int | None = None
        self._ctx: Context | None = None

    # ---------------------------------------------------------------- hooks

    def initialise(self) -> None:
        """Called before the first ``update`` of a run (when the node was not RUNNING)."""

    def update(self) -> Status:
        """Do one step of work and return the new status."""
        raise NotImplementedError(f"{type(self).__name__} must implement update()")

    def terminate(self, new_status: Status) -> None:
        """Called when the node finishes or is abandoned (``new_status`` INVALID): clean up, cancel."""

    # ---------------------------------------------------------------- machinery

    @property
    def declared(self) -> bool:
        """Whether the node declares the blackboard keys it reads and writes."""
        return self.reads is not None

    def board(self):
        """The blackboard as this node may use it: the tree's, or for a node that declares its
        keys, a :class:`~toolkit.bt.keys.BlackboardClient` limited to them."""
        bb = self._ctx.blackboard
        if self.reads is None:
            return bb
        client = self._client
        if client is None or client._bb is not bb:
            client = self._client = BlackboardClient(bb, self.name, self.reads, self.writes)
        return client

    @property
    def blackboard(self) -> Blackboard:
        """The blackboard of the tree this node belongs to."""
        if self._ctx is None:
            self._ctx = Context()
        return self._ctx.blackboard

    def tick(self) -> Status:
        """Tick the node once and return its new status."""
        ctx = self._ctx
        if ctx is None:
            ctx = self._ctx = Context()
        ctx.active_node = self.name
        if self.status is not RUNNING:
            self.error = None
            for child in self.children:  # a new run: what happened in the last one is gone
                old = child.status
                if old is not INVALID:
                    if old is RUNNING or child.children:
                        child.stop(INVALID)
                    else:  # a finished leaf: just invalidate it
                        ctx.leave(child)
                        ctx.note(child.uid, (child, old))
                        child.status = INVALID
            try:
                self.initialise()
            except Exception:
                return self._fail_with_traceback()
        try:
            new = self.update()
            ctx.active_node = self.name  # children may have changed it
            if new.__class__ is not Status:
                new = as_status(new, f"{type(self).__name__} {self.name!r}.update()")
        except Exception:
            return self._fail_with_traceback()
        if new is not RUNNING:
            try:
                self.terminate(new)
            except Exception:
                return self._fail_with_traceback(terminated=True)
        old = self.status
        if new is not old:
            if old is not RUNNING and old is not INVALID:  # finished earlier in this tick, restarted
                ctx.leave(self)
            ctx.note(self.uid, (self, old))
            self.status = new
        return new

    def _fail_with_traceback(self, *, terminated: bool = False) -> Status:
        self.error = traceback.format_exc()
        if not terminated:
            try:
                self.terminate(FAILURE)
            except Exception:
                self.error += "\nwhile terminating:\n" + traceback.format_exc()
        self._record(FAILURE, message=self.error.strip().splitlines()[-1])
        return FAILURE

    def _record(self, new: Status, message: str | None = None) -> None:
        ctx = self._ctx
        if ctx is not None:
            ctx.note(self.uid, (self, self.status))
            if message is not None and ctx.log is not None:
                ctx.messages[self.uid] = message
        self.status = new

    def stop(self, new_status: Status = INVALID) -> None:
        """Set ``new_status``, calling ``terminate`` if the node was RUNNING.

        Stopping to INVALID invalidates the whole subtree (RUNNING nodes in it are abandoned
        and get ``terminate``); stopping to SUCCESS or FAILURE abandons RUNNING children only.
        """
        invalid = new_status is INVALID
        for child in self.children:
            st = child.status
            if st is RUNNING or (invalid and st is not INVALID):
                child.stop(INVALID)
        old = self.status
        if old is RUNNING:
            try:
                self.terminate(new_status)
            except Exception:
                self.error = traceback.format_exc()
        if old is not new_status:
            if self._ctx is not None:
                if old is not RUNNING and old is not INVALID:
                    self._ctx.leave(self)
                self._ctx.note(self.uid, (self, old))
            self.status = new_status

    def reset(self) -> None:
        """Set this node and all below it to INVALID (abandoning any that are RUNNING)."""
        for child in self.children:
            child.reset()
        self.stop(INVALID)

    def iterate(self):
        """This node and every node below it, depth first (pre-order)."""
        yield self
        for child in self.children:
            yield from child.iterate()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, status={self.status.value})"


class Action(Node):
    """A leaf that calls ``fn(blackboard)`` each tick.

    ``fn`` returns a Status, or a bool (True: SUCCESS, False: FAILURE). An exception inside it
    makes the node fail, with the traceback kept in ``error``. For long, cancellable work pass
    ``initialise(blackboard)`` (start it) and ``terminate(blackboard, new_status)`` (cancel it if
    ``new_status`` is INVALID), and have ``fn`` poll it, returning RUNNING until done.

    Examples
    --------
    >>> from toolkit.bt import BehaviorTree
    >>> tree = BehaviorTree(Action("count", lambda bb: bb.update(n=bb.get("n", 0) + 1) or True))
    >>> tree.tick(), tree.blackboard["n"]
    (<Status.SUCCESS: 'SUCCESS'>, 1)
    """

    __slots__ = ("fn", "_on_initialise", "_on_terminate")

    def __init__(self, name: str, fn, *, initialise=None, terminate=None, **kwargs):
        super().__init__(name, **kwargs)
        for label, f in (("fn", fn), ("initialise", initialise), ("terminate", terminate)):
            if f is not None and not callable(f):
                raise TypeError(f"{label} must be callable, got {type(f).__name__}")
        if fn is None:
            raise TypeError("fn must be callable, got None")
        self.fn = fn
        self._on_initialise = initialise
        self._on_terminate = terminate

    def initialise(self) -> None:
        if self._on_initialise is not None:
            self._on_initialise(self.board())

    def update(self) -> Status:
        result = self.fn(self._ctx.blackboard if self.reads is None else self.board())
        if result.__class__ is Status:
            return result
        return as_status(result, f"Action {self.name!r}")

    def terminate(self, new_status: Status) -> None:
        if self._on_terminate is not None:
            self._on_terminate(self.board(), new_status)


class Condition(Node):
    """A leaf that checks ``predicate(blackboard)``: SUCCESS when true, FAILURE when false."""

    symbol = "[?]"
    __slots__ = ("predicate",)

    def __init__(self, name: str, predicate, **kwargs):
        super().__init__(name, **kwargs)
        if not callable(predicate):
            raise TypeError(f"predicate must be callable, got {type(predicate).__name__}")
        self.predicate = predicate

    def update(self) -> Status:
        return SUCCESS if self.predicate(self._ctx.blackboard if self.reads is None else self.board()) else FAILURE
