"""Composite nodes: Sequence, Selector and Parallel (thesis section 2.3.1).

Sequence and Selector have memory by default: they resume at the child that was RUNNING, so
only the active nodes are updated (the thesis' efficiency change to the tree traversal).
With ``memory=False`` they are reactive: every tick starts again from the first child, and a
RUNNING child that is no longer reached is abandoned (and gets ``terminate``).
"""

from __future__ import annotations

from .node import FAILURE, INVALID, RUNNING, SUCCESS, Node
from .status import Status

__all__ = ["Sequence", "Selector", "Parallel"]


def _check_children(children, name):
    kids = list(children)
    for k in kids:
        if not isinstance(k, Node):
            raise TypeError(f"children of {name!r} must be nodes, got {type(k).__name__}")
    if not kids:
        raise ValueError(f"{name!r} needs at least one child")
    return kids


class _Composite(Node):
    kind = "logic"
    __slots__ = ("memory", "_index")

    def __init__(self, name: str, children, *, memory: bool = True, **kwargs):
        super().__init__(name, **kwargs)
        self.children = _check_children(children, name)
        self.memory = bool(memory)
        self._index = 0

    def initialise(self) -> None:
        self._index = 0

    def terminate(self, new_status: Status) -> None:
        for child in self.children:
            if child.status is RUNNING:
                child.stop(INVALID)

    def update(self) -> Status:
        """Tick children from the remembered one while they return ``_go_on``; else stop there."""
        go_on = self._go_on
        children = self.children
        i = self._index if self.memory else 0
        n = len(children)
        while i < n:
            status = children[i].tick()
            if status is go_on:
                i += 1
                continue
            self._index = i
            if not self.memory:
                self._abandon_after(i)
            return status
        self._index = 0
        return go_on  # every child returned it: SUCCESS for a sequence, FAILURE for a selector

    def _abandon_after(self, index: int) -> None:
        """Reactive mode: stop RUNNING children that this tick did not reach."""
        for child in self.children[index + 1:]:
            if child.status is RUNNING:
                child.stop(INVALID)


class Sequence(_Composite):
    """Ticks its children in order: SUCCESS iff all succeed; FAILURE at the first failure.

    Examples
    --------
    >>> from toolkit.bt import Action, BehaviorTree
    >>> seq = Sequence("steps", [Action("a", lambda bb: True), Action("b", lambda bb: False)])
    >>> BehaviorTree(seq).tick()
    <Status.FAILURE: 'FAILURE'>
    """

    symbol = "->"
    __slots__ = ()
    _go_on = SUCCESS  # a child with this status lets the sequence go on to the next


class Selector(_Composite):
    """Ticks its children in order: SUCCESS at the first success; FAILURE iff all fail."""

    symbol = "?"
    __slots__ = ()
    _go_on = FAILURE  # a child with this status lets the selector go on to the next


class Parallel(Node):
    """Ticks every unfinished child each tick (thesis: success iff the succeeded fraction > S).

    Returns SUCCESS as soon as the fraction of children that succeeded is greater than
    ``success_fraction`` (0 < S < 1), FAILURE as soon as that can no longer happen, and
    RUNNING otherwise. Children still RUNNING when it finishes are abandoned.
    """

    kind = "logic"
    symbol = "=>"
    __slots__ = ("success_fraction", "_done")

    def __init__(self, name: str, children, *, success_fraction: float, **kwargs):
        super().__init__(name, **kwargs)
        self.children = _check_children(children, name)
        if isinstance(success_fraction, bool) or not isinstance(success_fraction, (int, float)) \
                or not 0.0 < success_fraction < 1.0:
            raise ValueError(f"success_fraction must be in (0, 1), got {success_fraction!r}")
        self.success_fraction = float(success_fraction)
        self._done: dict[int, Status] = {}

    def initialise(self) -> None:
        self._done = {}

    def update(self) -> Status:
        n = len(self.children)
        for i, child in enumerate(self.children):
            if i not in self._done:
                status = child.tick()
                if status is SUCCESS or status is FAILURE:
                    self._done[i] = status
        succeeded = sum(1 for s in self._done.values() if s is SUCCESS)
        open_ = n - len(self._done)
        if succeeded / n > self.success_fraction:
            return SUCCESS
        if (succeeded + open_) / n <= self.success_fraction:
            return FAILURE
        return RUNNING

    def terminate(self, new_status: Status) -> None:
        for child in self.children:
            if child.status is RUNNING:
                child.stop(INVALID)
