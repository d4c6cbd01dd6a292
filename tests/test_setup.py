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


def test_numbas_kernels_are_cached_outside_the_source_tree(tmp_path):
    """A read-only or shared checkout works: the compiled kernels go to the user's cache (or to
    $NUMBA_CACHE_DIR), whether numba was imported before the toolkit or not."""
    import os
    import subprocess
    import sys

    probe = ("import toolkit.sim.webcam as w, toolkit; "
             "print(toolkit.NUMBA_CACHE_DIR); print(w._wc_noise._cache._cache_path)")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    for first in ("", "import numba; "):
        out = subprocess.run([sys.executable, "-c", first + probe], capture_output=True, text=True, check=True,
                             env={**env, "XDG_CACHE_HOME": str(tmp_path / "xdg")}).stdout.split()
        assert Path(out[0]) == tmp_path / "xdg" / "ablation-toolkit" / "numba"
        assert Path(out[1]).is_relative_to(out[0]) and not Path(out[1]).is_relative_to(ROOT)
    chosen = tmp_path / "mine"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True,
                         env={**env, "NUMBA_CACHE_DIR": str(chosen)}).stdout.split()
    assert Path(out[0]) == chosen and Path(out[1]).is_relative_to(chosen)


def test_the_constraints_pin_every_dependency_within_pyprojects_bounds():
    """constraints.txt (what `make` installs with) pins each dependency of pyproject.toml, at a
    version its bounds allow: refreshing one without the other fails here."""
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, _, version = line.partition("==")
            assert version, f"constraints.txt pins exact versions, got {line!r}"
            pins[canonicalize_name(name)] = version
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    for text in project["dependencies"] + project["optional-dependencies"]["test"]:
        req = Requirement(text)
        name = canonicalize_name(req.name)
        assert name in pins, f"constraints.txt does not pin {req.name}"
        assert req.specifier.contains(pins[name], prereleases=True), f"{req.name}=={pins[name]} is outside {req}"
