"""Sphinx configuration of the course site (``make book`` -> ``book/_build/html/``).

The site is built from the notebooks as committed (never re-executed) and works with no
network: MathJax, fonts and scripts are served from the site itself. See docs/commands.md,
"The course site".
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
import tomllib
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

# Which edition the site shows (book/build.py sets it): "student" (make book: the notebooks as
# handed out, no solution, no instructor guide) or "instructor" (make book-instructor).
book_edition = os.environ.get("CBF_LAB_BOOK_EDITION", "student")
if book_edition not in ("student", "instructor"):
    raise ValueError(f"CBF_LAB_BOOK_EDITION must be student or instructor, got {book_edition!r}")

# The one place the repository's address is set (CBF_LAB_REPO_URL, https:// or file://). A notebook
# page's "run this notebook" box shows the first cell for a hosted notebook service,
#     %pip install "cbf-lab[notebooks] @ git+<book_repo_url>"
# Unset, that cell installs the wheel instead ("<book_wheel>[notebooks]", uploaded next to the notebook):
# no page ever shows a placeholder address.
book_repo_url = os.environ.get("CBF_LAB_REPO_URL", "").strip()
if book_repo_url and (not re.fullmatch(r"(https|file)://[^\s\"'<>]+", book_repo_url) or "REPO_URL" in book_repo_url):
    raise ValueError(f"CBF_LAB_REPO_URL must be the repository's https:// or file:// address, got {book_repo_url!r}")
_version = tomllib.loads((HERE.parent / "pyproject.toml").read_text(encoding="utf-8"))["project"]["version"]
book_wheel = f"cbf_lab-{_version}-py3-none-any.whl"

# A change to the book's own extension re-reads every page (Sphinx does not track it otherwise).
book_ext_digest = hashlib.sha256((HERE / "_ext" / "static_notebooks.py").read_bytes()).hexdigest()

project = "cbf-lab"
author = "the cbf-lab authors"
copyright = "the cbf-lab authors"
html_title = "cbf-lab course"

extensions = [
    "myst_nb",
    "sphinx-mathjax-offline",  # MathJax 3 copied into _static/mathjax, no CDN
    "static_notebooks",  # widget views -> last image + note; "run this notebook" box
]

# The sources are laid out by book/build.py in book/_build/src/ (this file stays the
# configuration: sphinx-build -c book).
root_doc = "index"
# README.md (a page) goes from # to ###: a style choice of the README, not a broken page.
suppress_warnings = ["myst.header"]

# myst-nb: never execute; read the stored outputs.
nb_execution_mode = "off"
nb_ipywidgets_js = {}  # no require.js / widget manager from a CDN (views are replaced anyway)
nb_render_markdown_format = "myst"  # the claims tables notebooks print as Markdown
nb_merge_streams = True
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "substitution"]
# TeX macros the notebooks use beyond MathJax's defaults (\bm: bold math, as the paper writes vectors)
mathjax3_config = {"tex": {"macros": {"bm": ["\\boldsymbol{#1}", 1]}}}
_install = (f'%pip install "cbf-lab[notebooks] @ git+{book_repo_url}"' if book_repo_url
            else f'%pip install "{book_wheel}[notebooks]"')
_wheel_note = "" if book_repo_url else (
    f"With no repository address set for this site, the cell installs the wheel `{book_wheel}`: upload it next to "
    "the notebook (`python -m build --wheel` in the repository writes it to `dist/`; your instructor hands it out).")
_local = ("In the course folder your instructor hands out (the student edition: the notebooks, `docs/` and a "
          "README), with the package installed from its wheel (`pip install \"" + book_wheel + "[notebooks]\"`):\n\n"
          "```bash\njupyter lab      # JupyterLab on this folder (the widgets work); open the printed URL\n```"
          if book_edition == "student" else
          "In a clone of the repository, on a machine with Python 3.11 and `make`:\n\n"
          "```bash\nmake lab         # JupyterLab on notebooks/ (the widgets work); open the printed URL with its token\n"
          "make reproduce   # every figure and number of the paper into results/\n"
          "make test        # every test, the notebooks included (pytest + nbval, strict)\n```\n\n"
          "Each command creates the virtual environment `.venv/` on first use and reuses it afterwards.")
myst_substitutions = {"install_cell": f"```text\n{_install}\n```\n\n{_wheel_note}", "local_run": _local}
myst_heading_anchors = 3
myst_dmath_double_inline = True

html_theme = "sphinx_book_theme"
html_context = {"default_mode": "light"}  # no console error on a first visit
html_theme_options = {
    "home_page_in_toc": True,
    "show_toc_level": 2,
    "use_download_button": False,  # its .ipynb item needs _sources/; each notebook page links its .ipynb
    "use_fullscreen_button": False,
    "use_repository_button": False,
    "launch_buttons": {},
}
html_static_path = ["_static"]
html_css_files = ["book.css"]
html_js_files = ["search-math.js"]
html_favicon = "_static/favicon.svg"  # else the browser asks for /favicon.ico: a 404 in the console
html_show_search_summary = False  # summaries cut formulas in half; results list the page titles
html_last_updated_fmt = None
html_copy_source = False  # each notebook page links its .ipynb (_downloads/)
