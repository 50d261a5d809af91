"""The course: the per-notebook teaching helpers, the checkers, the editions and the grader.

The explorer panels every notebook uses are the library's own: :mod:`cbf_lab.panels`.

The notebook helpers need the ``notebooks`` extra (ipywidgets, matplotlib): ``pip install "cbf-lab[notebooks]"``;
the editions and the grader the ``course`` extra (nbgrader): ``pip install "cbf-lab[course]"``.
The core package never imports it.
"""
