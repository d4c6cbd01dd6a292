"""The layers are the code's, not a discipline: import-linter checks the contracts in
pyproject.toml ([tool.importlinter]) on every import, those inside functions too. A room that
imports one above it, the simulator imported by the algorithms, control, the procedure or the
cell, or the ground truth's judge imported by anything but the main job and the trials fails
here, with the chain of imports that breaks the contract."""

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_import_contracts_hold(capsys, monkeypatch):
    from importlinter.cli import EXIT_STATUS_SUCCESS, lint_imports

    monkeypatch.chdir(ROOT)  # the contracts are in pyproject.toml
    status = lint_imports(config_filename=str(ROOT / "pyproject.toml"), no_cache=True, no_logo=True)
    out = capsys.readouterr().out
    assert status == EXIT_STATUS_SUCCESS, out
    assert "3 kept, 0 broken" in out


def test_a_room_that_imports_upwards_breaks_a_contract(tmp_path, capsys, monkeypatch):
    """The check can fail: a copy of the package whose control room imports the judge."""
    import shutil

    from importlinter.cli import EXIT_STATUS_ERROR, lint_imports

    shutil.copytree(ROOT / "toolkit", tmp_path / "toolkit", ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "toolkit" / "control" / "_upwards.py").write_text("from ..evaluation import procedure_outcome\n")
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    for name in [m for m in list(os.sys.modules) if m == "toolkit" or m.startswith("toolkit.")]:
        monkeypatch.delitem(os.sys.modules, name)
    status = lint_imports(config_filename=str(tmp_path / "pyproject.toml"), no_cache=True, no_logo=True)
    out = capsys.readouterr().out
    assert status == EXIT_STATUS_ERROR
    assert "toolkit.control._upwards -> toolkit.evaluation" in out and "BROKEN" in out
