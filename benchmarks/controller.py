"""Controller speed and accuracy for every installed qpsolvers backend.

Runs S1 and S2 under the paper's parameter set once per backend and prints, per scenario,
the median controller time per step (CBF row assembly + CLF rows + QP solve, as recorded by
the simulation) and the largest constraint violation any step's solution left. Then the
step time of the exact whole-body CBF beside the sampled one, and the wall time of a whole
scenario rerun as a notebook slider triggers it (``cbf_lab.panels.rerun.rerun``, no drawing).

    .venv/bin/python benchmarks/controller.py [--repeat N]

Timings are wall-clock on whatever machine runs this; run it on an idle machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from cbf_lab import load_params, load_scenario, simulate
from cbf_lab.controller import DEFAULT_SOLVER, available_solvers

SCENARIOS = ("single_integrator", "unicycle")


def bench(configs: list[tuple[str, str]], repeat: int) -> dict[tuple[str, str, str], tuple[float, float, str]]:
    """Median step time (ms), max violation and outcome for each (solver, cbf method) and scenario.

    The runs are interleaved (every configuration once per round, ``repeat`` rounds), so a
    slow spell of this shared machine does not land on one backend only.
    """
    times: dict = {}
    viol: dict = {}
    outcome: dict = {}
    for _ in range(repeat):
        for solver, cbf in configs:
            for key in SCENARIOS:
                params = dataclasses.replace(load_params("paper", key), cbf=cbf)
                rec = simulate(load_scenario(key), params, solver=solver, feasibility_tol=math.inf)
                cfg = (solver, cbf, key)
                times.setdefault(cfg, []).append(rec.step_time)
                viol[cfg] = max(viol.get(cfg, 0.0), float(np.max(rec.max_violation, initial=0.0)))
                outcome[cfg] = rec.outcome
    out = {}
    for cfg, chunks in times.items():
        all_times = np.concatenate(chunks)
        median = float(np.median(all_times)) * 1e3 if all_times.size else float("nan")
        out[cfg] = (median, viol[cfg], outcome[cfg])
    return out


def bench_rerun(repeat: int) -> dict[str, float]:
    """Median wall time of a whole-scenario rerun: the widgets' slider callback minus drawing, s."""
    from cbf_lab.panels.rerun import rerun

    out = {}
    for key in SCENARIOS:
        scenario = load_scenario(key)
        params = load_params("paper", key)
        walls = []
        for i in range(repeat):
            t0 = time.perf_counter()
            rerun(scenario, params, alpha=1.0 + 0.01 * i)  # a slider move: a new alpha each time
            walls.append(time.perf_counter() - t0)
        out[key] = float(np.median(walls))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="rounds of simulations per backend and scenario (default 5)")
    args = parser.parse_args()
    print(f"default backend: {DEFAULT_SOLVER}")
    solvers = available_solvers()
    r = bench([(solver, "sampled") for solver in solvers] + [(DEFAULT_SOLVER, "exact")], args.repeat)
    print("| backend | S1 median step (ms) | S1 max violation | S2 median step (ms) | S2 max violation | outcomes |")
    print("|---|---|---|---|---|---|")
    for solver in solvers:
        s1, s2 = r[(solver, "sampled", "single_integrator")], r[(solver, "sampled", "unicycle")]
        print(f"| {solver} | {s1[0]:.3f} | {s1[1]:.1e} | {s2[0]:.3f} | {s2[1]:.1e} | {s1[2]}, {s2[2]} |")
    e1, e2 = r[(DEFAULT_SOLVER, "exact", "single_integrator")], r[(DEFAULT_SOLVER, "exact", "unicycle")]
    print(f"| {DEFAULT_SOLVER}, exact CBF | {e1[0]:.3f} | {e1[1]:.1e} | {e2[0]:.3f} | {e2[1]:.1e} | {e1[2]}, {e2[2]} |")
    rerun = bench_rerun(max(args.repeat, 5))
    print()
    print("whole-scenario rerun (panels.rerun, default backend, median wall): "
          + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in rerun.items()))


if __name__ == "__main__":
    main()
