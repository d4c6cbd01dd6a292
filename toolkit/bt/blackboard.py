"""The blackboard: the procedure's shared data store (thesis section 2.3.1, Fig. 2.3).

A dict-like hash table that the leaves read and write. Every write and delete is recorded in
``activity``, with the node that made it and the tick it happened in, so a run can be audited.
"""

from __future__ import annotations

from collections.abc import MutableMapping
from typing import NamedTuple

__all__ = ["Blackboard", "Activity"]


class Activity(NamedTuple):
    """One write or delete on the blackboard.

    ``node`` is the name of the node being ticked when it happened (None outside a tick) and
    ``tick`` the tree's tick count then (None outside a tree).
    """

    tick: int | None
    node: str | None
    key: str
    operation: str  # "write" or "delete"


_new = tuple.__new__  # builds an Activity without the Python-level NamedTuple constructor


class Blackboard(MutableMapping):
    """A dict-like store with an activity log.

    Examples
    --------
    >>> bb = Blackboard({"plans": []})
    >>> bb["residues"] = 2
    >>> "residues" in bb, bb.get("missing", 0), sorted(bb.keys())
    (True, 0, ['plans', 'residues'])
    >>> del bb["plans"]
    >>> [(a.key, a.operation) for a in bb.activity]
    [('plans', 'write'), ('residues', 'write'), ('plans', 'delete')]
    """

    __slots__ = ("_data", "activity", "_writer")

    def __init__(self, data=None, /, **kwargs):
        self._data: dict = {}
        self.activity: list[Activity] = []
        self._writer = None
        if data is not None:
            self.update(data)
        if kwargs:
            self.update(kwargs)

    def __getitem__(self, key):
        try:
            return self._data[key]
        except KeyError:
            raise KeyError(f"blackboard has no key {key!r} (keys: {sorted(map(str, self._data))})") from None

    def attribute_to(self, writer) -> None:
        """Attribute every later write and delete to ``writer``, or to no one (None).

        ``writer`` is read at each write: its ``active_tick`` (the tick count while a tick runs,
        else None) and ``active_node`` (the name of the node being ticked, else None). A tree's
        :class:`~toolkit.bt.node.Context` is one, and binds its blackboard this way.
        """
        if writer is not None and not (hasattr(writer, "active_tick") and hasattr(writer, "active_node")):
            raise TypeError(f"writer must have active_tick and active_node attributes (a bt Context) or be None, "
                            f"got {type(writer).__name__}")
        self._writer = writer

    def _record(self, key, operation: str) -> None:
        w = self._writer
        stamp = (None, None) if w is None else (w.active_tick, w.active_node)
        self.activity.append(_new(Activity, (*stamp, key, operation)))

    def __setitem__(self, key, value) -> None:
        self._data[key] = value
        self._record(key, "write")

    def __delitem__(self, key) -> None:
        try:
            del self._data[key]
        except KeyError:
            raise KeyError(f"blackboard has no key {key!r} to delete") from None
        self._record(key, "delete")

    def __iter__(self):
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __contains__(self, key) -> bool:
        return key in self._data

    def __repr__(self) -> str:
        return f"Blackboard({self._data!r})"

    def writes_by(self, node: str) -> list[Activity]:
        """Every write and delete a node made."""
        return [a for a in self.activity if a.node == node]
