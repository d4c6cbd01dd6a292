"""A small behavior-tree engine for medical automation (thesis chapter 2), standard library only.

Nodes return a :class:`Status`. The leaves are :class:`Action` and :class:`Condition`. The
composites are :class:`Sequence` and :class:`Selector` (with memory) and :class:`Parallel`
(success fraction S). The decorators are :class:`Repeat`, :class:`RepeatUntil`,
:class:`Inverter` and :class:`Timeout`. :class:`Recovery` is the thesis' node (Algorithm 1).
A :class:`BehaviorTree` ticks its root with one :class:`Blackboard` (a node that declares the
keys it reads and writes sees it through a :class:`BlackboardClient`, and the tree checks the
declarations when it is built), logs every status change
(:class:`TickLog`, JSON lines), renders as text, HTML and DOT, and computes its failure
probability (section 7.1.4).
"""

from .blackboard import Activity, Blackboard
from .keys import BlackboardClient, UndeclaredKey
from .composites import Parallel, Selector, Sequence
from .decorators import Inverter, Repeat, RepeatUntil, Timeout
from .node import Action, Condition, Node
from .recovery import Recovery
from .status import Status
from .log import LogEntry, TickLog
from .tree import BehaviorTree

__all__ = [
    "Action",
    "Activity",
    "BehaviorTree",
    "Blackboard",
    "BlackboardClient",
    "Condition",
    "Inverter",
    "LogEntry",
    "Node",
    "Parallel",
    "Recovery",
    "Repeat",
    "RepeatUntil",
    "Selector",
    "Sequence",
    "Status",
    "TickLog",
    "Timeout",
    "UndeclaredKey",
]
