"""cbf-lab: whole-body dynamic collision avoidance with time-varying CBFs (Huang et al.).

The data flow is one way::

    cbf_lab/data/*.toml -> Scenario, Params -> simulate() -> Record -> output (figures, report)

Where things live:

- :mod:`cbf_lab.geometry`: shapes and their RC-ESDF kernels (eqs. 21-22), exact clearance,
  frames and the chain rule (eqs. 15-20);
- :mod:`cbf_lab.barriers`: the CLFs (eqs. 12-14) and the CBF rows, sampled and exact;
- the core modules here: :mod:`~cbf_lab.dynamics` (the dynamics protocol, :class:`RobotModel`),
  :mod:`~cbf_lab.models` (models beyond the paper's), :mod:`~cbf_lab.controller` (the QP of
  eq. 24), :mod:`~cbf_lab.simulation`, :mod:`~cbf_lab.record`, :mod:`~cbf_lab.config`,
  :mod:`~cbf_lab.params`, :mod:`~cbf_lab.scenario`, :mod:`~cbf_lab.build` (scenarios and
  obstacles from Python), :mod:`~cbf_lab.tables` (a run as a flat row or a per-step table, for
  a DataFrame), :mod:`~cbf_lab.cli`;
- :mod:`cbf_lab.output`: the paper's figures and the claims report (needs matplotlib);
- :mod:`cbf_lab.study`: the seeded random scenarios, the sampling study and
  :func:`~cbf_lab.study.sweep.sweep` (a grid of scenarios and parameter sets, one row per run);
- :mod:`cbf_lab.panels`: the interactive explorers of any scenario, a shipped one or your own
  (sliders that rerun and redraw; needs the ``notebooks`` extra);
- :mod:`cbf_lab.course`: the course: per-notebook helpers, checkers, editions, grader.

``import cbf_lab`` imports neither matplotlib nor ipywidgets.
"""

from cbf_lab.build import circle_obstacle, make_scenario, polygon_obstacle, rectangle_obstacle
from cbf_lab.dynamics import MovingObstacle, RobotModel, SingleIntegrator, Unicycle, check_model
from cbf_lab.errors import (
    CbfLabError, InfeasibleQPError, ModelError, RelativeDegreeError, ScenarioError, ShapeError, SolverError, StateError,
)
from cbf_lab.models import DoubleIntegrator, LookAheadUnicycle
from cbf_lab.params import Params, load_params
from cbf_lab.record import Record
from cbf_lab.scenario import Scenario, load_scenario
from cbf_lab.simulation import simulate

__version__ = "0.1.0"

__all__ = [
    "CbfLabError", "InfeasibleQPError", "ModelError", "RelativeDegreeError", "ScenarioError", "ShapeError",
    "SolverError", "StateError", "Params", "load_params", "Record", "Scenario", "load_scenario", "simulate",
    "RobotModel", "SingleIntegrator", "Unicycle", "LookAheadUnicycle", "DoubleIntegrator", "check_model",
    "MovingObstacle", "circle_obstacle", "rectangle_obstacle", "polygon_obstacle", "make_scenario", "__version__",
]
