r"""Sphinx extension: the committed notebooks as static book pages.

The notebooks are committed with the outputs of a clean run, widget views included. A static
page has no kernel, and myst-nb would load require.js and the widget manager from a CDN to draw
those views. This extension rewrites each notebook as Sphinx reads it (``source-read``), so the
committed files stay as they are:

- every widget view becomes its last image (the last PNG its Output widget holds, with the
  slider settings it was drawn at), followed by a note "run this notebook to use the panel";
  a view with no stored image becomes the note alone;
- the notebook's widget state is dropped, so myst-nb adds no widget script to the page;
- a box after the title says how to run the notebook: locally (``make lab``) or on a hosted
  notebook service, whose first cell installs the package from the repository
  (``book_repo_url`` in ``book/conf.py``).

After the build it removes the MathJax bundles the site does not load (sphinx-mathjax-offline
copies all of MathJax 3; the pages load ``tex-chtml.js``, which loads its fonts and TeX extensions
on demand: those stay). It also keeps the formulas of titles typeset on the search page: Sphinx indexes a title as its
plain text, where ``$V_d$`` becomes ``V_d``; the index gets ``\(V_d\)`` instead, which
``_static/search-math.js`` typesets with the site's MathJax.

Nothing here executes a notebook.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from docutils import nodes
from sphinx.application import Sphinx
from sphinx.errors import ExtensionError

WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
WIDGET_STATE = "application/vnd.jupyter.widget-state+json"

#: How to run the course, relative to a notebook page (a page of this book).
RUNNING_PAGE = "../running.md"


def _markdown_cell(source: str, cell_id: str) -> dict[str, Any]:
    return {"cell_type": "markdown", "id": cell_id, "metadata": {}, "source": source}


def _descendants(model_id: str, state: dict[str, Any]) -> list[dict[str, Any]]:
    """The widget models under ``model_id`` (itself first), depth first, in display order."""
    found: list[dict[str, Any]] = []
    stack, seen = [model_id], set()
    while stack:
        mid = stack.pop()
        if mid in seen or mid not in state:
            continue
        seen.add(mid)
        model = state[mid]
        found.append(model)
        children = model.get("state", {}).get("children", [])
        refs = [c[len("IPY_MODEL_"):] for c in children if isinstance(c, str) and c.startswith("IPY_MODEL_")]
        stack.extend(reversed(refs))
    return found


def _format_value(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def panel_snapshot(model_id: str, state: dict[str, Any]) -> tuple[dict[str, Any] | None, list[str]]:
    """The last image a stored widget view shows, and the control settings it was drawn at.

    Parameters
    ----------
    model_id : str
        The ``model_id`` of a widget-view output.
    state : dict
        The notebook's stored widget state (``metadata.widgets[...]["state"]``), model id ->
        ``{"model_name": ..., "state": {...}}``.

    Returns
    -------
    image : dict or None
        A ``display_data`` output holding the last ``image/png`` of the view's Output widgets,
        or None when the view stores no image.
    settings : list of str
        ``"description = value"`` of every control (a model with a description and a value)
        under the view, in display order.
    """
    image, settings = None, []
    for model in _descendants(model_id, state):
        values = model.get("state", {})
        if model.get("model_name") == "OutputModel":
            for out in values.get("outputs", []):
                png = out.get("data", {}).get("image/png")
                if png:
                    image = {"output_type": "display_data", "metadata": out.get("metadata", {}),
                             "data": {"image/png": png, "text/plain": "<panel snapshot>"}}
        elif values.get("description") and "value" in values:
            settings.append(f"{values['description']} = {_format_value(values['value'])}")
    return image, settings


def panel_note(settings: list[str], has_image: bool) -> str:
    """The box that stands for a live panel on a static page (MyST markdown)."""
    if has_image:
        text = "Shown here as a still image"
        if settings:
            text += ", drawn at " + "; ".join(f"`{s}`" for s in settings)
        text += "."
    else:
        text = "The notebook shows a panel here; a static page cannot run it."
    return (
        ":::{admonition} Live panel\n"
        ":class: note\n\n"
        f"{text} Run this notebook to use the panel: see [how to run the course]({RUNNING_PAGE}).\n"
        ":::\n"
    )


def install_line(repo_url: str, wheel: str) -> str:
    """The first cell of a hosted notebook: from the repository when its address is set, else from the wheel."""
    if repo_url:
        return f"%pip install \"cbf-lab[notebooks] @ git+{repo_url}\""
    return f"%pip install \"{wheel}[notebooks]\""


def run_banner(notebook_name: str, repo_url: str, edition: str = "instructor",
               wheel: str = "cbf_lab-0.1.0-py3-none-any.whl") -> str:
    """The box at the top of a notebook page: how to run this notebook (MyST markdown)."""
    if edition == "student":
        local = ("- **Locally**, in the course folder your instructor hands out (the student edition): "
                 "`jupyter lab`, then open it in JupyterLab (the sliders work there).\n")
        where = "the notebook as handed out, its solutions left for you to write"
    else:
        local = ("- **Locally**, in a clone of the repository: `make lab`, then open it in JupyterLab "
                 "(the sliders work there).\n")
        where = "the outputs of its last clean run"
    wheel_note = "" if repo_url else (f" (with the wheel `{wheel}` uploaded next to it: `python -m build --wheel` "
                                      "writes it to `dist/` in the repository, and your instructor hands it out)")
    return (
        "::::{admonition} Run this notebook\n"
        ":class: tip\n\n"
        f"This page shows `notebooks/{notebook_name}` with {where} "
        f"({{download}}`download the notebook <{notebook_name}>`).\n\n"
        + local +
        "- **On a hosted notebook service** (a JupyterHub, Colab, Binder): open or upload the "
        f"notebook and make this its first cell{wheel_note}:\n\n"
        "  ```text\n"
        f"  {install_line(repo_url, wheel)}\n"
        "  ```\n\n"
        f"More in [how to run the course]({RUNNING_PAGE}).\n"
        "::::\n"
    )


def static_notebook(nb: dict[str, Any], notebook_name: str, repo_url: str, edition: str = "instructor",
                    wheel: str = "cbf_lab-0.1.0-py3-none-any.whl") -> dict[str, Any]:
    """A copy of notebook ``nb`` (nbformat 4 JSON) for a static page.

    Widget views are replaced by :func:`panel_snapshot` and :func:`panel_note`, the widget
    state is removed, and :func:`run_banner` follows the first cell. ``nb`` is not modified.

    Raises
    ------
    ExtensionError
        When the notebook is not nbformat 4.5 or later (cells have ids) or has no cells.
    """
    if nb.get("nbformat") != 4 or nb.get("nbformat_minor", 0) < 5 or not nb.get("cells"):
        raise ExtensionError(f"{notebook_name}: not an nbformat 4.5 notebook with cells "
                             f"(nbformat {nb.get('nbformat')}.{nb.get('nbformat_minor')})")
    nb = json.loads(json.dumps(nb))
    widgets = nb.get("metadata", {}).pop("widgets", {})
    state = widgets.get(WIDGET_STATE, {}).get("state", {})
    cells: list[dict[str, Any]] = []
    for cell in nb["cells"]:
        notes = []
        if cell.get("cell_type") == "code":
            outputs = []
            for out in cell.get("outputs", []):
                view = out.get("data", {}).get(WIDGET_VIEW)
                if view is None:
                    outputs.append(out)
                    continue
                image, settings = panel_snapshot(view.get("model_id", ""), state)
                if image is not None:
                    outputs.append(image)
                notes.append(_markdown_cell(panel_note(settings, image is not None), f"book-panel-{len(cells)}"))
            cell["outputs"] = outputs
        cells.append(cell)
        cells.extend(notes)
    cells.insert(1, _markdown_cell(run_banner(notebook_name, repo_url, edition, wheel), "book-run-this-notebook"))
    nb["cells"] = cells
    return nb


def _on_source_read(app: Sphinx, docname: str, source: list[str]) -> None:
    path = Path(app.env.doc2path(docname))
    if path.suffix != ".ipynb":
        return
    nb = json.loads(source[0])
    source[0] = json.dumps(static_notebook(nb, path.name, app.config.book_repo_url, app.config.book_edition,
                                           app.config.book_wheel))


def delimited_title(title: nodes.Element) -> str:
    """The text of a title node with its formulas as ``\\(latex\\)`` (MathJax's inline delimiters)."""
    parts = []
    for node in title.findall(lambda n: isinstance(n, (nodes.math, nodes.Text))):
        if isinstance(node, nodes.math):
            parts.append(f"\\({node.astext()}\\)")
        elif not isinstance(node.parent, nodes.math):
            parts.append(str(node))
    return "".join(parts)


def _titles_with_math(app: Sphinx) -> dict[str, str]:
    """Plain text -> delimited text of every page and section title that holds a formula."""
    found = {}
    for docname in app.env.found_docs:
        doctree = app.env.get_doctree(docname)
        titles = list(doctree.findall(nodes.title))
        if docname in app.env.longtitles:
            titles.append(app.env.longtitles[docname])
        for title in titles:
            if any(True for _ in title.findall(nodes.math)):
                found[title.astext()] = delimited_title(title)
    return found


#: Self-contained MathJax bundles other than the one the pages load, and the SVG output.
UNUSED_MATHJAX = ["mml-chtml.js", "mml-svg.js", "node-main.js", "tex-chtml-full-speech.js", "tex-chtml-full.js",
                  "tex-mml-chtml.js", "tex-mml-svg.js", "tex-svg-full.js", "tex-svg.js", "output/svg.js", "output/svg"]


def trim_mathjax(mathjax_dir: Path, loaded: str) -> list[str]:
    """Remove :data:`UNUSED_MATHJAX` from ``mathjax_dir``, never ``loaded``; returns what was removed."""
    removed = []
    for rel in UNUSED_MATHJAX:
        path = mathjax_dir / rel
        if rel == loaded or not path.exists():
            continue
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()
        removed.append(rel)
    return removed


def _on_build_finished(app: Sphinx, exc: Exception | None) -> None:
    if exc is not None or app.builder.format != "html":
        return
    mathjax = Path(app.outdir) / "_static" / "mathjax"
    loaded = app.config.mathjax_path.removeprefix("mathjax/")
    if not (mathjax / loaded).is_file():
        raise ExtensionError(f"{mathjax / loaded}: the MathJax the pages load is missing (mathjax_path = "
                             f"{app.config.mathjax_path!r}; is sphinx-mathjax-offline installed?)")
    trim_mathjax(mathjax, loaded)
    path = Path(app.outdir) / "searchindex.js"
    text = path.read_text(encoding="utf-8")
    head, tail = "Search.setIndex(", ")"
    if not (text.startswith(head) and text.endswith(tail)):
        raise ExtensionError(f"{path}: not a Sphinx search index (Search.setIndex(...))")
    index = json.loads(text[len(head):-len(tail)])
    math = _titles_with_math(app)
    index["titles"] = [math.get(t, t) for t in index["titles"]]
    index["alltitles"] = {math.get(t, t): v for t, v in index["alltitles"].items()}
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(head + json.dumps(index, separators=(",", ":"), sort_keys=True) + tail, encoding="utf-8")
    tmp.replace(path)


def setup(app: Sphinx) -> dict[str, Any]:
    app.add_config_value("book_repo_url", "", "env", types=[str])
    app.add_config_value("book_edition", "student", "env", types=[str])
    app.add_config_value("book_wheel", "cbf_lab-0.1.0-py3-none-any.whl", "env", types=[str])
    app.add_config_value("book_ext_digest", "", "env", types=[str])
    app.connect("source-read", _on_source_read)
    app.connect("build-finished", _on_build_finished, priority=900)  # after sphinx-mathjax-offline
    # MathJax on every page, the search page included (its results list titles with formulas).
    app.set_html_assets_policy("always")
    return {"version": "1.0", "parallel_read_safe": True, "parallel_write_safe": True}
