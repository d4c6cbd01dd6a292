"""The notebook harness: notebooks are stored clean and follow the house layout.

The notebooks themselves run as tests under nbval (``make test`` collects ``notebooks/``).
"""

import json
import re
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    assert NOTEBOOKS, "notebooks/ holds no notebooks"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_is_stored_without_outputs(path):
    nb = json.loads(path.read_text())
    dirty = [i for i, c in enumerate(nb["cells"]) if c["cell_type"] == "code" and (c.get("outputs") or c.get("execution_count"))]
    assert not dirty, f"{path.name}: code cells {dirty} carry outputs or execution counts; clear them before committing"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_layout(path):
    assert re.fullmatch(r"\d\d_[a-z0-9_]+\.ipynb", path.name), "notebooks are numbered in teaching order"
    nb = json.loads(path.read_text())
    first = nb["cells"][0]
    assert first["cell_type"] == "markdown" and "teaches" in "".join(first["source"]), \
        "the first cell says what the notebook teaches"
    last_code = [c for c in nb["cells"] if c["cell_type"] == "code"][-1]
    assert "assert" in "".join(last_code["source"]), "the notebook ends with assert cells"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_every_cell_has_its_own_id(path):
    """nbformat 4.5 gives each cell an id; nbformat warns without one, and will refuse."""
    cells = json.loads(path.read_text())["cells"]
    missing = [i for i, c in enumerate(cells) if not c.get("id")]
    assert not missing, f"{path.name}: cells {missing} have no id"
    assert len({c["id"] for c in cells}) == len(cells), f"{path.name}: two cells share an id"


@pytest.mark.parametrize("person", ["halts", "skips"])
def test_notebook_07_holds_for_a_person_who_halts_or_skips(person, tmp_path, monkeypatch):
    """Notebook 07's cells after the run, and its closing asserts, on a real run in which the
    surgeon halts at the first choice, or skips every residue: only what is true of every run
    is asserted there, and no cell assumes a plan was approved or a residue checked."""
    from toolkit.evaluation import judged_procedure
    from toolkit.procedure import Decision, ProcedureOptions

    class Person:  # the chooser's decisions, without the widget
        def __init__(self):
            self.decisions = []

        def choose(self, residue, plans, context):
            d = Decision.halt("halted in the plan chooser") if person == "halts" else \
                Decision.skip("skipped in the plan chooser")
            self.decisions.append(d)
            return d

        def close(self):
            pass

    monkeypatch.setenv("TOOLKIT_TEST", "browser")  # a person's run: the notebook does not click for itself
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # where cell 13 would save an approval
    code = ["".join(c["source"]) for c in json.loads((NOTEBOOKS[0].parent / "07_full_procedure.ipynb").read_text())
            ["cells"] if c["cell_type"] == "code"]
    run = next(i for i, src in enumerate(code) if "judged_procedure(" in src)
    ns = {}
    exec(code[0], ns)  # the imports and the world
    assert ns["CLICK_FROM_CODE"] is False
    ns["display"] = lambda *args, **kwargs: None
    chooser = ns["chooser"] = Person()
    ns["out"] = tmp_path
    try:
        ns["result"] = judged_procedure(ns["world"], surgeon=chooser, options=ProcedureOptions(), out=tmp_path)
        assert [d.action for d in chooser.decisions] == (["halt"] if person == "halts" else ["skip", "skip"])
        for src in code[run + 1:]:
            exec(src, ns)
    finally:
        ns["world"].close()
