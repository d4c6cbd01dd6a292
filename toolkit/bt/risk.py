"""Probabilistic risk of a tree (thesis section 7.1.4).

Each node may carry its own ``failure_probability`` (and a ``severity``); nodes without one
never fail on their own. The probability that
a subtree fails follows from its leaves under each composite's semantics, assuming independent
failures; a node's own failure probability combines with its children's as one more
independent way to fail.
"""

from __future__ import annotations

from .composites import Parallel, Selector, Sequence
from .decorators import Inverter, Repeat, RepeatUntil, Timeout
from .recovery import Recovery

__all__ = ["failure_probability", "risk_table"]


def _own(node) -> float:
    return node.failure_probability or 0.0


def _combine(p_structure: float, p_own: float) -> float:
    return 1.0 - (1.0 - p_structure) * (1.0 - p_own)


def _parallel_success(q: list[float], fraction: float) -> float:
    """P(#successes / n > fraction) for independent successes with probabilities q (Poisson binomial)."""
    n = len(q)
    dist = [1.0] + [0.0] * n  # dist[k] = P(k successes so far)
    for qi in q:
        for k in range(n, 0, -1):
            dist[k] = dist[k] * (1 - qi) + dist[k - 1] * qi
        dist[0] *= 1 - qi
    return sum(p for k, p in enumerate(dist) if k / n > fraction)


def failure_probability(node) -> float:
    """Probability that ``node``'s subtree fails.

    - leaf: its own probability;
    - Sequence: any child fails; Selector: every child fails;
    - Parallel(S): the share of successes does not exceed S;
    - Inverter: 1 - p; Repeat(n): any of n runs fails; RepeatUntil: any of its
      ``expected_iterations`` runs fails; Timeout: the child's;
    - a Condition is a decision: give it the probability that it is false in the case at hand;
    - Recovery(C): main fails C + 1 times with each recovery succeeding, or a recovery fails:
      P(success) = (1 - p_m) * sum_{k=0..C} (p_m (1 - p_r))^k.

    Examples
    --------
    >>> from toolkit.bt import Action, Recovery, Sequence
    >>> a = Action("a", lambda bb: True, failure_probability=0.1)
    >>> b = Action("b", lambda bb: True, failure_probability=0.2)
    >>> round(failure_probability(Sequence("s", [a, b])), 6)  # 1 - 0.9 * 0.8
    0.28
    """
    kids = [failure_probability(c) for c in node.children]
    if isinstance(node, Sequence):
        ok = 1.0
        for p in kids:
            ok *= 1.0 - p
        p = 1.0 - ok
    elif isinstance(node, Selector):
        p = 1.0
        for k in kids:
            p *= k
    elif isinstance(node, Parallel):
        p = 1.0 - _parallel_success([1.0 - k for k in kids], node.success_fraction)
    elif isinstance(node, Inverter):
        p = 1.0 - kids[0]
    elif isinstance(node, Repeat):
        p = 1.0 - (1.0 - kids[0]) ** node.times
    elif isinstance(node, RepeatUntil):
        p = 1.0 - (1.0 - kids[0]) ** node.expected_iterations
    elif isinstance(node, Timeout):
        p = kids[0]
    elif isinstance(node, Recovery):
        pm, pr = kids
        ok = (1.0 - pm) * sum((pm * (1.0 - pr)) ** k for k in range(node.max_retries + 1))
        p = 1.0 - ok
    elif kids:  # an unknown composite: fails if any child fails
        ok = 1.0
        for k in kids:
            ok *= 1.0 - k
        p = 1.0 - ok
    else:
        p = 0.0
    return _combine(p, _own(node))


def risk_table(tree) -> list[dict]:
    """Per node: the failure probability of its subtree, its severity, and expected severity."""
    rows = []
    for node in tree.nodes:
        p = failure_probability(node)
        rows.append({"uid": node.uid, "node": node.name, "type": type(node).__name__, "p_fail": p,
                     "severity": node.severity, "expected_severity": None if node.severity is None else p * node.severity})
    return rows
