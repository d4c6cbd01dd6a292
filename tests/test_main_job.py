"""The main job (``python -m toolkit``) end to end."""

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
    for name in ("phantom_default.png", "plans_default.png", "scan_default.png", "main_job_ticks.jsonl"):
        assert (tmp_path / name).stat().st_size > 0
    entries = [json.loads(line) for line in (tmp_path / "main_job_ticks.jsonl").read_text().splitlines()]
    assert entries[-1]["node"] == "procedure" and entries[-1]["new"] == "SUCCESS"


def test_main_job_reports_a_failing_step(tmp_path, capsys):
    assert main(["--phantom", "no-such-phantom", "--out", str(tmp_path)]) == 1
    captured = capsys.readouterr()
    assert "step 'build phantom' failed" in captured.err
    assert "name must be one of" in captured.err
    assert "() clean blackboard [SUCCESS]" in captured.out  # the recovery side ran


def test_job_tree_plans_a_random_phantom(tmp_path):
    tree = job_tree(seed=3, out=tmp_path)
    assert tree.run() is Status.SUCCESS
    phantom = tree.blackboard["phantom"]
    assert set(tree.blackboard["plans"]) == {r.id for r in phantom.residues}
    for plans in tree.blackboard["plans"].values():
        assert all(p.metrics.coverage >= 0.995 for p in plans)
