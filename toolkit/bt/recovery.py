"""The Recovery node, thesis Algorithm 1 (section 2.3.1, Fig. 2.2).

Two children: ``main``, the treatment procedure, and ``recovery``, which brings the robot back
to safety and prepares another attempt. It returns SUCCESS as soon as main succeeds. When main
fails, it executes recovery and counts one. If recovery succeeds and the count is at most C
(``max_retries``), it executes main again and returns RUNNING. It returns FAILURE if recovery
fails or the count exceeds C. A RUNNING child makes it RUNNING.

So when main always fails and recovery always succeeds, both run C + 1 times, and the last
recovery leaves the robot safe before the node fails.
"""

from __future__ import annotations

from .._validate import as_int
from .node import FAILURE, INVALID, RUNNING, SUCCESS, Node
from .status import Status

__all__ = ["Recovery"]


class Recovery(Node):
    """Recovery(name, main, recovery, *, max_retries): thesis Algorithm 1.

    Examples
    --------
    >>> from toolkit.bt import Action, BehaviorTree
    >>> calls = {"main": 0, "recover": 0}
    >>> def main(bb):
    ...     calls["main"] += 1
    ...     return False
    >>> def recover(bb):
    ...     calls["recover"] += 1
    ...     return True
    >>> tree = BehaviorTree(Recovery("r", Action("main", main), Action("recover", recover), max_retries=2))
    >>> tree.run(), calls
    (<Status.FAILURE: 'FAILURE'>, {'main': 3, 'recover': 3})
    """

    kind = "logic"
    symbol = "(-)"
    __slots__ = ("max_retries", "counter", "_phase", "_main_result")

    def __init__(self, name: str, main: Node, recovery: Node, *, max_retries: int, **kwargs):
        super().__init__(name, **kwargs)
        for label, child in (("main", main), ("recovery", recovery)):
            if not isinstance(child, Node):
                raise TypeError(f"{label} of {name!r} must be a node, got {type(child).__name__}")
        max_retries = as_int(max_retries, "max_retries", min=0)
        self.children = [main, recovery]
        self.max_retries = max_retries
        self.counter = 0
        self._phase = "main"
        self._main_result: Status | None = None

    @property
    def main(self) -> Node:
        return self.children[0]

    @property
    def recovery(self) -> Node:
        return self.children[1]

    def initialise(self) -> None:
        self.counter = 0
        self._phase = "main"
        self._main_result = None

    def update(self) -> Status:
        main, recovery = self.children
        if self._phase == "recovery":  # recovery was RUNNING: resume it (line 12)
            return self._after_recovery(recovery.tick())
        # lines 1-5: the state of main; main executed at the end of the previous tick (line 8)
        # is read, not executed again
        state = self._main_result if self._main_result is not None else main.tick()
        self._main_result = None
        if state is SUCCESS:
            return SUCCESS
        if state is RUNNING:
            return RUNNING
        # line 6: execute(recovery); counter++
        self.counter += 1
        self._phase = "recovery"
        return self._after_recovery(recovery.tick())

    def _after_recovery(self, state: Status) -> Status:
        if state is RUNNING:  # line 12
            return RUNNING
        if state is SUCCESS and self.counter <= self.max_retries:  # lines 7-9
            self._phase = "main"
            result = self.children[0].tick()
            self._main_result = None if result is RUNNING else result
            return RUNNING
        return FAILURE  # line 10: recovery failed, or counter > C

    def terminate(self, new_status: Status) -> None:
        for child in self.children:
            if child.status is RUNNING:
                child.stop(INVALID)
