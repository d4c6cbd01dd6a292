"""The tree: ticking, the tick log, renderings and risk."""

from __future__ import annotations

import time

from .._validate import as_int
from .blackboard import Blackboard
from .keys import as_keys
from .log import LogEntry, TickLog
from .node import RUNNING, Context, Node
from .status import Status

__all__ = ["BehaviorTree", "LogEntry", "TickLog"]


class BehaviorTree:
    """A behavior tree: a root node, one blackboard, a tick log.

    Parameters
    ----------
    root : Node
    blackboard : Blackboard, optional
        A new empty one by default.
    tick_hz : float, optional
        ``run`` ticks at this rate (the thesis' root "generates enabling signal with a certain
        frequency"); None ticks as fast as possible.
    clock : callable
        Monotonic clock in seconds, for Timeout nodes (injectable for tests).
    inputs : sequence of str
        Keys the caller puts on the blackboard before running (besides what ``blackboard``
        holds): nodes that declare their keys (``reads=``, ``writes=``) may read them, though no
        node writes them. Every key a declaring node reads must be written by a node, held by
        the blackboard, or one of these; else the tree is not built (``ValueError``).
    log : bool
        Keep the tick log (default): at the end of every tick, each node whose status differs
        from the end of the previous tick, once, with the two statuses. A node that ran again
        to the same end (a leaf re-run by a sequence every tick) logs nothing, so a tree that
        waits logs nothing, and :meth:`TickLog.statuses_at` still replays every tick exactly.
        Long, fast runs that need no replay can turn it off.

    Examples
    --------
    >>> from toolkit.bt import Action, Sequence
    >>> tree = BehaviorTree(Sequence("procedure", [Action("scan", lambda bb: True), Action("plan", lambda bb: True)]))
    >>> tree.run()
    <Status.SUCCESS: 'SUCCESS'>
    >>> print(tree.to_ascii())
    -> procedure [SUCCESS]
        () scan [SUCCESS]
        () plan [SUCCESS]
    """

    def __init__(self, root: Node, *, blackboard: Blackboard | None = None, tick_hz: float | None = None,
                 clock=time.monotonic, log: bool = True, inputs=()):
        if not isinstance(root, Node):
            raise TypeError(f"root must be a Node, got {type(root).__name__}")
        if blackboard is not None and not isinstance(blackboard, Blackboard):
            raise TypeError(f"blackboard must be a Blackboard, got {type(blackboard).__name__}")
        if tick_hz is not None and (isinstance(tick_hz, bool) or not isinstance(tick_hz, (int, float)) or tick_hz <= 0):
            raise ValueError(f"tick_hz must be > 0 or None, got {tick_hz!r}")
        self.root = root
        self.tick_hz = tick_hz
        self._ctx = Context(blackboard, clock)
        self.log = TickLog()
        self._ctx.keep_log(self.log if log else None)
        self.nodes: list[Node] = []
        seen = set()
        for uid, node in enumerate(root.iterate()):
            if id(node) in seen:
                raise ValueError(f"node {node.name!r} appears twice in the tree; build a new node for each place")
            seen.add(id(node))
            node.uid = uid
            node._ctx = self._ctx
            self.nodes.append(node)
        self._check_keys(as_keys(inputs, "inputs"))

    def _check_keys(self, inputs: frozenset) -> None:
        """Every key a declaring node reads is written by a node, or there from the start."""
        declared = [n for n in self.nodes if n.declared]
        written = set().union(*(n.writes for n in declared)) if declared else set()
        held = set(self._ctx.blackboard.keys()) | set(inputs)
        for node in declared:
            missing = sorted(node.reads - written - held)
            if missing:
                raise ValueError(f"node {node.name!r} reads {', '.join(map(repr, missing))}, which no node of the tree "
                                 f"writes and the blackboard does not hold at the start "
                                 f"(written: {', '.join(sorted(written)) or 'none'})")

    def keys(self) -> dict:
        """The declared blackboard keys: ``{key: {"writers": [...], "readers": [...]}}`` by node
        name, in tree order; ``readers`` are the nodes that only read it (nodes that declare
        nothing are not in it)."""
        table: dict = {}
        for node in self.nodes:
            if not node.declared:
                continue
            for key in sorted(node.writes):
                table.setdefault(key, {"writers": [], "readers": []})["writers"].append(node.name)
            for key in sorted(node.reads - node.writes):
                table.setdefault(key, {"writers": [], "readers": []})["readers"].append(node.name)
        return dict(sorted(table.items()))

    @property
    def blackboard(self) -> Blackboard:
        return self._ctx.blackboard

    @property
    def tick_count(self) -> int:
        return self._ctx.tick

    @property
    def status(self) -> Status:
        return self.root.status

    def tick(self) -> Status:
        """Tick the root once."""
        ctx = self._ctx
        ctx.tick += 1
        ctx.now = time.time() - ctx.epoch
        ctx.active_tick = ctx.tick
        try:
            return self.root.tick()
        finally:
            ctx.active_tick = ctx.active_node = None
            ctx.flush()

    def run(self, max_ticks: int | None = None, *, on_tick=None) -> Status:
        """Tick until the root is not RUNNING (or ``max_ticks`` ticks), at ``tick_hz``.

        ``on_tick(tree)``, when given, is called after every tick (a live view, a monitor).
        """
        if on_tick is not None and not callable(on_tick):
            raise TypeError(f"on_tick must be callable, got {type(on_tick).__name__}")
        if max_ticks is not None:
            max_ticks = as_int(max_ticks, "max_ticks", min=1)
        period = None if self.tick_hz is None else 1.0 / self.tick_hz
        n = 0
        next_time = time.monotonic()
        while True:
            status = self.tick()
            n += 1
            if on_tick is not None:
                on_tick(self)
            if status is not RUNNING or (max_ticks is not None and n >= max_ticks):
                return status
            if period is not None:
                next_time += period
                delay = next_time - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                else:
                    next_time = time.monotonic()

    def reset(self) -> None:
        """Every node back to INVALID; RUNNING ones are abandoned (their ``terminate`` runs)."""
        self._ctx.active_node = None
        self.root.reset()
        self._ctx.flush()  # logged at the last tick

    def node(self, name: str) -> Node:
        """The first node with this name."""
        for n in self.nodes:
            if n.name == name:
                return n
        raise KeyError(f"no node named {name!r}; nodes: {[n.name for n in self.nodes]}")

    # ---------------------------------------------------------------- rendering

    def to_ascii(self, statuses: dict | None = None) -> str:
        """Indented text; ``statuses`` (uid -> Status, e.g. from ``log.statuses_at``) replays a past tick."""
        from .render import ascii_tree

        return ascii_tree(self, statuses)

    def to_html(self, statuses: dict | None = None, *, tick: int | None = None) -> str:
        """HTML for Jupyter: nodes coloured by status, action and logic nodes drawn apart (Fig. 2.4).

        For a replay pass ``statuses`` (from ``log.statuses_at(t)``) and ``tick=t``.
        """
        from .render import html_tree

        return html_tree(self, statuses, tick=tick)

    def to_dot(self, statuses: dict | None = None) -> str:
        """Graphviz DOT source."""
        from .render import dot_tree

        return dot_tree(self, statuses)

    def _repr_html_(self) -> str:
        return self.to_html()

    # ---------------------------------------------------------------- risk

    def risk(self) -> float:
        """Probability that the root fails, from the nodes' failure probabilities (thesis 7.1.4)."""
        from .risk import failure_probability

        return failure_probability(self.root)

    def risk_table(self) -> list[dict]:
        """Per node: its subtree's failure probability, its severity, and their product."""
        from .risk import risk_table

        return risk_table(self)
