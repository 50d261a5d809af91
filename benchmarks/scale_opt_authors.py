"""cbf-lab's side of the comparison with the scale-optimisation authors' own code.

The three scenarios of their ``scaled_optimization/`` folder (jihaoh98/SDF_CBF, commit
5e1a613), as cbf-lab scenario files (``data/scenarios/scale_opt/``) with their controller
settings (``data/params/scale_opt_authors.toml``): the unicycle among two moving rectangles
(cbf_gamma 1.8, beta_min 1.5), its static variant (cbf_gamma 0.8) and the single integrator with
one moving bar (cbf_gamma 1.0, beta_min 1.2); their robot, a 2 x 1 rectangle. ``cbf =
"scale_opt"`` with the default near-active band and, as their code, one CBF row per obstacle
(``rows_per_obstacle = 1``). Columns: steps until arrival (or the verdict
and its step), the exact minimum signed distance of the robot to the obstacles over the run
(``Record.clearance``), the median controller step. The authors' side and the commands are in
``benchmarks/results/scale_opt_authors.md``.

    PYTHONPATH=. .venv/bin/python benchmarks/scale_opt_authors.py > table.md
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cbf_lab import load_params, load_scenario, simulate
from cbf_lab.tables import summary_row

#: (label, scenario file, alpha = their cbf_gamma or None for the parameter set's).
SCENARIOS = (("unicycle, two moving rectangles", "unicycle_dynamic", None),
             ("unicycle, two static rectangles", "unicycle_static", 0.8),
             ("single integrator, one moving bar", "single_integrator", None))


def run(name: str, alpha: float | None, band: float | None = None):
    """The record of one scenario of ``data/scenarios/scale_opt/`` under the authors' settings."""
    scenario = load_scenario(f"data/scenarios/scale_opt/{name}.toml")
    params = load_params("scale_opt_authors", scenario.dynamics)
    changes = {k: v for k, v in (("alpha", alpha), ("scale_opt_band", band)) if v is not None}
    return simulate(scenario, dataclasses.replace(params, **changes))


def main() -> None:
    print("| scenario | band | steps to arrival | min signed distance (m) | median step (ms) |")
    print("|---|---|---|---|---|")
    for label, name, alpha in SCENARIOS:
        for band in (None, 0.0):
            record = run(name, alpha, band)
            steps = str(record.outcome_step) if record.arrived else f"{record.outcome} at step {record.outcome_step}"
            print(f"| {label} | {record.params.scale_opt_band:g} | {steps} | "
                  f"{float(np.asarray(record.clearance).min()):.3f} | {summary_row(record)['step_ms_median']:.2f} |")


if __name__ == "__main__":
    main()
