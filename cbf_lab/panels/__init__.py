"""The interactive explorers: any scenario (a shipped one or your own file) run again as a slider moves.

- :mod:`~cbf_lab.panels.panel`: the one panel mechanism (:class:`Panel`: controls, a plain view
  function returning a Figure, an Output widget that holds its PNG);
- :mod:`~cbf_lab.panels.rerun`: a scenario run again with some parameters changed
  (:func:`rerun`, :func:`sweep`, :func:`with_obstacle_speed`); draws nothing;
- :mod:`~cbf_lab.panels.sliders`: one control per parameter (:data:`SLIDERS`, :func:`make_slider`);
- :mod:`~cbf_lab.panels.scenario`: the explorer of any scenario (:func:`scenario_view`,
  :func:`scenario_panel`), with or without a time slider.

Needs the ``notebooks`` extra (ipywidgets, matplotlib): ``pip install "cbf-lab[notebooks]"``.
The core package never imports it; the course's per-notebook helpers (:mod:`cbf_lab.course`)
build their panels on it.
"""

from cbf_lab.panels.panel import Panel, error_output, figure_of, figure_output
from cbf_lab.panels.rerun import rerun, sweep, with_obstacle_speed
from cbf_lab.panels.scenario import ScenarioView, scenario_panel, scenario_view
from cbf_lab.panels.sliders import SLIDERS, make_slider

__all__ = ["Panel", "error_output", "figure_of", "figure_output", "rerun", "sweep", "with_obstacle_speed",
           "ScenarioView", "scenario_panel", "scenario_view", "SLIDERS", "make_slider"]
