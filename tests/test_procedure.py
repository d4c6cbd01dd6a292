"""The whole procedure: the tree of Fig. 2.4 on the real functions (thesis §2.3, §5.4, §6.2.3-6.2.4)."""

import pytest

from toolkit.bt import Parallel, Recovery, RepeatUntil, Selector, Sequence, Status
from toolkit.procedure import (ACTIONS, AutoSurgeon, Instruments, Decision, ProcedureOptions, TerminalSurgeon, WorkerAction,
                               check_residue, procedure_tree, run_procedure)
from toolkit.evaluation import judged_procedure
from toolkit.tool import Tool
from toolkit.imaging import field_of_view
from toolkit.sim import World

FAST = ProcedureOptions(tick_hz=200.0)


@pytest.fixture
def run(main_job):
    """The procedure on the default phantom (``World(seed=0)``), as the main job ran it (conftest)."""
    bb = main_job[0].blackboard
    return bb["world"], bb["result"]


def test_the_tree_is_fig_2_4():
    with World(seed=0, error_model=None) as world:
        tree = procedure_tree(world.robot, Instruments(world, tracker=object()))
    leaves = [n.name for n in tree.nodes if not n.children and n.kind == "action" and not n.name.startswith(("none",
                                                                                                            "area"))]
    assert sorted(leaves) == sorted(ACTIONS) and len(leaves) == 13  # the 13 actions, each once
    root = tree.root
    assert isinstance(root, Recovery) and root.main.name == "until no tumor is left"
    assert isinstance(root.main, RepeatUntil) and root.main.max_iterations == 3
    assert [c.name for c in root.recovery.children] == ["blackboard cleaning", "robot initialization"]
    round_ = root.main.children[0]
    assert [c.name for c in round_.children] == ["scanning", "model creation", "until every residue is treated", "check"]
    by_area = tree.node("plan by area")
    assert isinstance(by_area, Selector) and isinstance(tree.node("big residue"), Parallel)
    assert [c.name for c in tree.node("big residue").children] == ["zigzag planning", "contour-parallel planning",
                                                                   "mixed planning"]
    for name in ("scanning", "3D reconstruction", "execute", "check", "robot initialization"):
        assert isinstance(tree.node(name), WorkerAction)  # long actions stay RUNNING across ticks
    assert isinstance(tree.node("treat next residue"), Sequence)
    # every action declares the blackboard keys it reads and writes, and the tree checked them
    assert all(tree.node(name).declared for name in ACTIONS)
    keys = tree.keys()
    assert keys["frames"]["writers"] == ["scanning", "blackboard cleaning"]
    assert keys["model"]["readers"][0] == "tumor localization" and "select" in keys["model"]["readers"]


def test_a_misspelt_blackboard_key_stops_the_tree_being_built(monkeypatch):
    from toolkit.procedure import tree as module

    reads, writes = module.KEYS["execute"]
    monkeypatch.setitem(module.KEYS, "execute", (reads + ("choices",), writes))
    with World(seed=0, error_model=None) as world:
        with pytest.raises(ValueError, match="node 'execute' reads 'choices', which no node of the tree writes"):
            procedure_tree(world.robot, Instruments(world, tracker=object()))


def test_bad_arguments_are_refused():
    with World(seed=0, error_model=None) as world:
        with pytest.raises(TypeError, match="sensors must give .sfe and .tracker"):
            procedure_tree(world.robot, object())
        with pytest.raises(TypeError, match="surgeon must have choose"):
            procedure_tree(world.robot, Instruments(world, object()), surgeon=object())
    with pytest.raises(ValueError, match="options.max_rounds"):
        ProcedureOptions(max_rounds=0)
    with pytest.raises(ValueError, match=r"options.segmentation must be one of \('local', 'thesis', 'adaptive'\), got 'otsu'"):
        ProcedureOptions(segmentation="otsu")
    with pytest.raises(ValueError, match="options.margin_mm must be a number >= 0, got -0.2"):
        ProcedureOptions(margin_mm=-0.2)
    with pytest.raises(ValueError, match="options.surface_margin_mm must be a number >= 0, got nan"):
        ProcedureOptions(surface_margin_mm=float("nan"))
    with pytest.raises(ValueError, match="spot_tol_mm must be > 0, got 0"):
        ProcedureOptions(tool=Tool(spot_tol_mm=0))
    with pytest.raises(TypeError, match="options.tool must be a toolkit.tool.Tool, got float"):
        ProcedureOptions(tool=7.07)
    with pytest.raises(TypeError, match="world_or_bench must be a World"):
        run_procedure(object())
    with pytest.raises(ValueError, match="action must be one of"):
        Decision("maybe")


def test_the_default_phantom_is_cleared_in_one_round(run):
    world, result = run
    assert result.tree.blackboard["progress"]["scanning"] == (49, 49)  # what the bars showed
    assert result.status is Status.SUCCESS and len(result.rounds) == 1
    o = result.outcome  # ground truth, judged after the run
    assert o.success and all(r["cleared"] and r["detected"] for r in o.residues) and o.collisions == 0
    assert o.checks and o.check_agreement == 1.0
    assert world.robot.time < 360.0  # within the thesis' 6 minutes (Table 6.1)
    times = result.time_table()
    assert {"scanning", "3D reconstruction", "execute", "check"} <= set(times.index)
    assert times.loc["scanning", "robot_s"] > 30 and times.loc["3D reconstruction", "robot_s"] == 0


def test_every_action_writes_its_documented_keys(run):
    _, result = run
    written = {}
    for a in result.tree.blackboard.activity:
        if a.operation == "write" and a.node is not None:
            written.setdefault(a.node, set()).add(a.key)
    contract = {"scanning": {"round", "frames", "progress"}, "3D reconstruction": {"model", "surface"},
                "tumor localization": {"residues", "queue", "plans", "choice", "execution"},
                "contour smoothing": {"queue", "residue", "outline", "plans"},
                "zigzag planning": {"plans"}, "contour-parallel planning": {"plans"}, "mixed planning": {"plans"},
                "select": {"plans", "choice"}, "execute": {"execution", "progress"},
                "check": {"check", "tumor_left", "history", "progress"}}
    for node, keys in contract.items():
        assert keys <= written.get(node, set()), (node, written.get(node))
    bb = result.tree.blackboard
    rnd = result.rounds[0]
    assert set(rnd["choice"]) == set(rnd["execution"]) == set(rnd["check"]) == {r.id for r in rnd["residues"]}
    assert all(ex.completed for ex in rnd["execution"].values()) and bb["tumor_left"] is False


def test_check_sees_an_untreated_residue_and_aims_at_it(run):
    import numpy as np

    world, result = run
    with World(seed=1) as fresh:  # nothing ablated yet
        tracker = fresh.stereo_tracker()
        residue = result.rounds[0]["residues"][0]
        c = check_residue(fresh.robot, fresh, tracker, residue)
        assert not c.clean and c.residual_mm2 > 0.5 * residue.area_mm2
        assert c.mask.sum() > 0 and (c.mask <= c.region).all()
        # the tool turns about the remote centre as it moves: aimed once from the scan's
        # orientation, the axis missed by 3-4 mm and the field cut off part of the residue
        for residue in result.rounds[0]["residues"]:
            fresh.robot.move_to(np.array([6.0, 6.0, 5.0]))  # start far off, as after another residue
            c = check_residue(fresh.robot, fresh, tracker, residue)
            pose = c.frame.true_world_from_camera  # the simulator's, not the tracker's
            o, a = pose[:3, 3], pose[:3, 2]
            truth = min(fresh.phantom.residues, key=lambda r: np.linalg.norm(r.centroid - residue.centroid))
            miss = (truth.centroid - o) - ((truth.centroid - o) @ a) * a
            assert np.linalg.norm(miss) < 0.6 and c.aim_miss_mm < 0.6  # the truth, and what it reports
            # all of where it looks is in the field of view
            assert c.region.sum() > 0 and not (c.region & ~field_of_view(c.frame.image)).any()


def test_an_e_stop_during_execution_is_recovered(tmp_path):
    with World(seed=0) as world:
        armed, fired = [], []

        def on_tick(tree):
            done, total = tree.blackboard.get("progress", {}).get("execute", (0, 1))
            # well inside the plan, so that the E-stop lands during its execution, not after it
            if not armed and tree.node("execute").status is Status.RUNNING and 5 <= done <= total - 5:
                armed.append(done)

        def e_stop(robot):  # at the next motion step, in the executing thread: whatever the ticks' timing
            if armed and not fired:
                robot.set_runlevel(0)  # E_STOP: the robot refuses to move
                fired.append(robot.time)

        world.robot.listeners.append(e_stop)
        result = judged_procedure(world, options=FAST, on_tick=on_tick, out=tmp_path)
        assert fired and result.status is Status.SUCCESS
        tree = result.tree
        assert tree.root.counter == 1  # one recovery
        log = [(e.node, e.new) for e in tree.log]
        assert ("execute", Status.FAILURE) in log and ("blackboard cleaning", Status.SUCCESS) in log
        assert ("robot initialization", Status.SUCCESS) in log and world.robot.runlevel != 0
        assert result.outcome.success and result.outcome.collisions == 0
        assert (tmp_path / "procedure_ticks.jsonl").stat().st_size > 0
        # nothing lost: the aborted round stays in the history, with its executions and its reason
        aborted = [r for r in result.rounds if r.get("aborted")]
        assert len(aborted) == 1 and aborted[0] is result.rounds[0] and aborted[0]["check"] == {}
        assert "stopped: refused" in aborted[0]["aborted"] and "E_STOP" in aborted[0]["aborted"]
        stopped = [ex for ex in aborted[0]["execution"].values() if not ex.completed]
        assert len(stopped) == 1 and len(stopped[0].via_points) >= 4  # what it did before the E-stop
        # the round after the recovery treats and checks; none after it is aborted (with the adaptive
        # segmentation, a wet glint the check takes for tumor can add a round that finds nothing)
        after = result.rounds[1]
        assert after["execution"] and all(ex.completed for ex in after["execution"].values()) and after["check"]
        assert not any(r.get("aborted") for r in result.rounds[1:])


def test_halting_mid_execution_stops_the_robot_within_a_tick():
    with World(seed=0) as world:
        tree = procedure_tree(world.robot, Instruments.from_world(world), options=FAST)
        import time

        for _ in range(100_000):
            tree.tick()
            if tree.blackboard.get("progress", {}).get("execute", (0, 1))[0] >= 3:
                break
            time.sleep(0.005)
        node = tree.node("execute")
        assert node.status is Status.RUNNING
        t0 = world.robot.time
        tree.reset()  # a halt: every running node is abandoned
        assert node.cancelled and not node.working
        assert world.robot.time - t0 < 2.0  # at most the control cycle under way (a check: 6 frames at 7.5 fps)


def test_surgeons_decide():
    from types import SimpleNamespace

    plans = [SimpleNamespace(pattern=name, segments=[[[0.0, 0.0, -6.0]]], tool_radius=1.5) for name in ("best", "second")]
    assert AutoSurgeon().choose(None, plans, {}).plan.pattern == "best"
    d = AutoSurgeon(rank=5).choose(None, plans, {})
    assert d.plan.pattern == "second" and d.approval.matches(plans[1]) and not d.approval.matches(plans[0])
    assert d.approval.approved_by == "AutoSurgeon(rank=5)"
    assert AutoSurgeon().choose(None, [], {}).action == "skip"
    with pytest.raises(ValueError, match="rank"):
        AutoSurgeon(rank=0)

    class P:
        pattern, segments, tool_radius, forbidden_zones, plane = "zigzag", [[[0.0, 0.0, -6.0]]], 1.5, (), None

        class metrics:
            n_via, n_retractions, length_mm, est_time_s, over_cover_mm2 = 10, 1, 12.0, 40.0, 2.0

    said = []
    answers = iter(["x", "2", "r", "0.9", "h"])
    t = TerminalSurgeon(name="Dr. T", input=lambda prompt: next(answers), output=said.append)
    d = t.choose(None, [P(), P()], {"round": 1})
    assert d.action == "approve" and any("not an answer" in s for s in said)
    assert d.approval.approved_by == "Dr. T" and d.approval.matches(P())  # what the hardware cell checks
    assert t.choose(None, [P()], {}) == Decision.replan("re-plan asked at the terminal", stepover=0.9)
    assert t.choose(None, [P()], {}).action == "halt"



def test_tumor_the_check_saw_and_the_rescan_missed_is_treated_next_round():
    """Trial 389's mode: the check saw a sliver left, the next scan localized nothing there."""
    from types import SimpleNamespace

    import numpy as np

    from toolkit.frames import Frame
    from toolkit.geometry import Intrinsics, look_at
    from toolkit.procedure.tree import _left_unseen
    from toolkit.reconstruction import fit_surface, localize_residues

    g = np.mgrid[-6:6.01:0.25, -6:6.01:0.25].reshape(2, -1).T
    cloud = np.column_stack([g, np.full(len(g), -5.0)])  # a flat wall 5 mm down
    surface = fit_surface(cloud, smoothing=1.0, trend=None)
    K = Intrinsics(fx=300.0, fy=300.0, cx=99.5, cy=99.5, width=200, height=200)
    frame = Frame(np.zeros((200, 200, 3), np.uint8), look_at([1.0, 1.0, 5.0], [1.0, 1.0, -5.0]), K)
    yy, xx = np.mgrid[0:200, 0:200]

    def check(radius_px, clean=False):
        mask = np.hypot(xx - 100, yy - 100) <= radius_px
        return SimpleNamespace(clean=clean, frame=frame, mask=mask, region=np.ones((200, 200), bool))

    def history(c):
        return [{"round": 1, "residues": [], "check": {1: c}}]

    (left,) = _left_unseen(history(check(20)), [], surface, cloud, 0.1, None)  # 20 px at 10 mm: 0.67 mm
    assert left.id == 1 and left.label == "seen by the check" and 1.0 < left.area_mm2 < 1.8
    assert abs(np.asarray(left.interior)[:, :2].mean(axis=0) - 1.0).max() < 0.05  # where the frame saw it
    assert _left_unseen(history(check(20, clean=True)), [], surface, cloud, 0.1, None) == []
    assert _left_unseen(history(check(5)), [], surface, cloud, 0.1, None) == []  # a speck: 0.09 mm^2
    assert _left_unseen([{"round": 1, "check": {}}], [], surface, cloud, 0.1, None) == []
    # the scan found it, 1.5 mm off (the tissue drifted): its residue is treated, nothing is added
    found = localize_residues([frame], [SimpleNamespace(mask=np.hypot(xx - 145, yy - 100) <= 20)], surface,
                              min_share=0.0)
    assert _left_unseen(history(check(20)), found, surface, cloud, 0.1, None) == []
    # beyond this round's model, on the treated residue's own wall
    small = fit_surface(cloud[np.abs(cloud[:, 0]) < 0.6], smoothing=1.0, trend=None)  # a strip that misses x = 1
    treated = SimpleNamespace(id=1, interior=np.column_stack([g, np.full(len(g), -5.0)])[::3])
    (left,) = _left_unseen([{"round": 1, "residues": [treated], "check": {1: check(20)}}], [], small,
                           cloud[np.abs(cloud[:, 0]) < 0.6], 0.1, None)
    assert 1.0 < left.area_mm2 < 1.8


def test_a_spot_seen_as_a_fragment_does_not_move_its_plan_on_trial_770():
    """Trial 770 (a 1.4 mm² spot 1-2 mm from a serrated blob, wet, no drift): the spot's look
    frame saw 3 % of it, a fragment beside a vessel and glare, and its outline, fitted to the
    fragment's edge, "moved" the tissue 0.98 mm; the disc landed beside the spot and left a
    crescent (11.4 %) the check did not see. A look that sees under FOLLOW_MIN_SEEN of a
    residue says nothing of where it went: the plan keeps the shift it had (the blob's, none)."""
    import numpy as np
    from threadpoolctl import threadpool_limits

    from toolkit.trials import TrialSpec

    spec = TrialSpec.from_seed(770)
    assert spec.drift_mm_per_min == (0.0, 0.0)
    with threadpool_limits(limits=1), spec.world() as world:
        result = judged_procedure(world, surgeon=AutoSurgeon(), options=spec.procedure_options())
        ph = world.phantom
        rows, cols = np.nonzero(ph.labels == 2)
        centre = np.column_stack(ph.texture_pixel_centre(rows, cols)).mean(axis=0)
        spot = result.rounds[0]["execution"][2]
        assert spot.unfollowed >= 1 and np.linalg.norm(spot.tissue_shift_mm) < 0.1  # its look was not followed
        assert len(spot.via_points) == 1 and np.linalg.norm(np.asarray(spot.via_points[0].true[:2]) - centre) < 0.3
        left = {r["id"]: r["left_pct"] for r in result.outcome.residues}
        assert left[2] < 0.5  # cleared, as the trials count it


def test_a_faint_spot_is_treated_where_the_tissue_drifted_as_the_round_last_measured():
    """Trial 411 (a 0.88 mm² spot beside two stars; the tissue drifts 0.24 mm/min): the spot is
    too faint in its look frame for its edge to be fitted, so its plan cannot follow the tissue
    by itself. It starts from the shift the second star's looks measured; without that its disc
    landed 1.03 mm from the drifted spot and left a crescent (4 % of it)."""
    import numpy as np
    from threadpoolctl import threadpool_limits

    from toolkit.trials import TrialSpec

    spec = TrialSpec.from_seed(411)
    with threadpool_limits(limits=1), spec.world() as world:
        result = judged_procedure(world, surgeon=AutoSurgeon(), options=spec.procedure_options())
        ph = world.phantom
        rows, cols = np.nonzero(ph.labels == 3)
        centre = np.column_stack(ph.texture_pixel_centre(rows, cols)).mean(axis=0)
        executions = result.rounds[0]["execution"]
        star, spot = executions[2], executions[3]
        assert spot.followed == 0 and len(spot.via_points) == 1  # its one look saw none of it
        assert np.linalg.norm(star.tissue_shift_mm) > 0.5  # the tissue had moved by then
        np.testing.assert_allclose(spot.tissue_shift_mm, star.tissue_shift_mm)
        v = spot.via_points[0]
        tip = np.asarray(v.true[:2]) - world.tissue_offset_at(v.time)[:2]  # in the tissue's own frame
        assert np.linalg.norm(tip - centre) < 0.6
        left = {r["id"]: r["left_pct"] for r in result.outcome.residues}
        assert left[3] < 0.5  # cleared, as the trials count it
