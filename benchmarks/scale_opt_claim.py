"""The paper's claim that scale optimisation is "unsuitable for non-convex shapes", measured on the L.

Five controllers on S1 (single integrator) and S2 (unicycle), the paper's parameter set:
the scale-optimisation baseline (:mod:`cbf_lab.barriers.scale_opt`) on the L's edge half-planes
as if it were convex ("naive"), on its convex hull and on its two convex parts, and the
RC-ESDF with sampled points (M = 24) and exact rows. beta_min is the authors' (1.2 single
integrator, 1.5 unicycle). Columns: the exact minimum signed distance of the L to the
obstacles over the run (``Record.clearance``, negative = penetration), the verdict, the path
length of the reference point, the median controller step (rows + QP; the machine is shared,
so only the order of magnitude means anything), and the LPs per step the baseline replaces by
its closed form (one per robot polygon and obstacle; 0 for the RC-ESDF methods). The baseline
runs with the default near-active band (``Params.scale_opt_band``).

The second table sweeps that band for the hull on S2 (0: the active pieces only): the
minimum over the run of beta (the smaller of the two obstacles'), the heading-input flips
between the bounds (|omega| = 1 rad/s on consecutive steps with opposite signs: the
chattering), the minimum signed distance and the verdict.

    PYTHONPATH=. .venv/bin/python benchmarks/scale_opt_claim.py > table.md
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cbf_lab import load_params, load_scenario, simulate
from cbf_lab.barriers.scale_opt import scale_factor
from cbf_lab.geometry.frames import cos_sin, rotate
from cbf_lab.simulation import make_cbf
from cbf_lab.tables import summary_row

METHODS = (("scale_opt naive", "scale_opt", "naive"), ("scale_opt hull", "scale_opt", "hull"),
           ("scale_opt parts", "scale_opt", "parts"), ("RC-ESDF sampled M24", "sampled", None),
           ("RC-ESDF exact", "exact", None))
BANDS = (0.0, 0.005, 0.01, 0.02, 0.03, 0.04, 0.05, 0.1, 0.2)


def min_beta(record, builder) -> float:
    """The smallest beta over the run of the builder's robot polygons against every obstacle."""
    out = np.inf
    for pose, positions in zip(np.asarray(record.pose), np.asarray(record.obstacle_position)):
        c, s = cos_sin(pose[2])
        for verts, centre in builder.pieces:
            v = rotate(verts, c, s) + pose[:2]
            o = rotate(centre[None, :], c, s)[0] + pose[:2]
            for poly, p in zip(builder._polygons, positions):
                out = min(out, scale_factor(v, o, poly + p, check=False).beta)
    return float(out)


def band_sweep() -> None:
    print("| band | min beta | omega flips | min signed distance (m) | outcome |")
    print("|---|---|---|---|---|")
    scenario = load_scenario("unicycle")
    base = load_params("paper", scenario.dynamics)
    for band in BANDS:
        params = dataclasses.replace(base, cbf="scale_opt", scale_opt_shape="hull", scale_opt_band=band)
        record = simulate(scenario, params)
        builder = make_cbf(scenario, params, scenario.dynamics_model(params), scenario.robot_shape(params.body_model))
        w = np.asarray(record.control)[:, 1]
        at_bound = np.abs(w) >= 0.99 * params.u_max[1]
        flips = int(np.sum(at_bound[1:] & at_bound[:-1] & (np.sign(w[1:]) != np.sign(w[:-1]))))
        outcome = record.outcome
        if outcome != record.loop_outcome:
            outcome = f"{outcome} (loop: {record.loop_outcome})"
        print(f"| {band:g} | {min_beta(record, builder):.3f} | {flips} | "
              f"{float(np.asarray(record.clearance).min()):.3f} | {outcome} |")


def main() -> None:
    print("| scenario | method | min signed distance (m) | outcome | path length (m) | median step (ms) | LPs / step |")
    print("|---|---|---|---|---|---|---|")
    for scenario_name in ("single_integrator", "unicycle"):
        scenario = load_scenario(scenario_name)
        base = load_params("paper", scenario.dynamics)
        for label, cbf, shape in METHODS:
            params = dataclasses.replace(base, cbf=cbf, **({"scale_opt_shape": shape} if shape else {}))
            record = simulate(scenario, params, cbf=cbf)
            row = summary_row(record)
            xy = np.asarray(record.pose)[:, :2]
            path = float(np.hypot(*np.diff(xy, axis=0).T).sum())
            builder = make_cbf(scenario, params, scenario.dynamics_model(params),
                               scenario.robot_shape(params.body_model))
            lps = getattr(builder, "pairs", 0)
            outcome = record.outcome
            if outcome != getattr(record, "loop_outcome", outcome):
                outcome = f"{outcome} (loop: {record.loop_outcome})"
            print(f"| {scenario.title.split(':')[0]} | {label} | {row['min_clearance']:.3f} | {outcome} | "
                  f"{path:.2f} | {row['step_ms_median']:.2f} | {lps} |")
    print()
    print(f"S2, scale_opt hull, near-active band swept (default {base.scale_opt_band:g}):")
    print()
    band_sweep()


if __name__ == "__main__":
    main()
