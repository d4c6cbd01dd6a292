"""The main job (``python -m toolkit``) end to end."""

import html
import json

from toolkit.__main__ import job_tree, main
from toolkit.bt import Status


def test_main_job_runs_and_writes_its_outputs(tmp_path, capsys):
    assert main(["--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "Residues (measured on each residue's guidance plane):" in text
    assert "tendril_blob" in text and "contour_parallel" in text
    assert "(-) procedure C=0 [SUCCESS]" in text
    assert "Scan: 49 SFE frames" in text
    assert "missed where >= 5 % in view: 0; seen with nothing in view: 0" in text
    assert "Fluorescence frames 10 mm above each residue" in text
    assert "Localization: 2 residue(s) found on the surface, 2 in the phantom (0 missed, 0 extra)" in text
    assert "Time per subtask of the procedure (as in thesis Table 6.1" in text and "report reconstruction" in text
    assert "Procedure (AutoSurgeon(rank=1)): SUCCESS after 1 round(s)" in text
    assert "procedure success in ground truth (every residue detected and cleared, last check clean, no collision): True" in text
    assert "tracked camera poses off by" in text
    assert "Execution of the top-ranked plans with stereo + SFE feedback" in text and "() check [SUCCESS]" in text
    assert "Outcome in ground truth (the simulator's tissue state):" in text and "wall collisions 0" in text
    for name in ("phantom_default.png", "plans_default.png", "scan_default.png", "segmentation_default.png",
                 "reconstruction_default.png", "execution_default.png", "main_job_ticks.jsonl", "procedure_ticks.jsonl"):
        assert (tmp_path / name).stat().st_size > 0
    report = (tmp_path / "report.html").read_text()
    for section in ("Summary", "The procedure's tree (Fig. 2.4), final status", "Time per subtask (Table 6.1)", "Scan",
                    "Point cloud and residues (Fig. 6.6)", "Plans", "Executed paths", "Check images",
                    "Outcome in ground truth"):
        assert f"<h2>{html.escape(section)}</h2>" in report
    assert report.count("data:image/png;base64,") >= 7 and "<img" in report and 'src="out/' not in report
    from toolkit.planning import load_plans

    plans = load_plans(tmp_path / "plans_default.json")
    assert set(plans) == {1, 2} and all(len(ps) >= 1 for ps in plans.values())
    import open3d as o3d

    assert len(o3d.io.read_point_cloud(str(tmp_path / "cloud_default.ply")).points) > 10_000
    entries = [json.loads(line) for line in (tmp_path / "main_job_ticks.jsonl").read_text().splitlines()]
    assert entries[-1]["node"] == "procedure" and entries[-1]["new"] == "SUCCESS"


def test_bad_command_line_input_gets_one_line_and_exit_code_2(tmp_path, capsys):
    import pytest

    with pytest.raises(SystemExit) as stop:
        main(["--phantom", "no-such-phantom", "--out", str(tmp_path)])
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "argument --phantom: 'no-such-phantom' is neither a phantom in phantoms/" in err[-1] and "default" in err[-1]
    assert not any("Traceback" in line for line in err)


def test_main_job_reports_a_failing_step(tmp_path, capsys):
    tree = job_tree(phantom="no-such-phantom", out=tmp_path)  # past the command line, a step fails in the tree
    assert tree.run() is Status.FAILURE
    assert "name must be one of" in tree.node("build phantom").error
    assert tree.node("clean blackboard").status is Status.SUCCESS  # the recovery side ran


def test_job_tree_plans_a_random_phantom(tmp_path):
    tree = job_tree(seed=3, out=tmp_path)
    assert tree.run() is Status.SUCCESS
    phantom = tree.blackboard["phantom"]
    found = tree.blackboard["residues"]
    assert len(found) == len(phantom.residues)  # every residue found, none invented
    assert set(tree.blackboard["plans"]) == {r.id for r in found}
    assert len(tree.blackboard["segmentations"]) == 49
    for plans in tree.blackboard["plans"].values():
        assert all(p.metrics.coverage >= 0.995 for p in plans)
    executions, outcome = tree.blackboard["executions"], tree.blackboard["outcome"]
    assert set(executions) == set(tree.blackboard["plans"]) and all(ex.completed for ex in executions.values())
    assert set(outcome.initial_tumor_mm2) == {r.id for r in phantom.residues}  # judged against every true residue
    tree.blackboard["world"].close()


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
