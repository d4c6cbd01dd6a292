"""The main job (``python -m toolkit``) end to end.

The job runs once per test session (the ``main_job`` fixture in ``conftest.py``, on the default
phantom); the tests read its results: the blackboard, the procedure's result, the simulator's
tissue and the files written.
"""

import html
import json

import numpy as np
import pytest

from toolkit.__main__ import job_tree, main
from toolkit.bt import Status


@pytest.fixture
def job(main_job):
    return main_job


def test_main_job_clears_the_default_phantom_in_ground_truth(job):
    tree, status, _, _ = job
    assert status is Status.SUCCESS and not any(node.error for node in tree.nodes)
    bb = tree.blackboard
    result, phantom = bb["result"], bb["phantom"]
    assert result.status is Status.SUCCESS and len(result.rounds) == 1
    assert result.outcome.success  # judged by the simulator's tissue, not the procedure's belief
    tissue = bb["world"].tissue.outcome()
    assert set(tissue.initial_tumor_mm2) == {r.id for r in phantom.residues}
    for rid, area in tissue.initial_tumor_mm2.items():
        assert tissue.residual_tumor_mm2[rid] <= 0.005 * area, rid
    assert len(tissue.collisions) == 0
    assert result.tree.root.status is Status.SUCCESS and result.tree.node("check").status is Status.SUCCESS


def test_main_job_reports_what_it_measured(job):
    from toolkit.viz import residue_comparison

    tree, _, _, printed = job
    bb = tree.blackboard
    phantom, frames = bb["phantom"], bb["frames"]
    assert len(frames) == 49 and len(bb["segmentations"]) == 49  # the 7x7 raster, every frame segmented
    tracked = [f.pose_error_mm for f in frames]
    assert 0 < np.mean(tracked) < 0.5  # the stereo tracker's poses, tenths of a millimetre off
    seg = bb["segmentation_table"]
    seen, much = seg["regions"] > 0, seg["largest share"] >= 0.05
    assert not (much & ~seen).any()  # no frame with >= 5 % of a residue in view missed it
    assert not (seen & (seg["largest share"] == 0)).any()  # nothing seen where no residue is in view
    found = bb["residues"]
    matched = residue_comparison(found, phantom.residues)["true residue"]
    assert len(found) == len(phantom.residues) == matched.nunique() == 2  # none missed, none invented
    assert set(bb["plans"]) == {r.id for r in found}
    for plans in bb["plans"].values():
        assert plans and all(p.metrics.coverage >= 0.995 for p in plans)
    executions = bb["executions"]
    assert set(executions) == set(bb["plans"]) and all(ex.completed for ex in executions.values())
    table = bb["result"].time_table()
    assert {"scanning", "execute", "check"} <= set(table.index) and (table["robot_s"] >= 0).all()
    assert set(bb["timings"]) >= {"build phantom", "run procedure", "report execution", "write exports"}
    assert tree.to_ascii() in printed and bb["result"].tree.to_ascii() in printed  # both trees, as they ended
    from toolkit.trials import load_stored, summary

    assert bb["trials_summary"] == summary(load_stored())  # the stored run of 100 trials, in context


def test_main_job_writes_its_files(job):
    import open3d as o3d

    from toolkit.planning import load_plans

    tree, _, out, _ = job
    bb = tree.blackboard
    name = bb["phantom"].name
    for figure in ("phantom", "plans", "scan", "segmentation", "reconstruction", "execution"):
        assert (out / f"{figure}_{name}.png").stat().st_size > 0
    plans = load_plans(out / f"plans_{name}.json")
    assert {rid: [p.pattern for p in ps] for rid, ps in plans.items()} == {
        rid: [p.pattern for p in ps] for rid, ps in bb["result"].rounds[0]["plans"].items()}
    cloud = o3d.io.read_point_cloud(str(out / f"cloud_{name}.ply"))
    assert len(cloud.points) == len(bb["reconstruction"].points)
    job_log = [json.loads(line) for line in (out / "main_job_ticks.jsonl").read_text().splitlines()]
    assert len(job_log) == len(tree.log) and job_log[-1]["node"] == "procedure" and job_log[-1]["new"] == "SUCCESS"
    procedure_log = [json.loads(line) for line in (out / "procedure_ticks.jsonl").read_text().splitlines()]
    assert procedure_log[-1]["new"] == "SUCCESS"
    report = (out / "report.html").read_text()
    for section in ("Summary", "The procedure's tree (Fig. 2.4), final status", "Time per subtask (Table 6.1)", "Scan",
                    "Point cloud and residues (Fig. 6.6)", "Plans", "Executed paths", "Check images",
                    "Outcome in ground truth"):
        assert f"<h2>{html.escape(section)}</h2>" in report
    assert report.count("data:image/png;base64,") >= 7 and 'src="out/' not in report  # self-contained


def test_bad_command_line_input_gets_one_line_and_exit_code_2(tmp_path, capsys):
    import pytest

    with pytest.raises(SystemExit) as stop:
        main(["--phantom", "no-such-phantom", "--out", str(tmp_path)])
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "argument --phantom: 'no-such-phantom' is neither a phantom in phantoms/" in err[-1] and "default" in err[-1]
    assert not any("Traceback" in line for line in err)


@pytest.mark.parametrize("content, said", [("[1, 2]", "a phantom definition is a JSON object, got a list"),
                                           ("not json", "is not JSON"),
                                           ('{"residues": 5}', "residues must be a list of 1 to 3 residues")])
def test_a_phantom_file_with_the_wrong_content_gets_one_line(tmp_path, capsys, content, said):
    (tmp_path / "mine.json").write_text(content)
    with pytest.raises(SystemExit) as stop:
        main(["--phantom", str(tmp_path / "mine.json"), "--out", str(tmp_path / "out")])
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("python -m toolkit: error: argument --phantom: ") and said in err[-1]
    assert not any("Traceback" in line for line in err)


@pytest.mark.parametrize("argv, said", [(["--seed", "-5"], "argument --seed: must be an integer >= 0, got -5"),
                                        (["--seed", "x"], "argument --seed: must be an integer >= 0, got 'x'"),
                                        (["--out", "{file}/out"], "argument --out: cannot write to")])
def test_a_bad_seed_or_out_gets_one_line(tmp_path, capsys, argv, said):
    (tmp_path / "a_file").write_text("")
    argv = [a.replace("{file}", str(tmp_path / "a_file")) for a in argv]
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert said in err[-1] and not any("Traceback" in line for line in err)


def test_main_job_reports_a_failing_step(tmp_path, capsys):
    tree = job_tree(phantom="no-such-phantom", out=tmp_path)  # past the command line, a step fails in the tree
    assert tree.run() is Status.FAILURE
    assert "name must be one of" in tree.node("build phantom").error
    assert tree.node("clean blackboard").status is Status.SUCCESS  # the recovery side ran


def test_contact_sheet_lays_jittered_scan_frames_on_the_grid():
    import numpy as np

    from toolkit.frames import Frame
    from toolkit.geometry import Intrinsics
    from toolkit.viz import contact_sheet

    rng = np.random.default_rng(0)
    frames = []
    for y in (-4.0, 0.0, 4.0):
        for x in (-4.0, 0.0, 4.0, 8.0):
            T = np.eye(4)
            T[:3, 3] = [x + rng.uniform(-0.6, 0.6), y + rng.uniform(-0.6, 0.6), 5.0]
            img = np.full((20, 20, 3), int(10 * (x + 5) + (y + 5)), np.uint8)
            frames.append(Frame(img, T, Intrinsics(10.0, 10.0, 9.5, 9.5)))
    sheet = contact_sheet(frames, tile_px=10)
    assert sheet.shape == (30, 40, 3)  # 3 rows x 4 columns despite the jitter
    assert sheet[25, 5, 0] == int(10 * 1 + 1) and sheet[5, 35, 0] == int(10 * 13 + 9)  # +y up, +x right


def test_interactive_asks_at_the_terminal(tmp_path):
    from toolkit.__main__ import _parser

    assert _parser().parse_args(["--interactive"]).interactive
    assert job_tree(out=tmp_path, interactive=True).blackboard["interactive"] is True
    assert job_tree(out=tmp_path).blackboard["interactive"] is False


def test_the_main_job_takes_the_tuners_options_file(tmp_path, capsys):
    from toolkit.imaging import save_segmentation_options

    path = save_segmentation_options({"min_tb": 1.4, "min_area_px": 60}, tmp_path / "tuned.json")
    assert job_tree(out=tmp_path, segmentation_options={"min_tb": 1.4}).blackboard["segmentation_options"] == {
        "min_tb": 1.4}
    (tmp_path / "bad.json").write_text('{"min_tb": "high"}')
    with pytest.raises(SystemExit) as exc:
        main(["--segmentation-options", str(tmp_path / "bad.json"), "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and "min_tb must be a number" in err[-1]
    from toolkit.imaging import segmentation_options

    assert segmentation_options(path) == {"min_tb": 1.4, "min_area_px": 60}
