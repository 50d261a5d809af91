"""Write tests/data/speed_reference.npz: trajectories of the controller before the speed work.

Run once, from a checkout of the commit named in the file (the main branch before the speed
work), with that checkout's own package::

    .venv/bin/python tests/data/make_speed_reference.py

tests/test_speed_identity.py replays the same runs with the current code and compares them
with these to 1e-12. Each run is stored under ``<case>/<array>``; ``commit`` names the
commit that produced them.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
from pathlib import Path

import numpy as np

from cbf_lab import load_params, load_scenario, simulate

#: (case name, scenario, parameter set, cbf method)
CASES = (
    ("S1_paper", "single_integrator", "paper", "sampled"),
    ("S2_paper", "unicycle", "paper", "sampled"),
    ("S1_authors", "single_integrator", "authors", "sampled"),
    ("S2_authors", "unicycle", "authors", "sampled"),
    ("S1_exact", "single_integrator", "paper", "exact"),
    ("S2_exact", "unicycle", "paper", "exact"),
    ("crossing", "crossing", "paper", "sampled"),
    ("large_obstacle", "large_obstacle", "paper", "sampled"),
)

#: The record arrays compared (all but the wall-clock step times).
ARRAYS = ("state", "control", "slack", "V_d", "V_theta", "min_h", "clearance", "n_rows", "max_violation")


def run(scenario: str, params_name: str, cbf: str):
    """The record of one case (default backend)."""
    sc = load_scenario(scenario)
    params = dataclasses.replace(load_params(params_name, sc.dynamics), cbf=cbf)
    return simulate(sc, params)


def main() -> None:
    here = Path(__file__).resolve().parent
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=here,
                            check=True).stdout.strip()
    arrays: dict[str, np.ndarray] = {}
    meta = {"commit": commit, "cases": {}}
    for name, scenario, params_name, cbf in CASES:
        rec = run(scenario, params_name, cbf)
        for key in ARRAYS:
            arrays[f"{name}/{key}"] = getattr(rec, key)
        meta["cases"][name] = {"scenario": scenario, "params": params_name, "cbf": cbf, "outcome": rec.outcome,
                               "outcome_step": rec.outcome_step}
        print(name, rec.outcome, rec.outcome_step, float(rec.clearance.min()))
    np.savez_compressed(here / "speed_reference.npz", meta=np.array(json.dumps(meta)), **arrays)


if __name__ == "__main__":
    main()
