"""Declared blackboard keys: each node says what it reads and writes, as py_trees' blackboard
clients and Nav2's ports do.

A node built with ``reads=`` and ``writes=`` (key names) sees the blackboard through a
:class:`BlackboardClient`: reading a key it did not declare, or writing one it may only read,
fails the node at once with :class:`UndeclaredKey`, naming the node and the key. A node that
declares nothing sees the whole blackboard, as before. When a tree is built,
:class:`~toolkit.bt.BehaviorTree` checks that every key a node reads is written by some node
of the tree, or held by the blackboard from the start (``inputs``): a misspelt key is an error
when the tree is made, not a failure minutes into a run.

Examples
--------
>>> from toolkit.bt import Action, BehaviorTree, Sequence
>>> scan = Action("scan", lambda bb: bb.update(frames=[1, 2]) or True, writes=["frames"])
>>> plan = Action("plan", lambda bb: len(bb["frames"]) == 2, reads=["frames"])
>>> BehaviorTree(Sequence("procedure", [scan, plan])).run()
<Status.SUCCESS: 'SUCCESS'>
>>> BehaviorTree(Sequence("procedure", [Action("plan", lambda bb: True, reads=["frame"])]))
Traceback (most recent call last):
...
ValueError: node 'plan' reads 'frame', which no node of the tree writes and the blackboard does not hold at the start (written: none)
"""

from __future__ import annotations

from collections.abc import MutableMapping

__all__ = ["BlackboardClient", "UndeclaredKey", "as_keys"]


class UndeclaredKey(LookupError):
    """A node touched a blackboard key it did not declare (not a ``KeyError``, so that code
    looking a key up with a fallback does not swallow the mistake)."""


def as_keys(keys, name: str) -> frozenset | None:
    """``keys`` (an iterable of key names, or None: undeclared) as a frozenset of str."""
    if keys is None:
        return None
    if isinstance(keys, str):
        raise TypeError(f"{name} must be a sequence of key names, got the str {keys!r} (write [{keys!r}])")
    out = frozenset(keys)
    bad = [k for k in out if not isinstance(k, str) or not k]
    if bad:
        raise TypeError(f"{name} must hold non-empty str key names, got {bad[0]!r}")
    return out


class BlackboardClient(MutableMapping):
    """``blackboard`` as the node ``node`` sees it: only the keys it declared.

    Reads (``bb[k]``, ``get``, ``in``) are allowed for ``reads`` and ``writes``; writes and
    deletes (``bb[k] = v``, ``del``, ``update``, ``pop``, ``setdefault``) only for ``writes``.
    ``keys()`` and iteration list the declared keys the blackboard holds.
    """

    __slots__ = ("_bb", "node", "reads", "writes")

    def __init__(self, blackboard, node: str, reads: frozenset, writes: frozenset):
        self._bb = blackboard
        self.node = node
        self.reads = frozenset(reads) | frozenset(writes)
        self.writes = frozenset(writes)

    def _readable(self, key) -> None:
        if key not in self.reads:
            raise UndeclaredKey(f"node {self.node!r} reads {key!r}, which it does not declare "
                                f"(reads: {sorted(self.reads) or 'none'})")

    def _writable(self, key) -> None:
        if key not in self.writes:
            raise UndeclaredKey(f"node {self.node!r} writes {key!r}, which it does not declare "
                                f"(writes: {sorted(self.writes) or 'none'})")

    def __getitem__(self, key):
        self._readable(key)
        return self._bb[key]

    def __contains__(self, key) -> bool:
        self._readable(key)
        return key in self._bb

    def get(self, key, default=None):
        self._readable(key)
        return self._bb.get(key, default)

    def __setitem__(self, key, value) -> None:
        self._writable(key)
        self._bb[key] = value

    def __delitem__(self, key) -> None:
        self._writable(key)
        del self._bb[key]

    def __iter__(self):
        return iter(sorted(k for k in self.reads if k in self._bb))

    def __len__(self) -> int:
        return sum(1 for k in self.reads if k in self._bb)

    def __repr__(self) -> str:
        return f"BlackboardClient({self.node!r}, reads={sorted(self.reads)}, writes={sorted(self.writes)})"
