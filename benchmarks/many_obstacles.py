"""simulate() against the sum of its step times on a random scenario with 64 obstacles (issue 12, item 3).

The study's generator draws 2-4 obstacles per scenario; this script asks it for 64 (by setting
its obstacle-count range for the run) and times, for one seed and each robot, the median wall
time of a whole ``simulate()`` against the median sum of its recorded step times.

    .venv/bin/python benchmarks/many_obstacles.py [--seed 1] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

import cbf_lab.study.generator as generator
from cbf_lab import load_params, simulate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--obstacles", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    generator._N_OBSTACLES = (args.obstacles, args.obstacles)  # the generator's range, for this run only
    for dynamics in ("single_integrator", "unicycle"):
        scenario = generator.random_scenario(args.seed, dynamics)
        params = load_params("paper", dynamics)
        simulate(scenario, params)  # warm-up (first-use imports)
        walls, sums = [], []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            record = simulate(scenario, params)
            walls.append(time.perf_counter() - t0)
            sums.append(float(record.step_time.sum()))
        wall, steps = statistics.median(walls), statistics.median(sums)
        print(f"{dynamics}: seed {args.seed}, {len(scenario.obstacles)} obstacles, {record.steps} steps "
              f"({record.outcome}); simulate {1e3 * wall:.1f} ms / steps {1e3 * steps:.1f} ms = {wall / steps:.2f}x")


if __name__ == "__main__":
    main()
