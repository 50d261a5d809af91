"""The course: everything only the notebooks use (per-notebook helpers, explorer panels, widgets).

The notebook helpers need the ``notebooks`` extra (ipywidgets, matplotlib): ``pip install "cbf-lab[notebooks]"``;
the editions and the grader the ``course`` extra (nbgrader): ``pip install "cbf-lab[course]"``.
The core package never imports it.
"""
