"""A real browser: notebook 07 in JupyterLab, in headless Chromium, clicked as a person would.

Debian's ``chromium`` package is driven by the Python ``playwright`` package through
``executable_path`` (there is no browser download here); ``make test`` installs chromium with
apt when it is missing. The notebook runs with ``TOOLKIT_TEST=browser``: its long loops are
short, but it does not click the plan chooser itself. This test does: it marks a forbidden
zone, asks for a re-plan, picks the second plan and approves it, approves the best plan of the
next residue, and then reads the saved notebook: no cell shows an error, and the procedure went
on with the plan that was clicked. A second person marks no zone and picks the first plan and
then the third: the notebook's closing checks hold for any choice.
"""

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOK = "07_full_procedure.ipynb"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--no-sandbox", "--disable-gpu", "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
         "--disable-quic"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    if not Path(CHROMIUM).exists():
        pytest.fail("Debian's chromium is not installed: `make test` installs it (apt-get install chromium)")
    root = tmp_path_factory.mktemp("lab")
    shutil.copy(ROOT / "notebooks" / NOTEBOOK, root / NOTEBOOK)
    port, token = _free_port(), "toolkit-browser-test"
    # every cell in the page (JupyterLab 4 only renders the cells in view by default), and no news pop-up
    settings = root / "settings"
    for ext, body in (("notebook-extension/tracker", '{"windowingMode": "none"}'),
                      ("apputils-extension/notification", '{"fetchNews": "false"}')):
        f = settings / "@jupyterlab" / f"{ext}.jupyterlab-settings"
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(body)
    env = {**os.environ, "TOOLKIT_TEST": "browser", "MPLBACKEND": "module://matplotlib_inline.backend_inline",
           "JUPYTERLAB_SETTINGS_DIR": str(settings), "JUPYTERLAB_WORKSPACES_DIR": str(root / "workspaces")}
    log = open(root / "lab.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "jupyter", "lab", "--no-browser", f"--port={port}",
                             "--ServerApp.ip=127.0.0.1", "--allow-root", f"--IdentityProvider.token={token}",
                             f"--ServerApp.root_dir={root}", "--ServerApp.disable_check_xsrf=True",
                             "--LabApp.news_url=", "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"],
                            cwd=root, env=env, stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    for _ in range(600):
        try:
            urllib.request.urlopen(f"{url}/api/status?token={token}", timeout=1)
            break
        except OSError:
            if proc.poll() is not None:
                pytest.fail(f"jupyter lab ended: {(root / 'lab.log').read_text()[-2000:]}")
            time.sleep(0.1)
    try:
        yield url, token, root
    finally:
        proc.terminate()
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


def _approve_when_shown(page, header_before: str, *, rank: int, timeout_s: float = 600) -> str:
    """Wait for the chooser to show a new residue, pick ``rank`` and click Approve; return the header."""
    header = _wait_new_header(page, header_before, timeout_s)
    page.locator(".widget-toggle-button", has_text=f"{rank} ").first.click()
    page.get_by_role("button", name="Approve").click()
    return header


def _wait_new_header(page, before: str, timeout_s: float) -> str:
    t0 = time.time()
    loc = page.locator(".widget-html-content", has_text="Pick one and approve").first
    while time.time() - t0 < timeout_s:
        if loc.count():
            text = loc.inner_text()
            if text != before and page.get_by_role("button", name="Approve").is_enabled():
                return text
        page.wait_for_timeout(250)
    raise AssertionError(f"the plan chooser showed no new residue within {timeout_s} s")


def _run_all(page) -> None:
    """Run > Run All Cells, once the kernel is idle; again if no cell started (a click while the
    kernel was still connecting is lost)."""
    page.locator(".jp-StatusBar-TextItem", has_text="Idle").first.wait_for(timeout=180_000)
    prompts = page.locator(".jp-CodeCell .jp-InputArea-prompt")
    for _ in range(5):
        page.locator(".lm-MenuBar-itemLabel", has_text="Run").first.click()
        page.locator(".lm-Menu-itemLabel", has_text="Run All Cells").first.click()
        for _ in range(40):
            if any(t.strip("[]: ") for t in prompts.all_inner_texts()):
                return
            page.wait_for_timeout(250)
    raise AssertionError("Run All Cells started no cell")


def _wait_all_ran(page, timeout_s: float) -> None:
    """Until every code cell shows an execution count (none pending: ``[*]``)."""
    t0 = time.time()
    prompts = page.locator(".jp-CodeCell .jp-InputArea-prompt")
    while time.time() - t0 < timeout_s:
        texts = prompts.all_inner_texts()
        if texts and all(t.strip("[]: ").isdigit() for t in texts):
            return
        page.wait_for_timeout(500)
    raise AssertionError(f"the notebook had not run within {timeout_s} s: prompts {prompts.all_inner_texts()}")


def _set(page, label: str, value: str) -> None:
    box = page.locator(".widget-inline-hbox", has=page.locator(f"label:text-is('{label}')")).locator("input").first
    box.fill(value)
    box.press("Enter")


@pytest.mark.parametrize("path", ["zone, re-plan, rank 2, then rank 1", "no zone, rank 1, then rank 3"])
def test_a_person_picks_a_plan_in_jupyterlab(lab, path):
    """Two people, two ways through the chooser: the notebook's closing checks hold for both."""
    from playwright.sync_api import sync_playwright

    url, token, root = lab
    name = f"07_{'zone' if path.startswith('zone') else 'plain'}.ipynb"  # a notebook (and a kernel) per person
    shutil.copy(root / NOTEBOOK, root / name)
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=FLAGS)
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.set_default_timeout(120_000)
        # a workspace of its own: only this notebook open, so the page's cells are its cells
        page.goto(f"{url}/lab/workspaces/{Path(name).stem}/tree/{name}?token={token}")
        page.locator(".jp-Notebook .jp-Cell").first.wait_for()
        _run_all(page)

        try:
            (_click_through if path.startswith("zone") else _click_plainly)(page)
        except Exception:
            page.screenshot(path=str(root / f"failed_{name}.png"), full_page=False)
            (root / f"failed_{name}.html").write_text(page.content())
            raise
        page.screenshot(path=str(root / f"{name}.png"), full_page=False)
        errors_in_page = page.locator(".jp-OutputArea-output[data-mime-type='application/vnd.jupyter.stderr']",
                                      has_text="Traceback").count()
        page.keyboard.press("Control+s")
        page.wait_for_timeout(2000)
        browser.close()

    nb = json.loads((root / name).read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    errors = [o for c in code for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors and not errors_in_page, errors[:1]
    assert all(c.get("execution_count") for c in code), "not every cell ran"
    text = "".join("".join(o.get("text", "")) for c in code for o in c.get("outputs", [])
                   if o.get("output_type") == "stream")  # a saved stream's text is a string or a list of lines
    if path.startswith("zone"):
        assert "(rank 2), coverage" in text  # the procedure went on with the plan that was clicked
        assert "SUCCESS after" in text
    else:
        assert "(rank 1), coverage" in text and "(rank 3), coverage" in text


def _click_through(page) -> None:
    """What the person does in the plan chooser."""
    # the first residue: mark a vessel, re-plan with it
    header = _wait_new_header(page, "", 600)
    page.get_by_text("Forbidden zones", exact=True).first.click()  # open the zones' section
    _set(page, "u [mm]", "1.5")
    _set(page, "v [mm]", "0")
    _set(page, "radius", "1")
    _set(page, "label", "vessel")
    page.get_by_role("button", name="Add zone").click()
    page.locator(".widget-html-content", has_text="new zone(s)").first.wait_for()
    page.get_by_role("button", name="Re-plan").click()
    # the re-planned residue: the second plan; the next residue: the best
    header = _approve_when_shown(page, header, rank=2, timeout_s=240)
    assert "attempt 2" in header
    header = _approve_when_shown(page, header, rank=1, timeout_s=240)
    _wait_all_ran(page, 900)


def _click_plainly(page) -> None:
    """Another person: no zone, the best plan for the first residue and the third for the
    second; then the best of whatever a later round shows, until every cell has run."""
    header = _approve_when_shown(page, "", rank=1, timeout_s=600)
    header = _approve_when_shown(page, header, rank=3, timeout_s=240)
    t0 = time.time()
    prompts = page.locator(".jp-CodeCell .jp-InputArea-prompt")
    while time.time() - t0 < 900:
        texts = prompts.all_inner_texts()
        if texts and all(t.strip("[]: ").isdigit() for t in texts):
            return
        try:
            header = _approve_when_shown(page, header, rank=1, timeout_s=5)
        except AssertionError:  # no new residue shown: the run goes on
            pass
    raise AssertionError(f"the notebook had not run within 900 s: prompts {prompts.all_inner_texts()}")
