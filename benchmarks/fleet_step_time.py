"""Controller time per agent-step of a fleet, against the issue's target: a median of at most 1 ms at N = 32.

Runs the antipodal swap (:func:`cbf_lab.fleet.generators.swap`, radius max(7, 0.45 N) m, 60 s)
serially in this process for each N and mode given, and reports the controller CPU time per
agent-step that :func:`cbf_lab.fleet.simulate_fleet` records (``FleetRecord.agent_time``: the
thread's CPU clock, ``time.thread_time``, so that other processes on a loaded machine do not
count): each robot's own rows and QP plus an equal share of the step's fleet-wide work (the
neighbour query, the pairwise rows, the rules). Pooled over every agent-step of every run:
median, p95, p99 and max, and the wall time of each run beside its CPU time. One warm-up run
first (imports and first calls are not a step's work).

    .venv/bin/python benchmarks/fleet_step_time.py [--ns 8,32] [--modes exact-reciprocal,disc] [--seeds 0-2]
        [--out benchmarks/results/fleet_step_time.md]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from cbf_lab.files import atomic_write_text
from cbf_lab.fleet import simulate_fleet
from cbf_lab.fleet.generators import swap
from cbf_lab.study.fleet import parse_seeds

TARGET_MS = 1.0


def measure(ns: list[int], modes: list[str], seeds: tuple[int, ...]) -> list[dict]:
    simulate_fleet(swap(4, 0))  # warm-up
    rows = []
    for n in ns:
        for mode in modes:
            times, walls, cpus, steps = [], [], [], 0
            for seed in seeds:
                fleet = swap(n, seed)
                w, c = time.perf_counter(), time.process_time()
                rec = simulate_fleet(fleet, mode=mode)
                walls.append(time.perf_counter() - w)
                cpus.append(time.process_time() - c)
                times.append(rec.agent_time.ravel())
                steps += len(rec.t) - 1
            t = np.concatenate(times) * 1e3
            rows.append({"n": n, "mode": mode, "runs": len(seeds), "agent_steps": int(t.size), "steps": steps,
                         "median": float(np.median(t)), "p95": float(np.percentile(t, 95)),
                         "p99": float(np.percentile(t, 99)), "max": float(t.max()),
                         "wall_s": float(np.sum(walls)), "cpu_s": float(np.sum(cpus))})
            print(rows[-1], flush=True)
    return rows


def markdown(rows: list[dict], seeds: tuple[int, ...]) -> str:
    lines = ["# Fleet controller time per agent-step", "",
             f"`benchmarks/fleet_step_time.py`, {platform.machine()}, Python {platform.python_version()}; antipodal "
             f"swap, seeds {seeds[0]}-{seeds[-1]}, single integrators, 60 s horizon; thread CPU time per agent-step "
             f"(own rows and QP + an equal share of the fleet-wide work). Target: median <= {TARGET_MS:g} ms at N = 32.",
             "", "| N | mode | runs | agent-steps | median (ms) | p95 (ms) | p99 (ms) | max (ms) | run CPU (s) | run wall (s) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['n']} | {r['mode']} | {r['runs']} | {r['agent_steps']} | {r['median']:.3f} | {r['p95']:.3f} | "
                     f"{r['p99']:.3f} | {r['max']:.2f} | {r['cpu_s'] / r['runs']:.1f} | {r['wall_s'] / r['runs']:.1f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ns", default="32")
    ap.add_argument("--modes", default="exact-reciprocal")
    ap.add_argument("--seeds", default="0-2")
    ap.add_argument("--out", default=None, help="write the table here (markdown)")
    a = ap.parse_args()
    seeds = parse_seeds(a.seeds, "fleet_step_time.py")
    rows = measure([int(v) for v in a.ns.split(",")], a.modes.split(","), seeds)
    text = markdown(rows, seeds)
    print(text)
    if a.out:
        atomic_write_text(a.out, text)


if __name__ == "__main__":
    main()
