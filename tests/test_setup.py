"""The set-up files agree: environment.yml names what pyproject.toml names, with the same bounds."""

import re
import tomllib
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def _requirement(text: str) -> tuple[str, str]:
    """(normalised name, specifier without spaces) of a requirement such as ``py_trees >= 2.2``."""
    m = re.match(r"\s*([A-Za-z0-9_.\-]+)\s*(.*)$", text)
    return re.sub(r"[-_.]+", "-", m.group(1)).lower(), m.group(2).replace(" ", "")


def _pyproject() -> dict:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return dict(_requirement(r) for r in project["dependencies"] + project["optional-dependencies"]["test"])


def _conda() -> dict:
    env = yaml.safe_load((ROOT / "environment.yml").read_text())
    out = {}
    for item in env["dependencies"]:
        for r in item["pip"] if isinstance(item, dict) else [item]:
            name, spec = _requirement(r)
            out[name] = spec
    return out


def test_environment_yml_names_what_pyproject_names():
    conda, pip = _conda(), _pyproject()
    missing = sorted(set(pip) - set(conda))
    assert not missing, f"environment.yml lacks {missing}"
    differ = {k: (pip[k], conda[k]) for k in pip if conda[k] != pip[k]}
    assert not differ, f"bounds differ (pyproject, environment.yml): {differ}"
    # and nothing of its own but conda's python, pip and the system library open3d needs
    assert set(conda) - set(pip) == {"python", "pip", "libusb"}


def test_the_requirement_parser_by_hand():
    assert _requirement("py_trees>=2.2") == ("py-trees", ">=2.2")
    assert _requirement("ipykernel >= 6.29, <7") == ("ipykernel", ">=6.29,<7")
    assert _requirement("python=3.11") == ("python", "=3.11")
