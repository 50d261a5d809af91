"""Sphinx configuration of the course site (``make book`` -> ``book/_build/html/``).

The site is built from the notebooks as committed (never re-executed) and works with no
network: MathJax, fonts and scripts are served from the site itself. See docs/commands.md,
"The course site".
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

# The one place the repository's address is set. A notebook page's "run this notebook" box
# shows the first cell for a hosted notebook service,
#     %pip install "cbf-lab[notebooks] @ git+<book_repo_url>"
# The address is not known yet: set it here, or per build with CBF_LAB_REPO_URL.
book_repo_url = os.environ.get("CBF_LAB_REPO_URL", "https://REPO_URL")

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
myst_substitutions = {"install_cell": f'```text\n%pip install "cbf-lab[notebooks] @ git+{book_repo_url}"\n```'}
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
