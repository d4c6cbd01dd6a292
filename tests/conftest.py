"""Test configuration: hypothesis runs derandomized in CI, so a CI run is reproducible.

Locally (no CI variable) hypothesis explores new random examples each run.
"""

import contextlib
import io
import os

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.fixture(scope="session")
def main_job(tmp_path_factory):
    """The main job (``python -m toolkit``) on the default phantom, run once per session.

    (tree, status, out dir, what it printed). Its procedure is ``run_procedure`` on
    ``World(seed=0)``, which the procedure's own tests read too; the world stays open to the end.
    """
    from toolkit.__main__ import job_tree, summarize

    out = tmp_path_factory.mktemp("main_job")
    tree = job_tree(out=out)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        status = tree.run()
        summarize(tree, out)
    yield tree, status, out, printed.getvalue()
    if "world" in tree.blackboard:
        tree.blackboard["world"].close()
