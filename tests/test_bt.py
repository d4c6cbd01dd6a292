"""Tests of the behavior-tree engine, in py_trees' manner: every node's status after every tick."""

import random

import py_trees
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolkit.bt import (
    Action,
    BehaviorTree,
    Blackboard,
    Condition,
    Inverter,
    Node,
    Parallel,
    Recovery,
    Repeat,
    RepeatUntil,
    Selector,
    Sequence,
    Status,
    TickLog,
    Timeout,
    UndeclaredKey,
)

S, F, R, I = Status.SUCCESS, Status.FAILURE, Status.RUNNING, Status.INVALID


class Scripted(Action):
    """A leaf that returns the statuses of its script, one per update, then ``eventually``."""

    def __init__(self, name, script, eventually=S, **kwargs):
        self.script = list(script)
        self.eventually = eventually
        self.calls = 0
        self.initialised = 0
        self.terminated = []
        super().__init__(name, self._next)

    def _next(self, bb):
        self.calls += 1
        return self.script.pop(0) if self.script else self.eventually

    def initialise(self):
        self.initialised += 1

    def terminate(self, new_status):
        self.terminated.append(new_status)


def statuses(tree):
    return {n.name: n.status for n in tree.nodes}


# ------------------------------------------------------------------ leaves and blackboard


def test_status_values_are_the_four_of_the_thesis():
    assert [s.value for s in Status] == ["SUCCESS", "FAILURE", "RUNNING", "INVALID"]


def test_action_maps_bools_and_statuses():
    tree = BehaviorTree(Sequence("s", [Action("t", lambda bb: True), Action("r", lambda bb: R)]))
    assert tree.tick() is R
    assert statuses(tree) == {"s": R, "t": S, "r": R}
    assert BehaviorTree(Action("f", lambda bb: False)).tick() is F


def test_exception_in_action_is_failure_with_traceback():
    def boom(bb):
        raise RuntimeError("robot lost")

    tree = BehaviorTree(Selector("sel", [Action("boom", boom), Action("fallback", lambda bb: True)]))
    assert tree.tick() is S  # the tree does not crash; the selector moves on
    node = tree.node("boom")
    assert node.status is F
    assert "RuntimeError: robot lost" in node.error and "Traceback" in node.error
    assert any(e.node == "boom" and e.message == "RuntimeError: robot lost" for e in tree.log)


def test_bad_return_value_is_failure_naming_the_action():
    tree = BehaviorTree(Action("odd", lambda bb: 42))
    assert tree.tick() is F
    assert "Action 'odd' must return a Status or a bool, got int" in tree.root.error


def test_exception_in_initialise_or_terminate_does_not_escape():
    class BadStart(Node):
        def initialise(self):
            raise ValueError("no robot")

        def update(self):
            return S

    class BadStop(Node):
        def update(self):
            return S

        def terminate(self, new_status):
            raise ValueError("cannot stop")

    for cls in (BadStart, BadStop):
        tree = BehaviorTree(cls("n"))
        assert tree.tick() is F
        assert "ValueError" in tree.root.error


def test_condition():
    tree = BehaviorTree(Condition("tumor left?", lambda bb: bb.get("tumor", 0) > 0))
    assert tree.tick() is F
    tree.blackboard["tumor"] = 2
    assert tree.tick() is S


def test_blackboard_behaves_as_a_dict():
    bb = Blackboard({"a": 1}, b=2)
    bb["c"] = 3
    bb.update({"d": 4}, e=5)
    assert dict(bb) == {"a": 1, "b": 2, "c": 3, "d": 4, "e": 5}
    assert "a" in bb and "z" not in bb and bb.get("z") is None and len(bb) == 5
    assert sorted(bb.keys()) == ["a", "b", "c", "d", "e"]
    del bb["a"]
    assert "a" not in bb
    with pytest.raises(KeyError, match="blackboard has no key 'zz'"):
        bb["zz"]
    with pytest.raises(KeyError, match="no key 'zz' to delete"):
        del bb["zz"]


def test_blackboard_activity_log_names_node_key_and_tick():
    bb = Blackboard()
    bb["before"] = 0  # outside any tick

    def scan(b):
        b["frames"] = 49
        return True

    def plan(b):
        b["plans"] = ["zigzag"]
        del b["frames"]
        return True

    tree = BehaviorTree(Sequence("proc", [Action("scan", scan), Action("plan", plan)]), blackboard=bb)
    tree.tick()
    tree.blackboard["after"] = 1
    log = [(a.tick, a.node, a.key, a.operation) for a in bb.activity]
    assert log == [
        (None, None, "before", "write"),
        (1, "scan", "frames", "write"),
        (1, "plan", "plans", "write"),
        (1, "plan", "frames", "delete"),
        (None, None, "after", "write"),
    ]
    assert [a.key for a in bb.writes_by("plan")] == ["plans", "frames"]


# ------------------------------------------------------------------ Sequence and Selector (memory)


def test_sequence_resumes_at_the_running_child():
    a, b, c = Scripted("a", []), Scripted("b", [R, R]), Scripted("c", [])
    tree = BehaviorTree(Sequence("seq", [a, b, c]))
    expected = [
        {"seq": R, "a": S, "b": R, "c": I},
        {"seq": R, "a": S, "b": R, "c": I},
        {"seq": S, "a": S, "b": S, "c": S},
    ]
    for want in expected:
        tree.tick()
        assert statuses(tree) == want
    assert (a.calls, b.calls, c.calls) == (1, 3, 1)  # only active nodes were updated
    tree.tick()  # a new run starts from the first child
    assert (a.calls, b.calls, c.calls) == (2, 4, 2)


def test_sequence_fails_at_the_first_failure():
    a, b, c = Scripted("a", []), Scripted("b", [F]), Scripted("c", [])
    tree = BehaviorTree(Sequence("seq", [a, b, c]))
    assert tree.tick() is F
    assert statuses(tree) == {"seq": F, "a": S, "b": F, "c": I}


def test_selector_resumes_and_stops_at_first_success():
    a, b, c = Scripted("a", [F]), Scripted("b", [R, S]), Scripted("c", [])
    tree = BehaviorTree(Selector("sel", [a, b, c]))
    tree.tick()
    assert statuses(tree) == {"sel": R, "a": F, "b": R, "c": I}
    tree.tick()
    assert statuses(tree) == {"sel": S, "a": F, "b": S, "c": I}
    assert a.calls == 1  # not re-checked while b was running (memory)


def test_selector_fails_when_all_fail():
    tree = BehaviorTree(Selector("sel", [Scripted("a", [F]), Scripted("b", [F])]))
    assert tree.tick() is F
    assert statuses(tree) == {"sel": F, "a": F, "b": F}


def test_reactive_selector_abandons_running_child_with_terminate():
    high = Scripted("high", [F, S])
    low = Scripted("low", [R, R, R])
    tree = BehaviorTree(Selector("sel", [high, low], memory=False))
    tree.tick()
    assert statuses(tree) == {"sel": R, "high": F, "low": R}
    tree.tick()  # high now succeeds: the selector moves on from low
    assert statuses(tree) == {"sel": S, "high": S, "low": I}
    assert low.terminated == [I]


# ------------------------------------------------------------------ Parallel


@pytest.mark.parametrize(
    "scripts, fraction, ticks",
    [
        # 3 children, S = 0.5: needs 2 successes (2/3 > 0.5)
        ([[S], [R, S], [R, R, S]], 0.5, [R, S]),
        # 2 children, S = 0.5: one success is 0.5, not greater; fails once the other fails
        ([[S], [R, F]], 0.5, [R, F]),
        # boundary: 4 children, S = 0.5, 2 succeed and 2 fail -> 0.5 is not > 0.5
        ([[S], [S], [F], [R, F]], 0.5, [R, F]),
        # fails as soon as success can no longer happen (2 of 3 failed, S = 0.5)
        ([[F], [F], [R, R, R, S]], 0.5, [F]),
        # S = 0.9 with 10 children: all 10 must succeed
        ([[S]] * 9 + [[R, S]], 0.9, [R, S]),
    ],
)
def test_parallel_thresholds(scripts, fraction, ticks):
    leaves = [Scripted(f"c{i}", s[:-1], eventually=s[-1]) for i, s in enumerate(scripts)]
    tree = BehaviorTree(Parallel("par", leaves, success_fraction=fraction))
    got = [tree.tick() for _ in ticks]
    assert got == ticks


def test_parallel_ticks_unfinished_children_and_stops_the_rest():
    fast, slow = Scripted("fast", [R, S]), Scripted("slow", [R, R, R, R])
    done = Scripted("done", [])
    tree = BehaviorTree(Parallel("par", [done, fast, slow], success_fraction=0.5))
    assert tree.tick() is R
    assert statuses(tree) == {"par": R, "done": S, "fast": R, "slow": R}
    assert tree.tick() is S  # done + fast = 2/3 > 0.5
    assert statuses(tree) == {"par": S, "done": S, "fast": S, "slow": I}
    assert done.calls == 1 and slow.terminated == [I]


def test_parallel_rejects_bad_fraction():
    for bad in (0.0, 1.0, 1.5, -0.1, True):
        with pytest.raises(ValueError, match=r"success_fraction must be in \(0, 1\)"):
            Parallel("p", [Action("a", lambda bb: True)], success_fraction=bad)


# ------------------------------------------------------------------ decorators


def test_repeat_counts_successes_and_fails_fast():
    leaf = Scripted("leaf", [])
    tree = BehaviorTree(Repeat("x3", leaf, times=3))
    assert [tree.tick() for _ in range(3)] == [R, R, S]
    assert leaf.calls == 3
    tree2 = BehaviorTree(Repeat("x3", Scripted("leaf", [S, F]), times=3))
    assert [tree2.tick() for _ in range(2)] == [R, F]


def test_repeat_until_condition():
    def work(bb):
        bb["n"] = bb.get("n", 0) + 1
        return True

    tree = BehaviorTree(RepeatUntil("until clean", Action("ablate", work), lambda bb: bb["n"] >= 3))
    assert [tree.tick() for _ in range(3)] == [R, R, S]
    assert tree.blackboard["n"] == 3
    bounded = BehaviorTree(RepeatUntil("bounded", Action("a", lambda bb: True), lambda bb: False, max_iterations=4))
    assert bounded.run() is F and bounded.tick_count == 4
    failing = BehaviorTree(RepeatUntil("f", Scripted("a", [F]), lambda bb: True))
    assert failing.tick() is F


def test_inverter():
    tree = BehaviorTree(Inverter("not", Scripted("a", [S, F, R])))
    assert [tree.tick() for _ in range(3)] == [F, S, R]


def test_timeout_fires_and_terminates_the_child():
    now = [0.0]
    leaf = Scripted("move", [R] * 10)
    tree = BehaviorTree(Timeout("2 s", leaf, seconds=2.0), clock=lambda: now[0])
    assert tree.tick() is R
    now[0] = 1.0
    assert tree.tick() is R
    now[0] = 2.5
    assert tree.tick() is F
    assert statuses(tree) == {"2 s": F, "move": I}
    assert leaf.terminated == [I]


def test_reset_abandons_running_nodes():
    leaf = Scripted("motion", [R, R, R])
    tree = BehaviorTree(Sequence("seq", [Action("ok", lambda bb: True), leaf]))
    tree.tick()
    assert leaf.status is R
    tree.reset()
    assert all(n.status is I for n in tree.nodes)
    assert leaf.terminated == [I]


def test_long_action_is_cancellable():
    events = []

    motion = Action(
        "move",
        lambda bb: R,
        initialise=lambda bb: events.append("start"),
        terminate=lambda bb, status: events.append(f"stop:{status.value}"),
    )
    now = [0.0]
    tree = BehaviorTree(Timeout("t", motion, seconds=1.0), clock=lambda: now[0])
    tree.tick()
    now[0] = 5.0
    tree.tick()
    assert events == ["start", "stop:INVALID"]


# ------------------------------------------------------------------ Recovery (Algorithm 1)


def reference_recovery(C, main_failures, recovery_fails_at):
    """Algorithm 1 as straight-line code: outcome and call counts."""
    main_calls = rec_calls = counter = 0
    while True:
        main_calls += 1
        if main_calls > main_failures:
            return S, main_calls, rec_calls
        rec_calls += 1
        counter += 1
        if recovery_fails_at == rec_calls or counter > C:
            return F, main_calls, rec_calls


@pytest.mark.parametrize("C", [0, 1, 3])
def test_recovery_call_counts(C):
    for main_failures in range(C + 3):
        for recovery_fails_at in [None, *range(1, C + 2)]:
            main = Scripted("main", [F] * main_failures, eventually=S)
            rec_script = [S] * ((recovery_fails_at or 99) - 1) + [F]
            rec = Scripted("recover", rec_script if recovery_fails_at else [], eventually=S)
            tree = BehaviorTree(Recovery("recovery", main, rec, max_retries=C))
            outcome = tree.run(max_ticks=100)
            want, main_calls, rec_calls = reference_recovery(C, main_failures, recovery_fails_at)
            case = (C, main_failures, recovery_fails_at)
            assert outcome is want, case
            assert (main.calls, rec.calls) == (main_calls, rec_calls), case


@pytest.mark.parametrize("C", [0, 1, 3])
def test_recovery_main_always_fails_both_run_c_plus_1_times(C):
    main = Scripted("main", [], eventually=F)
    rec = Scripted("recover", [], eventually=S)
    tree = BehaviorTree(Recovery("recovery", main, rec, max_retries=C))
    assert tree.run() is F
    assert main.calls == rec.calls == C + 1
    assert tree.blackboard is not None and rec.status is S  # the last recovery left the robot safe


def test_recovery_statuses_tick_by_tick():
    main = Scripted("main", [F, F, S])
    rec = Scripted("recover", [R, S, S])
    tree = BehaviorTree(Recovery("recovery", main, rec, max_retries=2))
    expected = [
        {"recovery": R, "main": F, "recover": R},  # main fails; recovery starts and runs
        {"recovery": R, "main": F, "recover": S},  # recovery succeeds (1 <= 2); main executed again, fails
        {"recovery": R, "main": S, "recover": S},  # main's failure read; recovery (2 <= 2); main again: succeeds
        {"recovery": S, "main": S, "recover": S},  # main's success read
    ]
    for want in expected:
        tree.tick()
        assert statuses(tree) == want
    assert tree.root.counter == 2


def test_recovery_running_main_keeps_it_running():
    tree = BehaviorTree(Recovery("r", Scripted("main", [R, R, S]), Scripted("rec", []), max_retries=1))
    assert [tree.tick() for _ in range(3)] == [R, R, S]


def test_recovery_rejects_bad_arguments():
    a = Action("a", lambda bb: True)
    with pytest.raises(ValueError, match="max_retries must be an int >= 0"):
        Recovery("r", a, Action("b", lambda bb: True), max_retries=-1)
    with pytest.raises(TypeError, match="recovery of 'r' must be a node"):
        Recovery("r", a, "b", max_retries=1)


# ------------------------------------------------------------------ tree, log, rendering


def test_tick_log_records_changes_and_round_trips(tmp_path):
    tree = BehaviorTree(Sequence("seq", [Scripted("a", [R, S]), Scripted("b", [])]))
    tree.run()
    entries = [(e.tick, e.node, e.old, e.new) for e in tree.log]
    assert entries == [(1, "a", I, R), (1, "seq", I, R), (2, "a", R, S), (2, "b", I, S), (2, "seq", R, S)]
    path = tree.log.save(tmp_path / "run.jsonl")
    again = TickLog.load(path)
    assert again == tree.log
    assert again.statuses_at(1) == {tree.node("a").uid: R, tree.node("seq").uid: R}
    (tmp_path / "bad.jsonl").write_text('{"tick": 1}\n')
    with pytest.raises(ValueError, match="line 1 is not a tick-log entry"):
        TickLog.load(tmp_path / "bad.jsonl")


def test_tick_log_keeps_only_net_changes():
    """A sequence re-run every tick to the same end logs nothing after its first tick."""
    tree = BehaviorTree(Sequence("seq", [Action(f"a{i}", lambda bb: True) for i in range(20)]))
    for _ in range(3):
        assert tree.tick() is S
    assert [e.tick for e in tree.log] == [1] * 21
    assert all(e.old is I and e.new is S for e in tree.log)
    assert {uid: st for uid, st in tree.log.statuses_at(3).items()} == {n.uid: S for n in tree.nodes}


def test_a_failure_undone_within_its_tick_is_still_logged():
    """exec fails, the recovery ends at once and main restarts, all in tick 1: the net change
    (exec INVALID -> SUCCESS) would hide the failure that caused the recovery."""
    tree = BehaviorTree(Recovery("r", Sequence("main", [Scripted("exec", [F, S])]),
                                 Action("reset", lambda bb: True), max_retries=2))
    assert tree.tick() is R and tree.tick() is S
    exec_log = [(e.tick, e.old, e.new) for e in tree.log if e.node == "exec"]
    assert exec_log == [(1, I, F), (1, F, S)]
    main_log = [(e.tick, e.old, e.new) for e in tree.log if e.node == "main"]
    assert main_log == [(1, I, F), (1, F, S)]
    # the replay still ends each tick where the tree did
    assert tree.log.statuses_at(1)[tree.node("exec").uid] is S


def test_replay_reproduces_live_statuses():
    tree = BehaviorTree(Recovery("r", Sequence("main", [Scripted("scan", [R, S, S]), Scripted("exec", [F, S])]),
                                 Scripted("reset", [R, S]), max_retries=2))
    live = []
    while True:
        status = tree.tick()
        live.append({n.uid: n.status for n in tree.nodes})
        if status is not R:
            break
    for t, snapshot in enumerate(live, start=1):
        replayed = tree.log.statuses_at(t)
        assert {uid: replayed.get(uid, I) for uid in snapshot} == snapshot


def test_renderings():
    tree = BehaviorTree(Recovery("procedure", Sequence("main", [Action("scan", lambda bb: True)]),
                                 Action("reset", lambda bb: True), max_retries=1))
    tree.tick()
    text = tree.to_ascii()
    assert text.splitlines()[0] == "(-) procedure C=1 [SUCCESS]"
    assert "    -> main [SUCCESS]" in text and "        () scan [SUCCESS]" in text
    html = tree.to_html()
    assert html.count("<span title=") == 4 and "#2e7d32" in html and "#ef6c00" in html  # action vs logic
    assert "#8bd17c" in html  # success colour
    dot = tree.to_dot()
    assert dot.startswith("digraph") and "n0 -> n1;" in dot and "shape=ellipse" in dot and "shape=box" in dot
    replay = tree.to_ascii(statuses={})
    assert "[INVALID]" in replay and "[SUCCESS]" not in replay


def test_tree_validation():
    with pytest.raises(TypeError, match="root must be a Node"):
        BehaviorTree("root")
    shared = Action("a", lambda bb: True)
    with pytest.raises(ValueError, match="appears twice"):
        BehaviorTree(Sequence("s", [shared, shared]))
    with pytest.raises(ValueError, match="tick_hz must be > 0"):
        BehaviorTree(shared, tick_hz=0)
    with pytest.raises(TypeError, match="name must be a non-empty str"):
        Action("", lambda bb: True)
    with pytest.raises(ValueError, match="needs at least one child"):
        Sequence("s", [])


def test_run_honours_tick_hz():
    import time

    tree = BehaviorTree(Repeat("r", Action("a", lambda bb: True), times=5), tick_hz=200.0)
    t0 = time.monotonic()
    assert tree.run() is S
    assert time.monotonic() - t0 >= 4 / 200.0 * 0.9  # 5 ticks at 200 Hz: four periods between them


# ------------------------------------------------------------------ risk (section 7.1.4)


def leaf(name, p):
    return Action(name, lambda bb: True, failure_probability=p)


def test_risk_by_hand():
    assert BehaviorTree(Sequence("s", [leaf("a", 0.1), leaf("b", 0.2)])).risk() == pytest.approx(1 - 0.9 * 0.8)
    assert BehaviorTree(Selector("s", [leaf("a", 0.1), leaf("b", 0.2)])).risk() == pytest.approx(0.02)
    three = Parallel("p", [leaf(f"c{i}", 0.1) for i in range(3)], success_fraction=0.5)
    assert BehaviorTree(three).risk() == pytest.approx(1 - (0.9**3 + 3 * 0.9**2 * 0.1))
    assert BehaviorTree(Inverter("i", leaf("a", 0.3))).risk() == pytest.approx(0.7)
    assert BehaviorTree(Repeat("r", leaf("a", 0.1), times=3)).risk() == pytest.approx(1 - 0.9**3)
    rec = Recovery("r", leaf("main", 0.5), leaf("reset", 0.1), max_retries=1)
    assert BehaviorTree(rec).risk() == pytest.approx(1 - 0.5 * (1 + 0.5 * 0.9))
    own = Sequence("s", [leaf("a", 0.1)], failure_probability=0.5)
    assert BehaviorTree(own).risk() == pytest.approx(1 - 0.9 * 0.5)


def test_risk_matches_monte_carlo_of_the_engine():
    """The risk formula and the engine agree: run the tree with leaves failing at random."""
    rng = random.Random(0)

    def chance(p):
        return Action(f"p{p}", lambda bb: rng.random() >= p, failure_probability=p)

    def build():
        main = Sequence("main", [chance(0.1), Selector("plan", [chance(0.4), chance(0.3)]),
                                 Parallel("par", [chance(0.2), chance(0.2), chance(0.2)], success_fraction=0.5)])
        return BehaviorTree(Recovery("proc", main, chance(0.05), max_retries=2))

    predicted = build().risk()
    trials = 4000
    failures = sum(build().run() is F for _ in range(trials))
    assert failures / trials == pytest.approx(predicted, abs=3 * (predicted * (1 - predicted) / trials) ** 0.5 + 0.005)


def test_risk_table_and_validation():
    tree = BehaviorTree(Sequence("s", [Action("a", lambda bb: True, failure_probability=0.2, severity=3.0)]))
    rows = {r["node"]: r for r in tree.risk_table()}
    assert rows["a"]["expected_severity"] == pytest.approx(0.6)
    with pytest.raises(ValueError, match=r"failure_probability must be a probability in \[0, 1\]"):
        Action("a", lambda bb: True, failure_probability=1.5)
    with pytest.raises(ValueError, match="severity must be >= 0"):
        Action("a", lambda bb: True, severity=-1)


# ------------------------------------------------------------------ properties (hypothesis)

STATUS_LIST = st.lists(st.sampled_from([S, F, R]), max_size=4)
FINAL = st.sampled_from([S, F])


@st.composite
def random_trees(draw, depth=0):
    """A random tree of scripted leaves under every node type."""
    if depth >= 3 or draw(st.integers(0, 3)) == 0:
        kind = draw(st.sampled_from(["leaf", "leaf", "raise"]))
        if kind == "raise":
            def boom(bb):
                raise RuntimeError("scripted failure")
            return Action(f"boom{depth}", boom)
        return Scripted(f"leaf{depth}", draw(STATUS_LIST), eventually=draw(FINAL))
    kind = draw(st.sampled_from(["seq", "sel", "rsel", "par", "rep", "until", "inv", "timeout", "rec"]))
    kids = lambda n: [draw(random_trees(depth + 1)) for _ in range(n)]  # noqa: E731
    if kind == "seq":
        return Sequence("seq", kids(draw(st.integers(1, 3))))
    if kind == "sel":
        return Selector("sel", kids(draw(st.integers(1, 3))))
    if kind == "rsel":
        return Selector("rsel", kids(draw(st.integers(1, 3))), memory=False)
    if kind == "par":
        return Parallel("par", kids(draw(st.integers(1, 3))), success_fraction=draw(st.sampled_from([0.3, 0.5, 0.7])))
    if kind == "rep":
        return Repeat("rep", kids(1)[0], times=draw(st.integers(1, 3)))
    if kind == "until":
        return RepeatUntil("until", kids(1)[0], lambda bb: False, max_iterations=draw(st.integers(1, 3)))
    if kind == "inv":
        return Inverter("inv", kids(1)[0])
    if kind == "timeout":
        return Timeout("timeout", kids(1)[0], seconds=draw(st.sampled_from([1.0, 3.0])))
    main, rec = kids(2)
    return Recovery("rec", main, rec, max_retries=draw(st.integers(0, 2)))


@settings(max_examples=300, deadline=None)
@given(root=random_trees())
def test_property_random_trees_never_raise_and_terminate(root):
    """Random trees never raise; without reactive selectors they always finish.

    A reactive selector may livelock by design: a higher-priority child that alternates
    RUNNING and FAILURE preempts (and resets) a lower one every other tick, as in py_trees.
    """
    clock = [0.0]
    tree = BehaviorTree(root, clock=lambda: clock[0])
    reactive = any(isinstance(n, Selector) and not n.memory for n in tree.nodes)
    for _ in range(2000):
        clock[0] += 1.0  # time passes, so Timeout nodes fire
        status = tree.tick()
        assert status in (S, F, R)
        if status is not R:
            break
    if not reactive:
        assert status is not R
    if status is not R:
        for node in tree.nodes:  # nothing is left running below a finished root
            assert node.status is not R
    tree.reset()
    assert all(n.status is I for n in tree.nodes)


class CountingQueue(py_trees.behaviours.StatusQueue):
    """py_trees' scripted leaf, counting its updates."""

    def __init__(self, *args):
        super().__init__(*args)
        self.calls = 0

    def update(self):
        self.calls += 1
        return super().update()


def to_py_trees(node):
    """The same tree in py_trees (standard nodes only), for the oracle test."""
    P = py_trees.common.Status
    m = {S: P.SUCCESS, F: P.FAILURE, R: P.RUNNING}
    if isinstance(node, Scripted):
        return CountingQueue(node.name, [m[s] for s in node.script], m[node.eventually])
    if isinstance(node, Sequence):
        return py_trees.composites.Sequence(node.name, memory=True, children=[to_py_trees(c) for c in node.children])
    if isinstance(node, Selector):
        return py_trees.composites.Selector(node.name, memory=True, children=[to_py_trees(c) for c in node.children])
    return py_trees.decorators.Inverter(node.name, to_py_trees(node.children[0]))


def _preorder(behaviour):
    yield behaviour
    for child in behaviour.children:
        yield from _preorder(child)


@st.composite
def standard_trees(draw, depth=0):
    if depth >= 3 or draw(st.integers(0, 2)) == 0:
        return Scripted("leaf", draw(STATUS_LIST), eventually=draw(FINAL))
    kind = draw(st.sampled_from(["seq", "sel", "inv"]))
    if kind == "inv":
        return Inverter("inv", draw(standard_trees(depth + 1)))
    kids = [draw(standard_trees(depth + 1)) for _ in range(draw(st.integers(1, 3)))]
    return (Sequence if kind == "seq" else Selector)(kind, kids)


@settings(max_examples=200, deadline=None)
@given(root=standard_trees())
def test_property_standard_nodes_match_py_trees(root):
    """Same root status, same RUNNING path and the same leaf updates as py_trees, tick by tick.

    (py_trees' memory Selector also blanks the failed children before the one it resumes at,
    "to help visualise"; we keep their FAILURE, so full status lists differ only there.)
    """
    theirs = to_py_trees(root)
    theirs.setup_with_descendants()
    ours = BehaviorTree(root)
    for _ in range(8):
        ours.tick()
        for _ in theirs.tick():
            pass
        peer = list(_preorder(theirs))
        assert ours.root.status.name == theirs.status.name
        assert [n.status is R for n in ours.nodes] == [b.status.name == "RUNNING" for b in peer]
        assert [n.calls for n in ours.nodes if isinstance(n, Scripted)] == \
            [b.calls for b in peer if isinstance(b, CountingQueue)]


def test_blackboard_is_attributed_to_a_writer_with_the_two_attributes():
    bb = Blackboard()
    with pytest.raises(TypeError, match="writer must have active_tick and active_node"):
        bb.attribute_to(object())

    class Writer:
        active_tick, active_node = 7, "scan"

    bb.attribute_to(Writer())
    bb["frames"] = 1
    bb.attribute_to(None)
    bb["after"] = 2
    assert [(a.tick, a.node, a.key) for a in bb.activity] == [(7, "scan", "frames"), (None, None, "after")]


# ---------------------------------------------------------------- declared blackboard keys


def test_a_node_sees_only_the_keys_it_declares():
    reads_other = Action("plan", lambda bb: bb["model"] is not None, reads=["frames"], writes=["plans"])
    tree = BehaviorTree(reads_other, blackboard=Blackboard(frames=[1], model=2))
    assert tree.tick() is Status.FAILURE
    assert "UndeclaredKey: node 'plan' reads 'model', which it does not declare (reads: ['frames', 'plans'])" \
        in reads_other.error
    writes_read_only = Action("plan", lambda bb: bb.update(frames=[]) or True, reads=["frames"])
    tree = BehaviorTree(writes_read_only, blackboard=Blackboard(frames=[1]))
    assert tree.tick() is Status.FAILURE and "writes 'frames', which it does not declare (writes: none)" \
        in writes_read_only.error
    assert tree.blackboard["frames"] == [1]  # nothing written
    # a fallback lookup does not swallow the mistake: UndeclaredKey is no KeyError
    sneaky = Action("plan", lambda bb: bb.get("model", None) is None, reads=["frames"])
    assert BehaviorTree(sneaky, blackboard=Blackboard(frames=[1])).tick() is Status.FAILURE
    assert not issubclass(UndeclaredKey, KeyError)
    # what it declares, it may use: read, write, delete, and see as a mapping
    ok = Action("plan", lambda bb: (bb.update(plans=len(bb["frames"])), bb.pop("frames"), sorted(bb)) and True,
                reads=["frames"], writes=["plans", "frames"])
    tree = BehaviorTree(ok, blackboard=Blackboard(frames=[1, 2], model=3))
    assert tree.tick() is Status.SUCCESS and dict(tree.blackboard) == {"model": 3, "plans": 2}


def test_a_tree_checks_its_declared_keys_when_built():
    scan = Action("scan", lambda bb: True, writes=["frames"])
    with pytest.raises(ValueError, match=r"node 'plan' reads 'frame', which no node of the tree writes .*written: frames"):
        BehaviorTree(Sequence("s", [scan, Action("plan", lambda bb: True, reads=["frame"])]))
    plan = Action("plan", lambda bb: True, reads=["frames", "options"])
    with pytest.raises(ValueError, match="reads 'options'"):
        BehaviorTree(Sequence("s", [Action("scan", lambda bb: True, writes=["frames"]), plan]))
    tree = BehaviorTree(Sequence("s", [Action("scan", lambda bb: True, writes=["frames"]),
                                       Action("plan", lambda bb: True, reads=["frames", "options"])]),
                        inputs=["options"])
    assert tree.keys() == {"frames": {"writers": ["scan"], "readers": ["plan"]},
                           "options": {"writers": [], "readers": ["plan"]}}
    # held by the blackboard from the start counts too; nodes that declare nothing are not checked
    BehaviorTree(Sequence("s", [Action("free", lambda bb: True), Action("plan", lambda bb: True, reads=["options"])]),
                 blackboard=Blackboard(options=1))
    with pytest.raises(TypeError, match="reads must be a sequence of key names"):
        Action("plan", lambda bb: True, reads="frames")
    until = RepeatUntil("until", Action("count", lambda bb: bb.update(n=bb.get("n", 0) + 1) or True,
                                        reads=["n"], writes=["n"]), lambda bb: bb["n"] >= 3, reads=["n"])
    tree = BehaviorTree(until)
    assert tree.run() is Status.SUCCESS and tree.blackboard["n"] == 3
