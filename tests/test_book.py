"""The course site (``make book``): its build code, the built site in a real browser, and the
hosted-service environment.

The build code's tests (widget views -> last image + note, the run box, the sources' layout)
run wherever Sphinx is installed (the book extra), ``make test`` included. The rest is run by
``make test-book``, which builds the book first and sets ``CBF_LAB_TEST_BOOK=1``; elsewhere it is
skipped with the reason. The browser tests serve ``book/_build/html`` on 127.0.0.1 and open every
page in headless Chromium (``/usr/bin/chromium`` driven by playwright) with every other host
unresolvable, then check what a reader sees: no console error, no failed request, no request off
this machine, every internal link and anchor resolves, the notebooks' figures are shown, every
formula was typeset, no widget view is left, the search box finds pages. Screenshots of the
landing page and of the Fig. 2 page (notebook 05) are saved in ``book/_build/screenshots/``.
The slow test installs ``binder/requirements.txt`` into a fresh venv and imports the course."""

from __future__ import annotations

import functools
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import urldefrag, urlsplit

import pytest

ROOT = Path(__file__).resolve().parent.parent
HTML = ROOT / "book" / "_build" / "html"  # make book: the student edition
BOOK_SRC = ROOT / "book" / "_build" / "src"
SCREENSHOTS = ROOT / "book" / "_build" / "screenshots"
CHROMIUM = Path("/usr/bin/chromium")
# Debian's chromium headless as root, every outside host unresolvable (the page must work offline).
CHROMIUM_ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync",
    "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
# The start page is text only (the paper in one page, the map of the series): no figure yet; issue 20
# asks for one there too, which is the notebook's to add (the book shows the committed outputs).
TEXT_ONLY: set[str] = set()  # every notebook page shows a figure (00: the S1 animation)

RUN_BOOK = os.environ.get("CBF_LAB_TEST_BOOK") == "1"
needs_book = pytest.mark.skipif(not RUN_BOOK, reason="the course site is tested by `make test-book` "
                                "(it builds the book, then sets CBF_LAB_TEST_BOOK=1)")
try:
    import playwright.sync_api as pw
except ImportError:  # pragma: no cover - depends on the machine
    pw = None
needs_browser = pytest.mark.skipif(
    pw is None or not CHROMIUM.is_file(),
    reason="needs playwright (pip: the book extra) and Chromium at /usr/bin/chromium (apt-get install chromium)")


def _load(name: str, path: Path):
    pytest.importorskip("sphinx", reason="the book's build code needs Sphinx (pip: the book extra; make book)")
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _static_notebooks():
    return _load("static_notebooks", ROOT / "book" / "_ext" / "static_notebooks.py")


def _book_build():
    return _load("book_build", ROOT / "book" / "build.py")


# ---- the build code, without a browser (also run by `make test` where Sphinx is installed) ----

PNG_A, PNG_B = "iVBORw0KGgoAAAAA", "iVBORw0KGgoBBBBB"


def _panel_notebook(outputs_in_panel: list[dict]) -> dict:
    """A notebook whose second cell shows a panel: VBox(slider, Output(outputs_in_panel))."""
    state = {
        "box": {"model_name": "VBoxModel", "state": {"children": ["IPY_MODEL_slider", "IPY_MODEL_out"]}},
        "slider": {"model_name": "FloatSliderModel", "state": {"description": "alpha (1/s)", "value": 1.5}},
        "out": {"model_name": "OutputModel", "state": {"outputs": outputs_in_panel}},
        "layout": {"model_name": "LayoutModel", "state": {}},
    }
    view = {"output_type": "display_data", "metadata": {},
            "data": {"application/vnd.jupyter.widget-view+json": {"model_id": "box", "version_major": 2},
                     "text/plain": "ScenarioPanel(children=(...))"}}
    return {
        "nbformat": 4, "nbformat_minor": 5,
        "metadata": {"widgets": {"application/vnd.jupyter.widget-state+json": {"state": state}}},
        "cells": [
            {"cell_type": "markdown", "id": "a", "metadata": {}, "source": "# 05 · Title"},
            {"cell_type": "code", "id": "b", "metadata": {}, "execution_count": 1, "source": "panel()",
             "outputs": [{"output_type": "stream", "name": "stdout", "text": "ready\n"}, view]},
        ],
    }


def _png(data: str) -> dict:
    return {"output_type": "display_data", "metadata": {}, "data": {"image/png": data, "text/plain": "<Figure>"}}


def test_a_widget_view_becomes_its_last_image_and_a_note():
    static = _static_notebooks()
    nb = _panel_notebook([_png(PNG_A), _png(PNG_B)])
    before = json.dumps(nb, sort_keys=True)
    out = static.static_notebook(nb, "05_x.ipynb", "https://example.org/cbf-lab")
    assert json.dumps(nb, sort_keys=True) == before  # the input is not modified
    assert "widgets" not in out["metadata"]
    title, banner, code, note = out["cells"]
    assert title["source"] == "# 05 · Title"
    assert "Run this notebook" in banner["source"] and "make lab" in banner["source"]
    assert '%pip install "cbf-lab[notebooks] @ git+https://example.org/cbf-lab"' in banner["source"]
    assert "{download}`download the notebook <05_x.ipynb>`" in banner["source"]
    stream, image = code["outputs"]
    assert stream["text"] == "ready\n"
    assert image["data"] == {"image/png": PNG_B, "text/plain": "<panel snapshot>"}  # the last one
    assert "Live panel" in note["source"] and "still image" in note["source"]
    assert "`alpha (1/s) = 1.5`" in note["source"] and "../running.md" in note["source"]
    assert len({c["id"] for c in out["cells"]}) == 4


def test_a_widget_view_without_a_stored_image_becomes_a_note_alone():
    static = _static_notebooks()
    for panel_outputs in ([], [{"output_type": "stream", "name": "stdout", "text": "x"}]):
        out = static.static_notebook(_panel_notebook(panel_outputs), "05_x.ipynb", "https://REPO_URL")
        code, note = out["cells"][2], out["cells"][3]
        assert [o["output_type"] for o in code["outputs"]] == ["stream"]
        assert "Live panel" in note["source"] and "cannot run it" in note["source"]
    # a view whose model the notebook did not store: the note alone, too
    nb = _panel_notebook([_png(PNG_A)])
    nb["metadata"] = {}
    out = static.static_notebook(nb, "05_x.ipynb", "https://REPO_URL")
    assert len(out["cells"][2]["outputs"]) == 1 and "cannot run it" in out["cells"][3]["source"]


@pytest.mark.parametrize("bad", [{"nbformat": 4, "nbformat_minor": 4, "cells": [{}]},
                                 {"nbformat": 3, "nbformat_minor": 0, "cells": [{}]},
                                 {"nbformat": 4, "nbformat_minor": 5, "cells": []}])
def test_a_notebook_without_cell_ids_or_cells_is_refused(bad):
    static = _static_notebooks()
    from sphinx.errors import ExtensionError

    with pytest.raises(ExtensionError, match="08_bad.ipynb: not an nbformat 4.5 notebook"):
        static.static_notebook(bad, "08_bad.ipynb", "https://REPO_URL")


def test_the_committed_notebooks_keep_no_widget_view():
    static = _static_notebooks()
    for nb_path in NOTEBOOKS:
        nb = json.loads(nb_path.read_text())
        views = sum("application/vnd.jupyter.widget-view+json" in o.get("data", {})
                    for c in nb["cells"] for o in c.get("outputs", []))
        out = static.static_notebook(nb, nb_path.name, "https://REPO_URL")
        text = json.dumps(out)
        assert "widget-view" not in text and "widget-state" not in text, nb_path.name
        assert sum("Live panel" in c["source"] for c in out["cells"] if c["cell_type"] == "markdown") == views
        assert len(out["cells"]) == len(nb["cells"]) + 1 + views


def test_titles_keep_their_formulas_for_the_search_page():
    static = _static_notebooks()
    from docutils import nodes

    title = nodes.title("", "", nodes.Text("04 · The CLFs: "), nodes.math("V_d", "V_d"), nodes.Text(" and "),
                        nodes.math("V_\\theta", "V_\\theta"))
    assert title.astext() == "04 · The CLFs: V_d and V_\\theta"  # what Sphinx indexes
    assert static.delimited_title(title) == "04 · The CLFs: \\(V_d\\) and \\(V_\\theta\\)"


def test_only_the_unused_mathjax_bundles_are_removed(tmp_path):
    static = _static_notebooks()
    for rel in ["tex-chtml.js", "tex-svg.js", "mml-chtml.js", "output/chtml/fonts/tex.js", "output/svg/fonts/tex.js",
                "input/tex/extensions/ams.js"]:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("x")
    assert static.trim_mathjax(tmp_path, "tex-chtml.js") == ["mml-chtml.js", "tex-svg.js", "output/svg"]
    left = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.js"))
    assert left == ["input/tex/extensions/ams.js", "output/chtml/fonts/tex.js", "tex-chtml.js"]
    # the bundle the pages load is never removed, even when it is one of the others
    assert "tex-svg.js" not in static.trim_mathjax(tmp_path, "tex-svg.js")


def test_book_sources_mirror_the_repository(tmp_path):
    build = _book_build()
    files = build.sources()
    assert {Path("notebooks") / nb.name for nb in NOTEBOOKS} <= set(files)
    assert {Path("index.md"), Path("results.md"), Path("README.md")} <= set(files)
    assert all(origin.is_file() for origin in files.values())
    # the landing page's Notes toctree lists what exists, nothing when nothing does
    assert build.notes_toctree({Path("index.md"): Path("x")}) == ""
    toc = build.notes_toctree({Path("docs/reference.md"): Path("x"), Path("notebooks/INSTRUCTOR.md"): Path("y")})
    assert toc.splitlines()[0] == "```{toctree}" and "docs/reference" in toc and "notebooks/INSTRUCTOR" in toc
    # copying rewrites only what changed and removes what is gone
    (tmp_path / "a.md").write_text("a")
    dest = tmp_path / "src"
    assert build.sync({Path("a.md"): tmp_path / "a.md"}, dest) == [Path("a.md")]
    assert build.sync({Path("a.md"): tmp_path / "a.md"}, dest) == []
    (dest / "stale.md").write_text("old")
    build.sync({Path("a.md"): tmp_path / "a.md"}, dest)
    assert sorted(p.name for p in dest.iterdir()) == ["a.md"]


def test_linked_repository_files_come_along(tmp_path):
    build = _book_build()
    page = tmp_path / "x.md"
    up_twice = "../" * 2  # a target above the repository (written so no path here climbs out of it)
    page.write_text("[a](../cbf_lab/data/params/paper.toml#L3) [b](https://example.org/x.toml) [c](#anchor)\n"
                    f"[d](reference.md) [e]({up_twice}outside.txt) [f](../no/such/file.toml) [g](/abs/path.toml)\n"
                    '![h](<../cbf_lab/data/params/authors.toml> "a title") [i](../notebooks/05_single_integrator.ipynb)\n')
    assert build.linked_files(Path("docs/x.md"), page) == [Path("cbf_lab/data/params/paper.toml"),
                                                           Path("cbf_lab/data/params/authors.toml")]
    # and from a notebook's markdown cells only
    nb = tmp_path / "n.ipynb"
    nb.write_text(json.dumps({"cells": [{"cell_type": "markdown", "source": ["see [p](../cbf_lab/data/params/paper.toml)"]},
                                        {"cell_type": "code", "source": "'[q](../cbf_lab/data/params/authors.toml)'"}]}))
    assert build.linked_files(Path("notebooks/n.ipynb"), nb) == [Path("cbf_lab/data/params/paper.toml")]


def test_a_landing_page_without_its_notes_marker_is_refused(tmp_path):
    build = _book_build()
    index = tmp_path / "index.md"
    index.write_text("# Title\n")
    with pytest.raises(SystemExit, match=r"index.md: expected one line starting with '<!-- book:notes', found 0"):
        build.page_bytes(Path("index.md"), index, {})


# ---- the built site in a real browser (make test-book) ----


@dataclass
class Visit:
    """What one page showed in the browser."""

    url: str
    console_errors: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)
    links: list[str] = field(default_factory=list)
    ids: set[str] = field(default_factory=set)
    figures: int = 0
    raw_tex: list[str] = field(default_factory=list)
    tex_errors: list[str] = field(default_factory=list)
    untypeset: int = 0
    typeset: int = 0
    text: str = ""


class _QuietHandler(SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # noqa: A002 - the base class's name
        pass


@pytest.fixture(scope="module")
def base_url():
    if not (HTML / "index.html").is_file():
        pytest.fail(f"{HTML.relative_to(ROOT)}/index.html missing: run `make book` (make test-book does)")
    server = ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_QuietHandler, directory=str(HTML)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}/"
    server.shutdown()
    server.server_close()
    thread.join()


def _pages() -> list[str]:
    """Every HTML page of the site (not the theme's files under _static/ and the like)."""
    return sorted(p.relative_to(HTML).as_posix() for p in HTML.rglob("*.html")
                  if not any(part.startswith("_") for part in p.relative_to(HTML).parts))


# Text a reader sees (not code, not typeset math); what is left of TeX there; how much was typeset.
_INSPECT = r"""() => {
  const root = document.body;
  const skip = new Set(['PRE', 'CODE', 'SCRIPT', 'STYLE', 'MJX-CONTAINER', 'TEXTAREA']);
  const walker = document.createTreeWalker(root, NodeFilter.SHOW_TEXT, {acceptNode(node) {
    for (let e = node.parentElement; e && e !== root; e = e.parentElement)
      if (skip.has(e.tagName)) return NodeFilter.FILTER_REJECT;
    // what is displayed (not the print-only header, not a closed menu's hidden items)
    if (!node.parentElement.checkVisibility({visibilityProperty: true})) return NodeFilter.FILTER_REJECT;
    return NodeFilter.FILTER_ACCEPT;
  }});
  let text = '';
  while (walker.nextNode()) text += walker.currentNode.nodeValue;
  // $ or $$, \( \) \[ \] or a TeX command (\theta, \begin) left as text
  const rawTex = text.match(/.{0,40}(\$|\\[()[\]A-Za-z]).{0,40}/g) || [];
  const maths = [...root.querySelectorAll('.math')];
  const figures = [...root.querySelectorAll('.cell_output img')].filter(
    img => img.complete && img.naturalWidth > 0 && img.getBoundingClientRect().width > 0);
  return {
    text, rawTex,
    untypeset: maths.filter(e => !e.querySelector('mjx-container')).length,
    typeset: root.querySelectorAll('mjx-container').length,
    texErrors: [...root.querySelectorAll('mjx-merror')].map(e => e.getAttribute('data-mjx-error') || e.textContent),
    figures: figures.length,
    links: [...document.querySelectorAll('a[href]')].map(a => a.href),
    ids: [...document.querySelectorAll('[id]')].map(e => e.id)
         .concat([...document.querySelectorAll('a[name]')].map(a => a.name)),
  };
}"""


def _visit(page, url: str) -> Visit:
    visit = Visit(url)
    page.on("console", lambda msg: msg.type == "error" and visit.console_errors.append(msg.text))
    page.on("pageerror", lambda exc: visit.console_errors.append(str(exc)))
    page.on("request", lambda req: visit.requests.append(req.url))
    page.on("requestfailed", lambda req: visit.failed.append(f"{req.url}: {req.failure}"))
    page.on("response", lambda resp: resp.status >= 400 and visit.failed.append(f"{resp.url}: HTTP {resp.status}"))
    page.goto(url, wait_until="load")
    # MathJax 3 resolves startup.promise after its first typeset (evaluate waits for it).
    page.wait_for_function("() => window.MathJax && MathJax.startup && MathJax.startup.promise")
    page.evaluate("() => MathJax.startup.promise.then(() => true)")
    page.wait_for_function("() => [...document.images].every(img => img.complete)")
    seen = page.evaluate(_INSPECT)
    visit.text, visit.raw_tex = seen["text"], seen["rawTex"]
    visit.untypeset, visit.typeset, visit.figures = seen["untypeset"], seen["typeset"], seen["figures"]
    visit.links, visit.ids = seen["links"], set(seen["ids"])
    visit.tex_errors = seen["texErrors"]
    return visit


@pytest.fixture(scope="module")
def browser():
    if pw is None or not CHROMIUM.is_file():
        pytest.skip("needs playwright (pip: the book extra) and Chromium at /usr/bin/chromium (apt-get install chromium)")
    with pw.sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
        yield chromium
        chromium.close()


@pytest.fixture(scope="module")
def visits(browser, base_url) -> dict[str, Visit]:
    """Every page opened once in a fresh context; screenshots of the landing and Fig. 2 pages."""
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    found = {}
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    for name in _pages():
        page = context.new_page()
        found[name] = _visit(page, base_url + name)
        if name == "index.html":
            page.screenshot(path=str(SCREENSHOTS / "landing.png"))
        if name == "notebooks/05_single_integrator.html":
            page.locator(".cell_output img").first.scroll_into_view_if_needed()
            page.screenshot(path=str(SCREENSHOTS / "fig2.png"))
        page.close()
    context.close()
    return found


@needs_book
@needs_browser
def test_every_page_is_there(visits):
    expected = {"index.html", "results.html", "speed.html", "errata.html", "running.html", "README.html",
                "search.html"}
    expected |= {f"notebooks/{nb.stem}.html" for nb in NOTEBOOKS}
    expected |= {f"docs/{p.stem}.html" for p in (ROOT / "docs").glob("*.md")}
    assert len(NOTEBOOKS) >= 10
    assert expected <= set(visits), f"pages missing from the site: {sorted(expected - set(visits))}"
    assert "notebooks/INSTRUCTOR.html" not in visits  # the student site: the guide is the instructor book's


@needs_book
@needs_browser
def test_no_console_error_no_failed_request_nothing_off_this_machine(visits, base_url):
    for name, visit in visits.items():
        assert not visit.console_errors, f"{name}: console errors {visit.console_errors}"
        assert not visit.failed, f"{name}: failed requests {visit.failed}"
        outside = [u for u in visit.requests if not u.startswith((base_url, "data:", "blob:"))]
        assert not outside, f"{name}: requests off this machine {outside}"


@needs_book
@needs_browser
def test_every_internal_link_resolves(visits, base_url):
    checked = 0
    for name, visit in visits.items():
        for link in visit.links:
            if not link.startswith(base_url):
                continue
            target, anchor = urldefrag(link)
            path = urlsplit(target).path.lstrip("/") or "index.html"
            if path.endswith("/"):
                path += "index.html"
            assert (HTML / path).is_file(), f"{name}: link to a missing file {link}"
            if anchor and path in visits:
                assert anchor in visits[path].ids, f"{name}: link to a missing anchor {link}"
            checked += 1
    assert checked > 100  # the navigation alone links every page from every page


@needs_book
@needs_browser
def test_notebook_pages_show_their_figures(visits):
    static = _static_notebooks()
    for nb_path in NOTEBOOKS:
        # what the student book shows: the student edition with the read-only cells' stored outputs
        nb = static.static_notebook(json.loads((BOOK_SRC / "notebooks" / nb_path.name).read_text()), nb_path.name, "")
        stored = sum("image/png" in out.get("data", {}) for cell in nb["cells"] for out in cell.get("outputs", []))
        visit = visits[f"notebooks/{nb_path.stem}.html"]
        assert visit.figures == stored, f"{nb_path.name}: {visit.figures} figures shown, {stored} stored"
        if nb_path.stem not in TEXT_ONLY:
            assert visit.figures >= 1, f"{nb_path.name}: no figure shown"


@needs_book
@needs_browser
def test_all_math_is_typeset(visits):
    for name, visit in visits.items():
        assert not visit.raw_tex, f"{name}: TeX left as text: {visit.raw_tex[:3]}"
        assert visit.untypeset == 0, f"{name}: {visit.untypeset} formulas not typeset"
        assert not visit.tex_errors, f"{name}: TeX errors: {visit.tex_errors[:3]}"  # e.g. an undefined \\bm
    # the pages that carry formulas: the landing page and most of the notebooks
    assert visits["index.html"].typeset >= 5
    assert sum(v.typeset > 0 for k, v in visits.items() if k.startswith("notebooks/")) >= 8


@needs_book
@needs_browser
def test_widget_views_are_static(visits):
    for nb_path in NOTEBOOKS:
        nb = json.loads(nb_path.read_text())
        views = sum("application/vnd.jupyter.widget-view+json" in out.get("data", {})
                    for cell in nb["cells"] for out in cell.get("outputs", []))
        visit = visits[f"notebooks/{nb_path.stem}.html"]
        assert "Loading widget" not in visit.text and "model_id" not in visit.text, nb_path.name
        html = (HTML / "notebooks" / f"{nb_path.stem}.html").read_text()
        assert html.count('<p class="admonition-title">Live panel</p>') == views, nb_path.name
        assert "jupyter-widgets" not in html and "require.js" not in html and "widget-state" not in html


@needs_book
@needs_browser
def test_each_notebook_page_says_how_to_run_it(visits):
    for nb_path in NOTEBOOKS:
        assert "Run this notebook" in visits[f"notebooks/{nb_path.stem}.html"].text, nb_path.name
        html = (HTML / "notebooks" / f"{nb_path.stem}.html").read_text()
        plain = html.replace('<span class="pre">', "").replace("</span>", "")
        box = plain[plain.index("Run this notebook"):][:3000]
        assert "jupyter lab" in box and "make lab" not in box, nb_path.name  # what a student has
        first_cell = ('%pip install "cbf-lab[notebooks] @ git+' if os.environ.get("CBF_LAB_REPO_URL")
                      else '%pip install "cbf_lab-0.1.0-py3-none-any.whl[notebooks]"')
        assert first_cell in html.replace("&quot;", '"'), nb_path.name


@needs_book
def test_no_published_page_holds_a_placeholder_or_a_solution_line():
    import html as html_lib
    import re

    import nbformat

    from cbf_lab.course.edition import distinctive_solution_lines

    pages = {p: html_lib.unescape(re.sub(r"<[^>]+>", "", p.read_text(encoding="utf-8"))) for p in HTML.rglob("*.html")}
    assert len(pages) >= 20
    for path, text in pages.items():
        assert not re.search(r"(?<!CBF_LAB_)REPO_URL", text), path  # the placeholder (not the variable's name)
    # one line of notebook 04's solution is also docs/own_model.md's example of a unicycle model: not a leak
    common = {"c, s = np.cos(x[2]), np.sin(x[2])"}
    secrets = [line for nb_path in NOTEBOOKS for line in distinctive_solution_lines(nbformat.read(nb_path, as_version=4))
               if line not in common]
    assert len(secrets) >= 50  # something to look for
    every_page = "\n".join(pages.values())
    leaked = [line for line in secrets if line in every_page]
    assert not leaked, leaked[:5]
    # and the downloadable notebooks (_downloads/) are the student edition too
    for nb_path in HTML.rglob("_downloads/*/*.ipynb"):
        text = "\n".join(c.source for c in nbformat.read(nb_path, as_version=4).cells)
        assert not [line for line in secrets if line in text], nb_path.name


@needs_book
@needs_browser
def test_search_works_offline(browser, base_url):
    page = browser.new_page()
    errors = []
    page.on("console", lambda msg: msg.type == "error" and errors.append(msg.text))
    page.goto(base_url + "search.html?q=clf", wait_until="load")
    page.locator("#search-results ul.search li").first.wait_for(timeout=20_000)
    page.evaluate("() => MathJax.startup.promise.then(() => MathJax.typesetPromise())")
    links = page.locator("#search-results ul.search li a")
    hits = links.evaluate_all("as => as.map(a => a.href)")
    titles = links.evaluate_all("as => as.map(a => a.cloneNode(true))"
                                ".map(a => { a.querySelectorAll('mjx-container').forEach(m => m.remove());"
                                " return a.textContent; })")
    typeset = page.locator("#search-results mjx-container").count()
    page.close()
    assert not errors
    assert any("04_clf_design.html" in h for h in hits), hits
    # the titles' formulas (04: "Designing the CLFs: V_d and V_theta") are typeset, not raw TeX
    assert typeset >= 2 and not [t for t in titles if re.search(r"[$_\\]", t)], titles


@needs_book
@needs_browser
def test_screenshots_saved(visits):
    for name in ("landing.png", "fig2.png"):
        shot = SCREENSHOTS / name
        assert shot.is_file() and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", shot


REQUIREMENTS = ROOT / "binder" / "requirements.txt"


@needs_book
@pytest.mark.slow
def test_hosted_service_requirements_install_the_course(tmp_path):
    """A fresh venv from binder/requirements.txt (as a repo2docker service does) imports the course,
    and so does the hosted first cell's ``pip install "cbf-lab[notebooks] @ git+URL"``."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    pip = [str(python), "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "install", "-r", str(REQUIREMENTS.relative_to(ROOT))], cwd=ROOT, check=True)
    subprocess.run([*pip, "check"], check=True)
    probe = ("import cbf_lab, cbf_lab.panels; from cbf_lab import load_scenario, load_params; "
             "sc = load_scenario('single_integrator'); load_params('paper', sc.dynamics); "
             "print(cbf_lab.__file__)")
    out = subprocess.run([str(python), "-c", probe], cwd=tmp_path, check=True, capture_output=True, text=True)
    # the package was installed into the venv (not found in the clone)
    assert Path(out.stdout.strip()).is_relative_to(venv), out.stdout
    # a hosted service's first cell: the same package from the repository's git (here: this clone's
    # HEAD; file://localhost/..., as the pip that venv brings rejects a git+file URL without a host)
    subprocess.run([*pip, "install", "--force-reinstall", "--no-deps",
                    f"cbf-lab[notebooks] @ git+file://localhost{ROOT.as_posix()}"], cwd=tmp_path, check=True)
    subprocess.run([*pip, "check"], check=True)
    out = subprocess.run([str(python), "-c", probe], cwd=tmp_path, check=True, capture_output=True, text=True)
    assert Path(out.stdout.strip()).is_relative_to(venv), out.stdout
    shutil.rmtree(venv)
