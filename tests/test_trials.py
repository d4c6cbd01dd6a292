"""Monte-Carlo trials: specs deterministic per seed, the hard cases really drawn, Dask runs
identical with 1 and 2 workers, resumed without redoing a trial, failures kept with their reason
and traceback, the report, and one real trial judged by the tissue."""

import json
import re
import threading

import numpy as np
import pandas as pd
import pytest
from shapely.geometry import Polygon

from toolkit.trials import (HARD_CASES, REASONS, TrialReason, TrialResult, TrialSpec, code_version, load_results,
                            restore_parts, run_trial, run_trials, summary, wilson_interval, write_report)


def outlines(spec):
    """The residues' outlines in x-y, as the spec places them."""
    import shapely.affinity

    from toolkit.shapes import make_shape

    out = []
    for r in spec.phantom["residues"]:
        poly = shapely.affinity.rotate(Polygon(make_shape(r["shape"], **r["params"])), r["angle_rad"], origin=(0, 0),
                                       use_radians=True)
        out.append(shapely.affinity.translate(poly, *r["center_mm"]))
    return out


def test_the_same_seed_gives_the_same_trial_and_seeds_differ():
    for seed in (0, 7, 123):
        a, b = TrialSpec.from_seed(seed), TrialSpec.from_seed(seed)
        assert a == b and a.to_json() == b.to_json()
    assert len({TrialSpec.from_seed(s).to_json() for s in range(20)}) == 20


def test_every_hard_case_is_drawn_and_is_what_it_says():
    specs = [TrialSpec.from_seed(s) for s in range(60)]
    assert {s.hard_case for s in specs} == set(HARD_CASES) | {""}
    assert {n for s in specs for n in [len(s.shapes)]} == {1, 2, 3}
    for s in specs:
        polys = outlines(s)
        cav = s.phantom["cavity"]
        rim = np.sqrt(cav["curvature_radius_mm"] ** 2 - (cav["curvature_radius_mm"] - cav["depth_mm"]) ** 2)
        far = max(float(np.max(np.hypot(*np.asarray(p.exterior.coords).T))) for p in polys)
        if s.hard_case == "near the rim":
            assert 0.90 * rim - 0.01 <= far <= 0.95 * rim + 0.01
        else:
            assert far <= 0.85 * rim + 0.01  # well within the scan's reach
        if s.hard_case == "two close":
            assert 0.9 <= polys[0].distance(polys[1]) <= 2.1
        if s.hard_case == "small next to big":
            assert s.shapes[1] == "spot" and polys[0].distance(polys[1]) <= 2.1 and polys[1].area < polys[0].area
        if s.hard_case == "feature-sparse":
            region = s.phantom["texture"]["bland_regions"][0]
            on = [p for p, r in zip(polys, s.phantom["residues"]) if r["center_mm"] == region["center_mm"]]
            from shapely.geometry import Point

            assert on and on[0].hausdorff_distance(Point(region["center_mm"])) <= region["radius_mm"]  # all of it


def test_overrides_replace_what_was_drawn_and_bad_ones_are_refused():
    s = TrialSpec.from_seed(4, wet=True, options={"correct_with_sfe": False})
    assert s.wet and s.procedure_options().correct_with_sfe is False
    assert TrialSpec.from_seed(4, hard_case="two close").hard_case == "two close"
    with pytest.raises(TypeError, match="unknown override"):
        TrialSpec.from_seed(4, wetness=1)
    with pytest.raises(TypeError, match="options"):
        TrialSpec.from_seed(4, options={"speed": 3})
    with pytest.raises(ValueError, match="hard_case"):
        TrialSpec.from_seed(4, hard_case="easy")
    with pytest.raises(TypeError, match="seed"):
        TrialSpec.from_seed(-1)


def test_wilson_interval():
    assert wilson_interval(0, 10)[0] == pytest.approx(0.0) and wilson_interval(10, 10)[1] == pytest.approx(1.0)
    lo, hi = wilson_interval(99, 100)
    assert 0.945 < lo < 0.946 and 0.998 < hi < 0.999  # the textbook values for 99 of 100


def test_the_readmes_trials_table_is_the_stored_runs(tmp_path):
    """The trials page's measured table is written by toolkit.trials.table from the stored run, not by hand."""
    from pathlib import Path

    from toolkit.trials.batch import STORED_RESULT
    from toolkit.trials.table import BEGIN, END, measured_table, update_readme

    stored = pd.read_parquet(STORED_RESULT)
    readme = (Path(__file__).resolve().parents[1] / "docs" / "trials.md").read_text()
    block = readme.split(BEGIN, 1)[1].split(END, 1)[0].strip()
    assert block == measured_table(stored)
    ok = int(stored["success"].sum())
    assert f"**{ok} of {len(stored)}**" in block
    # by hand: two trials, one failed
    two = stored.head(2).assign(success=[True, False], reason=["", "collision"])
    table = measured_table(two)
    assert "**1 of 2**" in table and "collision 1 (trial " in table
    other = tmp_path / "README.md"
    other.write_text(f"intro\n{BEGIN}\nold\n{END}\nrest\n")
    assert update_readme(other, two) and not update_readme(other, two)
    assert other.read_text() == f"intro\n{BEGIN}\n{table}\n{END}\nrest\n"
    with pytest.raises(ValueError, match="readme"):
        update_readme(_no_block(tmp_path), two)


def test_the_readmes_ablations_table_is_the_stored_ablations(tmp_path):
    """The trials page's ablations block and figure are written by toolkit.trials.table from the stored
    ablations (data/trials/ablations.parquet), not by hand."""
    from pathlib import Path

    from toolkit.trials.ablation import STORED_ABLATIONS, ablation_markdown
    from toolkit.trials.table import ABLATIONS_BEGIN, ABLATIONS_END, main, update_readme

    root = Path(__file__).resolve().parents[1]
    stored = pd.read_parquet(STORED_ABLATIONS)
    readme = (root / "docs" / "trials.md").read_text()
    block = readme.split(ABLATIONS_BEGIN, 1)[1].split(ABLATIONS_END, 1)[0].strip()
    assert block == ablation_markdown(stored)
    assert (root / "docs" / "ablations.png").stat().st_size > 5_000
    # every arm, each on seeds the full procedure ran too, and the full procedure's row first
    seeds = stored.groupby("arm")["seed"].apply(set)
    assert len(seeds) == 6 and all(s <= seeds["full procedure"] for s in seeds)
    assert block.splitlines()[2].startswith("| full procedure | ")
    # by hand: the command line writes the block and the figure beside the page
    (tmp_path / "docs").mkdir()
    other = tmp_path / "docs" / "trials.md"
    other.write_text(f"intro\n{ABLATIONS_BEGIN}\nold\n{ABLATIONS_END}\nrest\n")
    main([str(STORED_ABLATIONS), "--ablations", "--page", str(other)])
    assert other.read_text() == f"intro\n{ABLATIONS_BEGIN}\n{ablation_markdown(stored)}\n{ABLATIONS_END}\nrest\n"
    assert (tmp_path / "docs" / "ablations.png").read_bytes()[:4] == b"\x89PNG"
    assert not update_readme(other, stored, ablations=True)
    with pytest.raises(ValueError, match="readme"):
        update_readme(_no_block(tmp_path), stored, ablations=True)
    with pytest.raises(SystemExit):  # a trials table is not an ablations table
        main([str(root / "data" / "trials" / "trials.parquet"), "--ablations"])


def _no_block(tmp_path):
    path = tmp_path / "plain.md"
    path.write_text("no table here\n")
    return path


CALLS = []
LOCK = threading.Lock()


def fake_trial(spec):
    """A stand-in for run_trial that depends only on the spec (the Dask machinery under test)."""
    with LOCK:
        CALLS.append(spec.seed)
    if spec.seed == 3:
        raise RuntimeError("the simulator fell over")
    ok = spec.error_scale < 1.2
    return TrialResult(seed=spec.seed, success=ok, reason="" if ok else "residue partially uncleaned",
                       reasons=() if ok else ("residue partially uncleaned",), hard_case=spec.hard_case, wet=spec.wet,
                       error_scale=spec.error_scale, shapes=spec.shapes, rounds=1,
                       residues=tuple({"id": k + 1, "shape": sh, "area_mm2": 10.0, "left_mm2": 0.0, "left_pct": 0.0,
                                       "detected": True, "cleared": ok} for k, sh in enumerate(spec.shapes)),
                       patterns=("zigzag",), robot_s={"scanning": 60.0, "execute": 100.0},
                       wall_s={"scanning": 7.0, "execute": 20.0}, robot_total_s=160.0, wall_total_s=27.0,
                       picture=b"" if ok else b"\x89PNG\r\n\x1a\n")


@pytest.fixture
def threads_client():
    from distributed import Client, LocalCluster

    made = []

    def make(n):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=False, dashboard_address=":0")
        client = Client(cluster)
        made.append((client, cluster))
        return client

    yield make
    for client, cluster in made:
        client.close()
        cluster.close()


def test_one_or_two_workers_give_the_same_table_and_a_failure_keeps_its_traceback(threads_client, tmp_path):
    one = run_trials(6, seed=1, client=threads_client(1), out=tmp_path / "one", progress=False, trial=fake_trial)
    two = run_trials(6, seed=1, client=threads_client(2), out=tmp_path / "two", progress=False, trial=fake_trial)
    keep = [c for c in one.columns if c != "wall_total_s"]
    pd.testing.assert_frame_equal(one[keep], two[keep])
    assert one["seed"].tolist() == [1, 2, 3, 4, 5, 6]
    bad = one.set_index("seed").loc[3]
    assert bad["reason"] == "procedure error" and "the simulator fell over" in bad["traceback"]
    assert set(one["reason"]) <= set(REASONS) | {""}
    assert len(list((tmp_path / "one").glob("part-*.parquet"))) == 6
    code = code_version()  # each row says which code made it: a commit, "+changes" if the package differs
    assert set(one["code"]) == {code} and re.fullmatch(r"[0-9a-f]{7}(\+changes)?|\d+\.\d+\.\d+", code)


def test_an_interrupted_run_resumes_without_redoing_a_trial(threads_client, tmp_path):
    client = threads_client(2)
    first = run_trials(5, client=client, out=tmp_path, progress=False, trial=fake_trial)
    (tmp_path / "part-0000002.parquet").unlink()  # as if the run had stopped before trial 2 finished
    (tmp_path / ".part-0000004.999.tmp").write_bytes(b"half a file")  # a part being written when it stopped
    CALLS.clear()
    again = run_trials(5, client=client, out=tmp_path, progress=False, trial=fake_trial)
    assert CALLS == [2]
    keep = [c for c in first.columns if c != "wall_total_s"]
    pd.testing.assert_frame_equal(first[keep], again[keep])
    pd.testing.assert_frame_equal(load_results(tmp_path)[keep], again[keep])


def test_a_stored_table_resumes_with_only_its_own_codes_trials(threads_client, tmp_path):
    client = threads_client(2)
    first = run_trials(4, client=client, out=tmp_path / "a", progress=False, trial=fake_trial)
    stored = first.copy()
    stored.loc[stored["seed"] == 1, "code"] = "0000000"  # a trial some other code made
    stored.to_parquet(tmp_path / "stored.parquet", index=False)
    (tmp_path / "pictures").mkdir()
    (tmp_path / "pictures" / "trial-0000002.png").write_bytes(b"png")
    assert restore_parts(tmp_path / "stored.parquet", tmp_path / "b", pictures=tmp_path / "pictures",
                         code=code_version()) == 3
    assert (tmp_path / "b" / "pictures" / "trial-0000002.png").read_bytes() == b"png"
    assert restore_parts(stored, tmp_path / "b", code=code_version()) == 0  # parts already there stay
    CALLS.clear()
    again = run_trials(5, client=client, out=tmp_path / "b", progress=False, trial=fake_trial)
    assert sorted(CALLS) == [1, 4]  # the other code's trial runs again, and the one the table lacked
    keep = [c for c in first.columns if c != "wall_total_s"]
    pd.testing.assert_frame_equal(again[keep].iloc[:4], first[keep])
    other = pd.read_parquet(tmp_path / "b" / "part-0000000.parquet").assign(code="0000000")
    other.to_parquet(tmp_path / "b" / "part-0000000.parquet", index=False)  # a part other code left in the folder
    (tmp_path / "b" / "pictures" / "trial-0000000.png").write_bytes(b"its failure")  # ... with its picture
    CALLS.clear()
    third = run_trials(5, client=client, out=tmp_path / "b", progress=False, trial=fake_trial)
    assert CALLS == [0] and set(third["code"]) == {code_version()} and set(load_results(tmp_path / "b")["code"]) == {code_version()}
    assert not (tmp_path / "b" / "pictures" / "trial-0000000.png").exists()  # the new part has none
    assert (tmp_path / "b" / "pictures" / "trial-0000002.png").read_bytes() == b"png"
    with pytest.raises(ValueError, match="'seed' and 'success'"):
        restore_parts(pd.DataFrame({"x": [1]}), tmp_path / "c")
    with pytest.raises(FileNotFoundError, match="no stored run"):
        restore_parts(tmp_path / "missing.parquet", tmp_path / "c")


def test_the_report_of_a_tiny_run(threads_client, tmp_path):
    df = run_trials(6, seed=10, client=threads_client(1), out=tmp_path, progress=False, trial=fake_trial)
    s = summary(df)
    page = write_report(df, tmp_path / "trials.html", pictures=tmp_path / "pictures").read_text()
    assert f"{s['successes']} of 6 trials succeeded" in page and "Wilson 95 %" in page
    assert "Table 6.2" in page and "Table 6.1" in page and "by residue shape" in page and "by pattern" in page
    assert page.count("data:image/png;base64") >= 1 + sum(not x for x in df["success"])  # durations + each failure
    with pytest.raises(TypeError, match="results table"):
        write_report(pd.DataFrame({"x": [1]}), tmp_path / "x.html")


def test_a_broken_trial_is_a_procedure_error_with_its_traceback():
    spec = TrialSpec.from_seed(2, phantom={"residues": []})
    r = run_trial(spec)
    assert not r.success and r.reason is TrialReason.PROCEDURE_ERROR and "residues must be a list" in r.traceback
    assert "residues must be a list" in r.detail and "Traceback" not in r.detail  # the exception's own line
    with pytest.raises(TypeError, match="TrialSpec"):
        run_trial({"seed": 1})


def test_the_judge_names_each_failure_and_its_residue():
    from types import SimpleNamespace

    from toolkit.trials.run import judge

    def outcome(residues, collisions=0, success=False):
        rows = [{"id": i, "label": label, "area_mm2": area, "left_pct": left, "detected": detected,
                 "cleared": left < 0.5} for i, (label, area, left, detected) in residues.items()]
        return SimpleNamespace(outcome=SimpleNamespace(collisions=collisions, via_below_wall_mm=0.4, success=success,
                                                       residues=rows))

    found = judge(outcome({1: ("dot", 30.0, 8.0, True), 2: ("spot", 3.0, 100.0, False), 3: ("spot", 5.0, 40.0, True)},
                          collisions=12), tool_area=7.07)
    assert [r for r, _ in found] == [TrialReason.COLLISION, TrialReason.RESIDUE_MISSED,
                                     TrialReason.SMALL_RESIDUE_UNCLEANED, TrialReason.RESIDUE_PARTIALLY_UNCLEANED]
    assert found[0][1] == "12 collision samples; the deepest via-point 0.40 mm below the wall"
    assert found[1][1] == "residue 2 (spot, 3.0 mm²)" and found[2][1] == "residue 3 (spot, 5.0 mm²): 40.0 % left"
    assert found[3][1] == "residue 1 (dot, 30.0 mm²): 8.0 % left"
    assert judge(outcome({1: ("dot", 30.0, 0.1, True)}, success=True), tool_area=7.07) == ()
    (disagreed,) = judge(outcome({1: ("dot", 30.0, 0.1, True)}), tool_area=7.07)
    assert disagreed[0] is TrialReason.CHECK_DISAGREED and disagreed[0] == "check disagreed with truth"
    assert list(TrialReason) == list(REASONS)  # the stored text is the enum's


def test_a_real_trial_is_judged_by_the_tissue():
    # one spot in the middle: a short procedure (a small-area plan), the whole chain all the same
    spec = TrialSpec.from_seed(5, wet=False)
    phantom = dict(spec.phantom, residues=[{"shape": "spot", "params": {"diameter_mm": 2.2}, "center_mm": [1.0, -2.0],
                                            "angle_rad": 0.0}])
    spec = TrialSpec.from_seed(5, wet=False, phantom=phantom, drift_mm_per_min=(0.0, 0.0))
    r = run_trial(spec)
    assert r.traceback == "", r.traceback
    assert r.rounds >= 1 and r.patterns and r.robot_s["scanning"] > 0 and r.wall_s["execute"] > 0
    (res,) = r.residues
    assert res["shape"] == "spot" and res["detected"]
    assert r.success == (res["cleared"] and r.collisions == 0 and r.reason == "")
    row = r.to_row()
    assert json.loads(row["residues"])[0]["shape"] == "spot" and row["robot_s_scanning"] > 0


def test_a_trial_through_the_cell_draws_its_link_and_leaves_the_rest_as_it_was():
    from dataclasses import replace

    from toolkit.trials.spec import link_faults

    direct, cell = TrialSpec.from_seed(9), TrialSpec.from_seed(9, through_cell=True)
    assert direct.link is None and cell.link == link_faults(9) and replace(cell, link=None) == direct
    assert 0 <= cell.link["loss"] <= 0.2 and 0 <= cell.link["jitter_s"] <= 0.02
    assert link_faults(9) != link_faults(10)
    assert TrialSpec.from_seed(9, through_cell=True, link={}).link == {}  # a clean link, asked for
    with pytest.raises(ValueError, match="link has unknown fault option"):
        TrialSpec.from_seed(9, link={"lossy": 0.1})


def test_a_small_spot_past_the_clouds_edge_is_found():
    """Trial 214 of the 1000-trial run: a 1.9 mm² spot near the rim, past the stereo cloud's edge,
    in view of one scan frame. A wall model 1 mm past the cloud has nothing under it, so it was
    never localized; 2.5 mm (the default ``surface_margin_mm``) holds it."""
    r = run_trial(TrialSpec.from_seed(214))
    assert r.traceback == "", r.traceback
    assert r.success and r.residues[0]["shape"] == "spot" and r.residues[0]["detected"] and r.collisions == 0
    before = run_trial(TrialSpec.from_seed(214, options={"surface_margin_mm": 1.0}))
    assert not before.residues[0]["detected"] and before.reason == "residue missed"


def test_a_real_trial_through_the_cell_is_judged_by_the_tissue_and_the_link():
    """The spot trial, its plans sent through the hardware cell (registered by its own probes)
    over a lossy, jittery link: judged by the tissue, and by the stand-in's receive log."""
    spec = TrialSpec.from_seed(5, wet=False)
    phantom = dict(spec.phantom, residues=[{"shape": "spot", "params": {"diameter_mm": 2.2}, "center_mm": [1.0, -2.0],
                                            "angle_rad": 0.0}])
    spec = TrialSpec.from_seed(5, wet=False, phantom=phantom, drift_mm_per_min=(0.0, 0.0),
                               link={"loss": 0.15, "jitter_s": 0.01, "duplicate": 0.05, "seed": 5})
    r = run_trial(spec)
    assert r.traceback == "", r.traceback
    c = r.cell
    assert c["sent"] > 0 and 0 < c["applied"] < c["sent"] and c["unlogged"] == 0  # loss, and nothing ungated
    assert r.success and r.residues[0]["cleared"]
    assert json.loads(r.to_row()["cell"])["unlogged"] == 0


def test_local_cluster_holds_each_worker_to_its_threads():
    from distributed import Client

    from toolkit.trials import local_cluster

    def probe():
        import os

        import cv2
        import dask

        return (os.environ.get("NUMBA_NUM_THREADS"), cv2.getNumThreads(),
                dask.config.get("distributed.worker.profile.enabled"))

    with local_cluster(1, dashboard_address=None) as cluster, Client(cluster) as client:
        assert list(client.run(probe).values()) == [("1", 1, False)]
    with pytest.raises(ValueError, match="n_workers must be an int >= 1, got 0"):
        local_cluster(0)


def test_ablation_arms_run_the_same_seeds_and_are_compared_with_the_full_procedure(threads_client, tmp_path):
    from toolkit.trials.ablation import ABLATIONS, ablation_table, run_ablations

    arms = {"full procedure": {}, "wet cavities only": {"wet": True}, "a clumsy robot": {"error_scale": 1.5}}
    runs = run_ablations(10, seed=20, arms=arms, client=threads_client(2), out=tmp_path, progress=False,
                         trial=fake_trial)
    assert sorted(set(runs["arm"])) == sorted(arms)
    for arm in arms:  # the same seeds in every arm, each arm resumable in its own folder
        assert sorted(runs.loc[runs["arm"] == arm, "seed"]) == list(range(20, 30))
    assert runs.loc[runs["arm"] == "wet cavities only", "wet"].all()
    t = ablation_table(runs)
    assert list(t.index) == ["full procedure", "wet cavities only", "a clumsy robot"]
    full = runs[runs["arm"] == "full procedure"]
    assert t.loc["full procedure", "succeeded"] == int(full["success"].sum())
    # the fake trial fails every spec with error_scale >= 1.2: the clumsy arm fails them all
    assert t.loc["a clumsy robot", "succeeded"] == 0 and t.loc["a clumsy robot", "measurable"]
    from scipy.stats import fisher_exact

    k = int(full["success"].sum())
    assert t.loc["a clumsy robot", "p vs full procedure"] == pytest.approx(fisher_exact([[0, 10], [k, 10 - k]])[1])
    lo, hi = wilson_interval(k, 10)
    assert (t.loc["full procedure", "wilson low"], t.loc["full procedure", "wilson high"]) == pytest.approx((lo, hi))
    page = write_report(full, tmp_path / "trials.html", ablations=runs).read_text()
    assert "<h2>Ablations</h2>" in page and "a clumsy robot" in page
    with pytest.raises(ValueError, match="arms must be names of ABLATIONS"):
        run_ablations(2, arms=["no such arm"], client=threads_client(1), progress=False, trial=fake_trial)
    with pytest.raises(ValueError, match="baseline 'x' is not an arm"):
        ablation_table(runs, baseline="x")
    assert set(ABLATIONS) >= {"full procedure", "stereo only (no SFE correction)", "open loop (no feedback)",
                              "the thesis' segmentation", "wet cavities only"}


def test_the_ablation_table_compares_the_healthy_tissue_seed_by_seed():
    from toolkit.trials.ablation import ablation_markdown, ablation_table

    full = pd.DataFrame({"arm": "full procedure", "seed": range(10), "success": True, "reason": "",
                         "healthy_removed_mm2": np.arange(10.0) + 20})
    more = full.assign(arm="stereo only", healthy_removed_mm2=full["healthy_removed_mm2"] + [5, 4, 6, 5, 3, 7, 5, 4, 6, 5])
    same = full.assign(arm="same")
    t = ablation_table(pd.concat([full, more, same]))
    # every seed removed more: the exact two-sided signed-rank p is 2 / 2**10
    assert t.loc["stereo only", "healthy p vs full procedure"] == pytest.approx(2 / 1024)
    assert t.loc["stereo only", "healthy mm2 median"] == pytest.approx(24.5 + 5)
    assert np.isnan(t.loc["same", "healthy p vs full procedure"])  # no difference to test
    assert not t.loc["stereo only", "measurable"]  # the success rates are the same
    assert "29.5 mm² (p = 0.002)" in ablation_markdown(pd.concat([full, more]))
    # the figure: the success rates, and beside them each arm's healthy tissue less the full procedure's
    import matplotlib.pyplot as plt

    from toolkit.trials.ablation import _figure

    fig = _figure(t, pd.concat([full, more, same]))
    assert len(fig.axes) == 2 and [tk.get_text() for tk in fig.axes[0].get_yticklabels()][0] == "same (10/10)"
    plt.close(fig)
    assert len(_figure(t).axes) == 1


@pytest.mark.parametrize("argv, said", [
    (["--seed", "-1"], "argument --seed: must be an integer >= 0, got -1"),
    (["--scheduler", "garbage"], "argument --scheduler: client must be a scheduler address such as 'tcp://host:8786'"),
    (["--scheduler", "tcp://127.0.0.1:1"], "argument --scheduler: no Dask scheduler answered at 'tcp://127.0.0.1:1'"),
    (["--out", "{file}/trials"], "argument --out: cannot write to"),
])
def test_the_trials_command_line_answers_bad_input_in_one_line(tmp_path, capsys, monkeypatch, argv, said):
    """Exit code 2 and argparse's one line, before any work; an address where nothing listens
    gives up after the timeout instead of hanging."""
    import toolkit.trials.batch as batch
    from toolkit.trials.__main__ import main as trials_main

    monkeypatch.setattr(batch, "SCHEDULER_TIMEOUT_S", 1.0)
    (tmp_path / "a_file").write_text("")
    argv = [a.replace("{file}", str(tmp_path / "a_file")) for a in argv]
    with pytest.raises(SystemExit) as stop:
        trials_main(argv + ["--n", "1", "--no-progress"] + ([] if "--out" in argv else ["--out", str(tmp_path / "t")]))
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("python -m toolkit.trials: error: ") and said in err[-1]
    assert not any("Traceback" in line for line in err)
    assert not (tmp_path / "t").exists() or not any((tmp_path / "t").iterdir())  # no work was done


def test_a_trial_runs_its_linear_algebra_in_one_thread_wherever_it_runs(monkeypatch):
    """As in a Dask worker (whose nanny holds BLAS to one thread), so a trial in a notebook or a
    plain process ends as in the stored run: the sums' order otherwise changes the last bits, and
    borderline trials end otherwise (seed 26 did)."""
    from threadpoolctl import threadpool_info

    import toolkit.trials.run as run_module

    seen = []
    monkeypatch.setattr(run_module, "_run_trial", lambda spec: seen.append(
        {d["internal_api"]: d["num_threads"] for d in threadpool_info()}) or "done")
    outside = {d["internal_api"]: d["num_threads"] for d in threadpool_info()}
    assert run_module.run_trial(TrialSpec.from_seed(0)) == "done"
    assert seen and all(n == 1 for n in seen[0].values())
    assert {d["internal_api"]: d["num_threads"] for d in threadpool_info()} == outside  # and given back after
