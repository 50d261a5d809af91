"""Step time of the bake-off's pairs measured on the thread's CPU clock, so that a loaded machine does not count.

The bake-off (``python -m cbf_lab study bakeoff``) records each step's wall-clock time
(``time.perf_counter`` in :func:`cbf_lab.simulation.run_loop`). On a shared 2-core machine the
operating system preempts a step now and then, and its wall time then includes other
processes' work: a 5 ms planner step shows as 150 ms. This script runs the same runs serially,
with the loop's clock replaced by :func:`time.thread_time` (the CPU time of the running thread:
what the step itself costs), and prints per pair and robot model the median of the runs'
median steps, the median of their 99th percentiles and the largest step, in milliseconds, beside
the wall-clock figures of the same runs. The runs' outcomes are the bake-off's (the planner's
budget is a number of node expansions, not of wall time, so neither clock changes a trajectory).

One warm-up run per process first (its imports are not a step's work; the bake-off's workers
pay them in their first run). ``thread_time`` ticks in the kernel's accounting granularity
(1 ms or finer on Linux; on some systems coarser): medians below it read as 0.

    .venv/bin/python benchmarks/step_cpu_time.py [--sets study,paper,deadlock] [--methods exact_guard,M24]
        [--escapes none,planner]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import cbf_lab.simulation as simulation
from cbf_lab.study.bakeoff import _tasks, run_pair


class _CPUClock:
    """Stands in for the ``time`` module inside :mod:`cbf_lab.simulation`: perf_counter -> thread_time."""

    def __getattr__(self, name):
        return time.thread_time if name == "perf_counter" else getattr(time, name)


def measure(sets, methods, escapes) -> dict:
    tasks = _tasks(sets, methods, escapes, "paper", None, None, 20)
    run_pair(*tasks[0])  # warm-up: imports and first-call costs
    rows: dict = {}
    for clock_name, clock in (("wall", time), ("cpu", _CPUClock())):
        simulation.time = clock
        try:
            for t in tasks:
                r = run_pair(*t)
                rows.setdefault((f"{r.method}+{r.escape}", r.dynamics, clock_name), []).append(r)
        finally:
            simulation.time = time
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default="study,paper,deadlock")
    ap.add_argument("--methods", default="exact_guard,M24")
    ap.add_argument("--escapes", default="none,planner")
    a = ap.parse_args()
    rows = measure(a.sets.split(","), a.methods.split(","), a.escapes.split(","))
    print(f"sets {a.sets}; serial; ms per step: median of the runs' medians / median of their p99 / largest step\n")
    print("| pair | robot | runs | arrived | CPU time (thread) | wall clock |")
    print("|---|---|---|---|---|---|")
    for (pair, dyn, clock), runs in sorted(rows.items()):
        if clock != "cpu":
            continue
        wall = rows[(pair, dyn, "wall")]

        def fmt(rr):
            return (f"{np.median([r.median_step_ms for r in rr]):.3f} / {np.median([r.p99_step_ms for r in rr]):.1f}"
                    f" / {max(r.max_step_ms for r in rr):.1f}")

        arrived = sum(r.outcome == "arrived" for r in runs)
        same = [r.outcome for r in runs] == [r.outcome for r in wall]
        print(f"| {pair} | {dyn} | {len(runs)} | {arrived}{'' if same else ' (wall run differs!)'} | {fmt(runs)} | {fmt(wall)} |")


if __name__ == "__main__":
    main()
