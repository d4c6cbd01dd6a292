"""The documentation builds with no warnings (MkDocs, strict: a broken link between pages, a
missing page, a docstring whose parameters are not the signature's), and no page names a
``toolkit.`` object that does not exist. The README is held to the same."""

import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted((ROOT / "docs").rglob("*.md")) + [ROOT / "README.md"]
DOTTED = re.compile(r"`(toolkit(?:\.\w+)+)")


def test_the_docs_build_strict(tmp_path):
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(tmp_path / "site")],
                          cwd=ROOT, capture_output=True, text=True, env={"NO_MKDOCS_2_WARNING": "1",
                                                                        **__import__("os").environ})
    assert done.returncode == 0, done.stdout + done.stderr
    api = (tmp_path / "site" / "api" / "planning" / "index.html").read_text()
    assert "plan_residue" in api and "Parameters" in api  # the reference is the docstrings'


def _resolves(dotted: str) -> bool:
    """``toolkit.a.b.c``: a module, or an attribute chain from the longest module prefix."""
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        try:
            for name in parts[k:]:
                obj = getattr(obj, name)
        except AttributeError:
            return False
        return True
    return False


def test_every_named_toolkit_object_exists():
    missing = {}
    for page in PAGES:
        for dotted in set(DOTTED.findall(page.read_text())):
            if not _resolves(dotted.rstrip(".")):
                missing.setdefault(page.relative_to(ROOT).as_posix(), []).append(dotted)
    assert not missing, f"pages name toolkit objects that do not exist: {missing}"


@pytest.mark.parametrize("dotted, ok", [("toolkit.planning.plan_residue", True), ("toolkit.tool.Tool.area_mm2", True),
                                        ("toolkit.planning.no_such_function", False), ("toolkit.robot.cell", False)])
def test_the_name_check_by_hand(dotted, ok):
    assert _resolves(dotted) is ok
