"""Decorators: Repeat, RepeatUntil (the thesis' decorator), Inverter and Timeout."""

from __future__ import annotations

from .._validate import as_int
from .node import FAILURE, INVALID, RUNNING, SUCCESS, Node
from .status import Status

__all__ = ["Repeat", "RepeatUntil", "Inverter", "Timeout"]


class _Decorator(Node):
    kind = "logic"
    symbol = "<>"
    __slots__ = ()

    def __init__(self, name: str, child: Node, **kwargs):
        super().__init__(name, **kwargs)
        if not isinstance(child, Node):
            raise TypeError(f"child of {name!r} must be a node, got {type(child).__name__}")
        self.children = [child]

    @property
    def child(self) -> Node:
        return self.children[0]

    def terminate(self, new_status: Status) -> None:
        if self.children[0].status is RUNNING:
            self.children[0].stop(INVALID)


class Repeat(_Decorator):
    """Run the child to SUCCESS ``times`` times (RUNNING in between); FAILURE as soon as it fails."""

    __slots__ = ("times", "count")

    def __init__(self, name: str, child: Node, *, times: int, **kwargs):
        super().__init__(name, child, **kwargs)
        self.times = as_int(times, "times", min=1)
        self.count = 0

    def initialise(self) -> None:
        self.count = 0

    def update(self) -> Status:
        status = self.children[0].tick()
        if status is SUCCESS:
            self.count += 1
            return SUCCESS if self.count >= self.times else RUNNING
        return status


class RepeatUntil(_Decorator):
    """Execute the child until a condition is satisfied (the thesis' decorator, section 2.3.1).

    After each SUCCESS of the child, ``condition(blackboard)`` is checked: true gives SUCCESS,
    false runs the child again (RUNNING meanwhile). A child FAILURE is FAILURE. With
    ``max_iterations``, the node fails once the child has succeeded that often without the
    condition holding, so it never loops forever. ``expected_iterations`` is how many runs of
    the child :meth:`BehaviorTree.risk` assumes (the number of runs depends on the data).
    """

    __slots__ = ("condition", "max_iterations", "iterations", "expected_iterations")

    def __init__(self, name: str, child: Node, condition, *, max_iterations: int | None = None,
                 expected_iterations: int = 1, **kwargs):
        super().__init__(name, child, **kwargs)
        if not callable(condition):
            raise TypeError(f"condition must be callable, got {type(condition).__name__}")
        self.condition = condition
        self.max_iterations = None if max_iterations is None else as_int(max_iterations, "max_iterations", min=1)
        self.expected_iterations = as_int(expected_iterations, "expected_iterations", min=1)
        self.iterations = 0

    def initialise(self) -> None:
        self.iterations = 0

    def update(self) -> Status:
        status = self.children[0].tick()
        if status is not SUCCESS:
            return status
        self.iterations += 1
        if self.condition(self.board()):
            return SUCCESS
        if self.max_iterations is not None and self.iterations >= self.max_iterations:
            return FAILURE
        return RUNNING


class Inverter(_Decorator):
    """SUCCESS <-> FAILURE; RUNNING stays RUNNING."""

    __slots__ = ()

    def update(self) -> Status:
        status = self.children[0].tick()
        if status is SUCCESS:
            return FAILURE
        if status is FAILURE:
            return SUCCESS
        return status


class Timeout(_Decorator):
    """FAILURE (abandoning the child) when the child is still RUNNING ``seconds`` after it started."""

    __slots__ = ("seconds", "_deadline")

    def __init__(self, name: str, child: Node, *, seconds: float, **kwargs):
        super().__init__(name, child, **kwargs)
        if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not seconds > 0:
            raise ValueError(f"seconds must be > 0, got {seconds!r}")
        self.seconds = float(seconds)
        self._deadline = 0.0

    def initialise(self) -> None:
        self._deadline = self._ctx.clock() + self.seconds

    def update(self) -> Status:
        status = self.children[0].tick()
        if status is RUNNING and self._ctx.clock() >= self._deadline:
            self.children[0].stop(INVALID)
            return FAILURE
        return status
