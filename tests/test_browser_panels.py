"""Every explorer panel of the notebooks draws and redraws in a real browser.

One JupyterLab server (the project's venv, 127.0.0.1, a free port, a random token, no
browser of its own) serves a temporary copy of ``notebooks/``, with stored outputs and
widget state stripped so that every figure the browser shows comes from this run. Headless
Chromium (Debian's ``/usr/bin/chromium``, driven by the ``playwright`` package; every host
but 127.0.0.1 unreachable) opens each numbered notebook that stores a widget view, runs all
its cells, and for each panel checks, as a student would see it:

- a figure (an ``<img>``) is shown in the panel's output area once the cells have run;
- focusing the panel's first slider handle and pressing ArrowRight (a keyboard move, one
  step, released at once) replaces the figure by a different one (the image's data URI,
  i.e. its pixels, changes);
- no cell and no panel shows an error, a traceback or stderr output.

A screenshot of each panel before and after the move is saved under the test's temporary
directory; the paths are printed when a check fails.

Needs Chromium and playwright: ``make test`` installs both (``make browser``, apt-get for
Chromium; playwright comes with the ``test`` extra). Without them the module is skipped
with a message saying what to install, unless ``CBF_LAB_REQUIRE_BROWSER=1`` (set by
``.ci/run``), which turns the skip into a failure.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
CHROMIUM = Path(os.environ.get("CBF_LAB_CHROMIUM", "/usr/bin/chromium"))
#: Launch flags for Debian's Chromium, headless as root; the resolver rule blocks every outside host.
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
]
WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
#: Code that builds an explorer panel in a notebook's source.
PANEL_CALL = re.compile(r"\b(\w+_panel|\w+_explorer|Panel)\(")
#: Seconds: server start, one notebook's cells, the first figure once they ran, one redraw.
SERVER_TIMEOUT, RUN_TIMEOUT, FIRST_FIGURE_TIMEOUT, REDRAW_TIMEOUT = 120.0, 600.0, 30.0, 180.0


def panel_notebooks() -> list[Path]:
    """The numbered notebooks whose committed outputs hold at least one widget view."""
    return [path for path in sorted(NOTEBOOKS.glob("[0-9][0-9]_*.ipynb")) if stored_views(path)]


def stored_views(path: Path) -> int:
    """How many code-cell outputs of the committed notebook are widget views (one per panel)."""
    nb = json.loads(path.read_text())
    return sum(WIDGET_VIEW in out.get("data", {}) for cell in nb["cells"] if cell["cell_type"] == "code"
               for out in cell.get("outputs", []))


def _missing() -> str | None:
    """What is missing to run a browser here, as an install hint (None: nothing)."""
    missing = []
    if not os.access(CHROMIUM, os.X_OK):
        missing.append(f"Chromium at {CHROMIUM} (`apt-get install -y chromium`, or `make browser`)")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        missing.append("the playwright package (`pip install -e '.[test]'`; no browser download needed)")
    return " and ".join(missing) or None


_MISSING = _missing()
if _MISSING:
    if os.environ.get("CBF_LAB_REQUIRE_BROWSER") == "1":
        raise RuntimeError(f"CBF_LAB_REQUIRE_BROWSER=1 but the browser test needs {_MISSING}")
    pytest.skip(f"browser test skipped: install {_MISSING}", allow_module_level=True)

from playwright.sync_api import Browser, Locator, Page, sync_playwright  # noqa: E402


# ---------------------------------------------------------------------------- the server
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _strip(src: Path, dst: Path) -> None:
    """Copy a notebook without outputs, execution counts or stored widget state."""
    nb = json.loads(src.read_text())
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            cell["outputs"], cell["execution_count"] = [], None
    nb["metadata"].pop("widgets", None)
    dst.write_text(json.dumps(nb))


class Lab:
    """A JupyterLab server started for this module (see :func:`lab`)."""

    def __init__(self, root: Path, home: Path) -> None:
        self.root = root
        self.port = _free_port()
        self.token = secrets.token_hex(16)
        env = {k: v for k, v in os.environ.items() if not k.startswith(("JUPYTER", "MPLBACKEND"))}
        env.update(JUPYTER_CONFIG_DIR=str(home / "config"), JUPYTER_DATA_DIR=str(home / "data"),
                   JUPYTER_RUNTIME_DIR=str(home / "runtime"), JUPYTERLAB_SETTINGS_DIR=str(home / "settings"),
                   JUPYTERLAB_WORKSPACES_DIR=str(home / "workspaces"), IPYTHONDIR=str(home / "ipython"))
        cmd = [str(Path(sys.executable).parent / "jupyter"), "lab", "--no-browser", "--ServerApp.ip=127.0.0.1",
               f"--ServerApp.port={self.port}", "--ServerApp.port_retries=0",
               f"--IdentityProvider.token={self.token}", f"--ServerApp.root_dir={root}",
               "--LabApp.expose_app_in_browser=True", "--LabApp.news_url=",
               "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"]
        if os.geteuid() == 0:
            cmd.append("--allow-root")
        # no news or update prompts over the notebook (they would fetch from outside hosts, too)
        notification = home / "settings" / "@jupyterlab" / "apputils-extension" / "notification.jupyterlab-settings"
        notification.parent.mkdir(parents=True)
        notification.write_text(json.dumps({"fetchNews": "false", "checkForUpdates": False}))
        self.log_path = home / "lab.log"
        self._log = self.log_path.open("w")
        self.process = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT, env=env, cwd=root)
        self.url = f"http://127.0.0.1:{self.port}"
        try:
            self._wait_ready()
        except BaseException:
            self.stop()
            raise

    def api(self, path: str, method: str = "GET") -> Any:
        req = urllib.request.Request(f"{self.url}{path}", method=method,
                                     headers={"Authorization": f"token {self.token}"})
        with urllib.request.urlopen(req, timeout=10) as response:
            body = response.read()
        return json.loads(body) if body else None

    def _wait_ready(self) -> None:
        deadline = time.monotonic() + SERVER_TIMEOUT
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"JupyterLab exited ({self.process.returncode}); log:\n{self.log()}")
            try:
                self.api("/api/status")
                return
            except (urllib.error.URLError, ConnectionError, TimeoutError):
                time.sleep(0.5)
        raise RuntimeError(f"JupyterLab did not answer within {SERVER_TIMEOUT:.0f} s; log:\n{self.log()}")

    def shutdown_sessions(self) -> None:
        """Stop every kernel this server runs (one notebook at a time keeps the machine free)."""
        for session in self.api("/api/sessions"):
            self.api(f"/api/sessions/{session['id']}", method="DELETE")

    def log(self) -> str:
        self._log.flush()
        return self.log_path.read_text()[-4000:]

    def stop(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self._log.close()


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Lab]:
    """JupyterLab on a stripped copy of the panel notebooks (the repository is not touched)."""
    base = tmp_path_factory.mktemp("lab")
    root, home = base / "notebooks", base / "home"
    root.mkdir()
    home.mkdir()
    for path in panel_notebooks():
        _strip(path, root / path.name)
    server = Lab(root, home)
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    with sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield chromium
        finally:
            chromium.close()


# ---------------------------------------------------------------------------- the page
#: The cell outputs of the open notebook that show an error, a traceback or stderr.
JS_ERRORS = """() => Array.from(document.querySelectorAll(
    '.jp-NotebookPanel:not(.lm-mod-hidden) .jp-OutputArea-output[data-mime-type="application/vnd.jupyter.stderr"]'))
    .map(e => e.textContent.slice(0, 2000))"""

#: The open notebook's kernel status ("idle", "busy", ...; null before its session is ready).
JS_KERNEL = """() => {
    const panel = window.jupyterapp && window.jupyterapp.shell.currentWidget;
    const context = panel && panel.sessionContext;
    return context && context.isReady && context.session && context.session.kernel
        ? context.session.kernel.status : null;
}"""

#: Progress of "Run All Cells": code cells, how many show an execution count, whether one is queued.
JS_PROGRESS = """() => {
    const prompts = Array.from(document.querySelectorAll(
        '.jp-NotebookPanel:not(.lm-mod-hidden) .jp-CodeCell .jp-InputPrompt')).map(e => e.textContent.trim());
    return {cells: prompts.length, done: prompts.filter(t => /^\\[\\d+\\]:$/.test(t)).length,
            queued: prompts.some(t => t.includes('*'))};
}"""


def _wait_kernel_idle(page: Page, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while page.evaluate(JS_KERNEL) != "idle":
        if time.monotonic() > deadline:
            raise AssertionError(f"the kernel is not idle after {timeout:.0f} s: {page.evaluate(JS_KERNEL)}")
        time.sleep(0.5)


def _run_all(page: Page) -> list[str]:
    """Run > Run All Cells; wait until every code cell has run (or one failed) and the kernel is idle.

    Returns the texts of the outputs that show an error, a traceback or stderr (empty: none).
    """
    page.locator(".lm-MenuBar-itemLabel", has_text="Run").first.click()
    page.locator(".lm-Menu-itemLabel", has_text="Run All Cells").first.click()
    deadline = time.monotonic() + RUN_TIMEOUT
    last = None
    while time.monotonic() < deadline:
        time.sleep(1.0)
        errors = page.evaluate(JS_ERRORS)
        state = page.evaluate(JS_PROGRESS)
        if any(not e.strip() for e in errors):
            continue  # an error output that is still being rendered (its text comes a moment later)
        finished = errors or (state["cells"] and state["done"] == state["cells"])
        if not (finished and not state["queued"] and page.evaluate(JS_KERNEL) == "idle"):
            last = None
            continue
        # Finished, and the same at two polls a second apart: on a loaded machine the last cell's
        # error output can reach the page after its execution count and the kernel's idle.
        seen = (tuple(errors), state["done"], state["cells"])
        if seen == last:
            return errors
        last = seen
    raise AssertionError(f"cells did not finish within {RUN_TIMEOUT:.0f} s: {state}")


def _image_src(panel: Locator) -> str | None:
    """The data URI of the one loaded figure in the panel's Output widget (None: no figure)."""
    img = panel.locator(".widget-output img")
    if img.count() != 1:
        return None
    return img.evaluate("im => (im.complete && im.naturalWidth > 100) ? im.src : null")


def _wait_image(panel: Locator, not_equal: str | None, timeout: float) -> str | None:
    """Wait for a figure whose data URI differs from ``not_equal``; None if none comes within ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        src = _image_src(panel)
        if src is not None and src != not_equal:
            return src
        if time.monotonic() > deadline:
            return None
        time.sleep(0.5)


def _is_outside(url: str) -> bool:
    """Whether a request goes over the network to a host other than 127.0.0.1."""
    parts = urllib.parse.urlsplit(url)
    return parts.scheme in ("http", "https", "ws", "wss") and parts.hostname != "127.0.0.1"


@contextlib.contextmanager
def _notebook(browser: Browser, lab: Lab, name: str, shots: list[Path], tmp_path: Path) -> Iterator[Page]:
    """Open a notebook of the lab in a new page, wait for its kernel; on failure save the page
    and print every screenshot's path; always close the page and stop the kernel."""
    page = browser.new_page(viewport={"width": 1500, "height": 1100})
    outside: list[str] = []  # requests to any host but the lab's (blocked; the page must not need them)
    page.on("request", lambda r: outside.append(r.url) if _is_outside(r.url) else None)
    try:
        page.goto(f"{lab.url}/lab/tree/{name}?reset&token={lab.token}")
        page.wait_for_selector(".jp-NotebookPanel .jp-Notebook .jp-Cell", timeout=SERVER_TIMEOUT * 1000)
        _wait_kernel_idle(page, SERVER_TIMEOUT)
        yield page
        assert not outside, f"the page asked for outside hosts: {outside[:5]}"
    except BaseException:
        shots.append(tmp_path / f"{Path(name).stem}-page.png")
        page.screenshot(path=shots[-1], full_page=True)
        print("screenshots:", *shots, sep="\n  ")
        raise
    finally:
        page.close()
        lab.shutdown_sessions()


def _panels(page: Page) -> Locator:
    """The widget views in the cell outputs of the open notebook (one per panel)."""
    return page.locator(".jp-NotebookPanel:not(.lm-mod-hidden) .jp-OutputArea-output > .widget-vbox")


# ---------------------------------------------------------------------------- the tests
def test_every_notebook_with_a_panel_is_checked() -> None:
    """A notebook whose code builds a panel stores its widget view, so the test below opens it."""
    builds = [path for path in sorted(NOTEBOOKS.glob("[0-9][0-9]_*.ipynb"))
              if PANEL_CALL.search(path.read_text())]
    assert builds, "no notebook builds a panel: the pattern is out of date"
    assert builds == panel_notebooks()


def test_outside_requests_are_told_apart() -> None:
    assert _is_outside("https://cdn.jsdelivr.net/npm/x.js") and _is_outside("wss://example.org/socket")
    assert not _is_outside("http://127.0.0.1:8888/lab/api/settings") and not _is_outside("ws://127.0.0.1:1/k")
    assert not _is_outside("data:image/png;base64,iVBOR") and not _is_outside("blob:http://127.0.0.1:1/abc")


@pytest.mark.parametrize("path", panel_notebooks(), ids=lambda p: p.stem)
def test_panels_draw_and_redraw(path: Path, lab: Lab, browser: Browser, tmp_path: Path) -> None:
    """Run the notebook; each panel shows a figure, and a keyboard move of its first slider redraws it."""
    shots: list[Path] = []
    t0 = time.monotonic()
    with _notebook(browser, lab, path.name, shots, tmp_path) as page:
        t1 = time.monotonic()
        errors = _run_all(page)
        assert not errors, f"a cell shows an error or stderr:\n{errors[0]}"
        t2 = time.monotonic()
        print(f"{path.stem}: JupyterLab and kernel ready in {t1 - t0:.1f} s, cells ran in {t2 - t1:.1f} s")
        panels = _panels(page)
        expected = stored_views(path)
        assert panels.count() == expected, f"{panels.count()} panels shown, the notebook stores {expected}"
        for i in range(expected):
            panel = panels.nth(i)
            panel.scroll_into_view_if_needed()
            before = _wait_image(panel, None, FIRST_FIGURE_TIMEOUT)
            shots.append(tmp_path / f"{path.stem}-panel{i}-before.png")
            panel.screenshot(path=shots[-1])
            assert before is not None, f"panel {i}: no figure shown after the cells ran"
            if panel.locator(".widget-slider").count():  # a slider: focus its handle, one step right
                slider = panel.locator(".widget-slider").first
                label = slider.locator(".widget-label").text_content()
                readout = slider.locator(".widget-readout")
                value = readout.text_content
                old_value = value()
                slider.locator(".noUi-handle").focus()
                page.keyboard.press("ArrowRight")
            else:  # a panel of dropdowns only (notebook 10): pick the next option, as a user would
                dropdown = panel.locator(".widget-dropdown").first
                label = dropdown.locator(".widget-label").text_content()
                select = dropdown.locator("select")
                value = select.input_value
                old_value = value()
                index, count = select.evaluate("s => [s.selectedIndex, s.options.length]")
                select.select_option(index=(index + 1) % count)
            after = _wait_image(panel, before, REDRAW_TIMEOUT)
            shots.append(tmp_path / f"{path.stem}-panel{i}-after.png")
            panel.screenshot(path=shots[-1])
            new_value = value()
            assert new_value != old_value, f"panel {i}: slider {label!r} did not move"
            assert after is not None, f"panel {i}: the figure did not change after moving {label!r} to {new_value}"
            print(f"{path.stem} panel {i}: slider {label!r} {old_value} -> {new_value}: redrawn "
                  f"({time.monotonic() - t2:.1f} s)")
        errors = page.evaluate(JS_ERRORS)
        assert not errors, f"a panel shows an error or stderr after its slider moved:\n{errors[0]}"


def test_the_check_sees_a_blank_panel_and_an_error(lab: Lab, browser: Browser, tmp_path: Path) -> None:
    """The checks above can fail: an ``interactive`` that returns a Figure shows no figure in a
    browser (the bug this test module guards against), and a failing cell is reported."""
    name = "zz_broken_panel.ipynb"
    cells = [
        "import ipywidgets as widgets\nfrom matplotlib.figure import Figure\n\n"
        "def view(k):\n    fig = Figure()\n    fig.subplots().plot([0, k])\n    return fig\n\n"
        "widgets.interactive(view, k=widgets.IntSlider(value=1, min=0, max=5, continuous_update=False))",
        'raise ValueError("a cell that fails")',
    ]
    nb = {"cells": [{"cell_type": "code", "execution_count": None, "metadata": {}, "outputs": [], "source": c}
                    for c in cells],
          "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}},
          "nbformat": 4, "nbformat_minor": 5}
    (lab.root / name).write_text(json.dumps(nb))
    shots: list[Path] = []
    with _notebook(browser, lab, name, shots, tmp_path) as page:
        errors = _run_all(page)
        assert len(errors) == 1 and "ValueError" in errors[0] and "a cell that fails" in errors[0], errors
        panels = _panels(page)
        assert panels.count() == 1
        assert panels.first.locator(".widget-slider").count() == 1  # the slider is there ...
        assert _wait_image(panels.first, None, 5.0) is None  # ... but no figure
