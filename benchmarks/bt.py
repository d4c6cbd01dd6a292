"""Behavior-tree tick rate against py_trees 2.6, side by side in one run.

Two trees, each built in both engines with the same structure and the same leaf outcomes:

* a 20-leaf sequence of instantly successful actions (the whole tree runs every tick);
* the thesis' procedure tree (the structure of Fig. 2.4, ``toolkit.bt.demo.thesis_procedure_tree``)
  with instant leaves: actions succeed, the area condition is false. py_trees has no Recovery
  node and no fractional Parallel, so its copy uses the nearest standard nodes: a Selector over
  main and recovery, and a Parallel that succeeds on all.

A third row keeps the execute action RUNNING, as during a robot motion: there only the active
path is ticked (the thesis' traversal with memory), which is where a real procedure spends
nearly all of its ticks. Both engines tick with status-change bookkeeping. Ours keeps its tick log by default; the
"no log" column turns it off. Timing is the best of 15 interleaved rounds, because these
machines are shared and noisy. The goal is at least 5x py_trees' tick rate.
Run: ``.venv/bin/python benchmarks/bt.py``.
"""

from __future__ import annotations

import time

import py_trees

from toolkit.bt import Action, BehaviorTree, Status
from toolkit.bt.demo import thesis_procedure_tree


def ours_sequence(log=True):
    from toolkit.bt import Sequence

    return BehaviorTree(Sequence("s", [Action(f"a{i}", lambda bb: Status.SUCCESS) for i in range(20)]), log=log)


def theirs_sequence():
    root = py_trees.composites.Sequence("s", memory=True,
                                        children=[py_trees.behaviours.Success(f"a{i}") for i in range(20)])
    tree = py_trees.trees.BehaviourTree(root)
    tree.setup()
    return tree


def _instant(node):
    """The same structure with every action succeeding at once and every condition false:
    equal leaf work in both engines, so the ratio measures the engines."""
    from toolkit.bt import Condition, Node, Parallel, Recovery, RepeatUntil, Selector, Sequence

    kids = [_instant(c) for c in node.children]
    if isinstance(node, Sequence):
        return Sequence(node.name, kids)
    if isinstance(node, Selector):
        return Selector(node.name, kids)
    if isinstance(node, Parallel):
        return Parallel(node.name, kids, success_fraction=node.success_fraction)
    if isinstance(node, RepeatUntil):
        return RepeatUntil(node.name, kids[0], lambda bb: True)
    if isinstance(node, Recovery):
        return Recovery(node.name, kids[0], kids[1], max_retries=node.max_retries)
    if isinstance(node, Condition):
        return Condition(node.name, lambda bb: False)
    assert isinstance(node, Node) and not kids
    return Action(node.name, lambda bb: Status.SUCCESS)


def ours_procedure(log=True, executing=False):
    """Fig. 2.4's structure (from the notebook's tree) with instant leaves; with ``executing``
    the execute action stays RUNNING, as during a robot motion."""
    root = _instant(thesis_procedure_tree().root)
    tree = BehaviorTree(root, log=log)
    if executing:
        tree.node("execute").fn = lambda bb: Status.RUNNING
    return tree


def theirs_procedure(executing=False):
    B = py_trees.behaviours
    C = py_trees.composites

    def seq(name, kids):
        return C.Sequence(name, memory=True, children=kids)

    planning = seq("plan generation", [
        B.Success("contour smoothing"),
        C.Selector("plan by area", memory=True, children=[
            seq("small residue", [B.Failure("area <= A_t"), B.Success("small area planning")]),
            C.Parallel("big residue", policy=py_trees.common.ParallelPolicy.SuccessOnAll(),
                       children=[B.Success("zigzag planning"), B.Success("contour-parallel planning"),
                                 B.Success("mixed planning")]),
        ]),
    ])
    cycle = seq("treatment cycle", [
        B.Success("scanning"),
        seq("model creation", [B.Success("3D reconstruction"), B.Success("tumor localization")]),
        planning, B.Success("select"), (B.Running if executing else B.Success)("execute"), B.Success("check"),
    ])
    main = py_trees.decorators.Repeat("until no tumor is left", cycle, num_success=1)
    recovery = seq("recovery", [B.Success("blackboard cleaning"), B.Success("robot initialisation")])
    tree = py_trees.trees.BehaviourTree(C.Selector("ablation procedure", memory=True, children=[main, recovery]))
    tree.setup()
    return tree


def per_tick(tick, n=300):
    t0 = time.perf_counter()
    for _ in range(n):
        tick()
    return (time.perf_counter() - t0) / n


def compare(name, ours, ours_nolog, theirs, rounds=15):
    best = {"ours": 1.0, "nolog": 1.0, "py_trees": 1.0}
    for fn in (ours.tick, ours_nolog.tick, theirs.tick):
        per_tick(fn, 50)  # warm up
    for _ in range(rounds):
        best["ours"] = min(best["ours"], per_tick(ours.tick))
        best["nolog"] = min(best["nolog"], per_tick(ours_nolog.tick))
        best["py_trees"] = min(best["py_trees"], per_tick(theirs.tick))
    print(f"{name:<34} {best['ours'] * 1e6:>9.1f} {best['nolog'] * 1e6:>9.1f} {best['py_trees'] * 1e6:>10.1f}"
          f" {best['py_trees'] / best['ours']:>8.1f}x {best['py_trees'] / best['nolog']:>8.1f}x"
          f" {1 / best['ours']:>10,.0f}")


def main():
    print(f"{'tree':<34} {'ours us':>9} {'no log':>9} {'py_trees':>10} {'ratio':>9} {'no log':>9} {'ticks/s':>10}")
    compare("20-leaf sequence", ours_sequence(), ours_sequence(log=False), theirs_sequence())
    n_ours = len(ours_procedure().nodes)
    compare(f"procedure tree (Fig. 2.4, {n_ours} nodes)", ours_procedure(), ours_procedure(log=False),
            theirs_procedure())
    compare("procedure tree, during execution", ours_procedure(executing=True),
            ours_procedure(log=False, executing=True), theirs_procedure(executing=True))
    print("\nratio = py_trees time per tick / ours (higher is better); goal >= 5x")


if __name__ == "__main__":
    main()
