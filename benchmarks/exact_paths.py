"""Which code paths the exact whole-body CBF keeps: each candidate's share of the controller step.

``ExactCBF.rows`` has two paths with the same rows (to 1e-12 m): the one-pass box path
(robot of axis-aligned rectangles, obstacles circles or rectangles: S1, S2) and the general
path, whose rows (b) of all polygonal obstacles are one ``PolygonBatch`` pass. Two more
variants were measured and dropped; they are rebuilt here from the package's public pieces:

* ``parts batched``: rows (a) of all rectangle parts in one ``rectangles_sdf`` pass instead
  of one ``point_rows`` call per part;
* ``(b) per obstacle``: rows (b) by one ``robot_vertex_rows`` call per polygonal obstacle
  instead of the batch.

For each scenario (S1, S2, two study seeds, a U-shaped obstacle; the paper's union robot and
the polygon robot) the states of an exact run are replayed: each path builds the rows of
every step, and the QP of eq. (24) is solved on them. A path's saving is
``(t_general - t_path) / (t_general_rows + t_qp)``: the share of the general path's whole
step it saves (a negative number costs). Rounds are interleaved and the minimum over rounds
is kept, so a slow spell of the shared machine does not land on one path only. Each variant's
rows are checked against the general path's first.

    .venv/bin/python benchmarks/exact_paths.py [--rounds N]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from cbf_lab import load_params, load_scenario, simulate
from cbf_lab.barriers.cbf import concatenate, point_rows, rows_from_body_gradient, smallest_per_obstacle
from cbf_lab.barriers.exact_cbf import ExactCBF, robot_vertex_rows
from cbf_lab.geometry.frames import cos_sin, unrotate
from cbf_lab.geometry.shapes import Circle, Rectangle, rectangles_sdf
from cbf_lab.scenario import scenario_from_mapping
from cbf_lab.simulation import make_cbf, make_controller
from cbf_lab.study.generator import random_scenario

L_WORLD = [[0.0, 0.0], [1.5, 0.0], [1.5, 0.8], [0.8, 0.8], [0.8, 1.5], [0.0, 1.5]]
U_SCENARIO = {
    "name": "u_obstacle", "dynamics": "unicycle",
    "robot": {"vertices": L_WORLD, "parts": [[0.0, 0.0, 1.5, 0.8], [0.0, 0.0, 0.8, 1.5]]},
    "goal": {"position": [12.0, 10.0]},
    "obstacles": [
        {"name": "U", "shape": "polygon",
         "vertices": [[4, 4], [6, 4], [6, 6], [5.5, 6], [5.5, 4.6], [4.5, 4.6], [4.5, 6], [4, 6]]},
        {"name": "disc", "shape": "circle", "center": [8.0, 3.0], "radius": 0.8},
        {"name": "bar", "shape": "rectangle", "center": [3.0, 8.0], "size": [2.0, 1.0], "velocity": [0.2, -0.3]},
    ],
}


def parts_batched(cbf: ExactCBF):
    """Rows of the general path, with rows (a) of all rectangle parts in one rectangles_sdf pass."""
    centers = np.array([part.center for part in cbf.parts])
    halves = np.array([(part.half_length, part.half_width) for part in cbf.parts])

    def rows(x, positions, velocities):
        p, theta = cbf.model.pose(x)
        c, s = cos_sin(theta)
        d = cbf.local + positions[cbf.owner] - p
        H, G = rectangles_sdf(unrotate(d, c, s), centers, halves)
        P = H.shape[0]
        a = rows_from_body_gradient(cbf.model, x, np.tile(d, (P, 1)), H.reshape(-1), G.reshape(-1, 2), c, s,
                                    np.tile(velocities[cbf.owner], (P, 1)), np.tile(cbf.owner, P),
                                    np.tile(cbf.offset, P), cbf.include_dh_dt)
        return concatenate([a, cbf._vertex_batch_rows(x, positions, velocities)])

    return rows


def rows_b_per_obstacle(cbf: ExactCBF):
    """Rows of the general path, with rows (b) by one robot_vertex_rows call per polygonal obstacle."""
    vertices = np.vstack([part.vertices for part in cbf.parts])
    polygonal = [i for i, o in enumerate(cbf.obstacles) if not isinstance(o, Circle)]
    extra = cbf.margin + cbf.discrete_guard

    def rows(x, positions, velocities):
        q_w, v_w = cbf.local + positions[cbf.owner], velocities[cbf.owner]
        a = [point_rows(cbf.model, part, x, q_w, v_w, cbf.owner, cbf.offset, cbf.include_dh_dt) for part in cbf.parts]
        b = [robot_vertex_rows(cbf.model, x, vertices, cbf.obstacles[i], positions[i], velocities[i], i, extra,
                               cbf.include_dh_dt) for i in polygonal]
        return concatenate(a + b)

    return rows


def setups():
    """(label, {path: rows function}, replayed (x, positions, velocities), QP call, its arguments)."""
    cases = [("S1", load_scenario("single_integrator")), ("S2", load_scenario("unicycle")),
             ("seed 26", random_scenario(26, "single_integrator")), ("seed 5", random_scenario(5, "unicycle")),
             ("U obstacle", scenario_from_mapping(U_SCENARIO))]
    for body in ("union", "polygon"):
        for name, scenario in cases:
            params = dataclasses.replace(load_params("paper", scenario.dynamics), cbf="exact", body_model=body)
            record = simulate(scenario, params)
            model = scenario.dynamics_model(params)
            robot = scenario.robot_shape(body)
            fast = make_cbf(scenario, params, model, robot)
            general = dataclasses.replace(fast, fast_path=False)
            paths = {"general": general.rows}
            if fast._fast:
                paths["one-pass"] = fast.rows
            if all(isinstance(part, Rectangle) for part in general.parts):
                paths["parts batched"] = parts_batched(general)
            paths["(b) per obstacle"] = rows_b_per_obstacle(general)
            states = [(record.state[k], record.obstacle_position[k], record.obstacle_velocity[k])
                      for k in range(record.steps)]
            controller = make_controller(model, params)
            qp_args = [(s[0], smallest_per_obstacle(general.rows(*s), params.rows_per_obstacle)) for s in states]
            check(paths, states[len(states) // 2])
            yield (f"{body:7s} {name:10s}", paths, states,
                   lambda x, r, c=controller, g=scenario.goal: c.solve(x, g, r), qp_args)


def check(paths, state) -> None:
    """Every path gives the general path's rows (in any order), to 1e-12."""
    ref = paths["general"](*state)
    order = np.lexsort((ref.h, ref.obstacle))
    for name, rows in paths.items():
        got = rows(*state)
        k = np.lexsort((got.h, got.obstacle))
        assert len(got) == len(ref), name
        for field in ("h", "Lgh", "dh_dt"):
            np.testing.assert_allclose(getattr(got, field)[k], getattr(ref, field)[order], atol=1e-12, err_msg=name)


def per_step(f, args) -> float:
    t0 = time.perf_counter()
    for a in args:
        f(*a)
    return (time.perf_counter() - t0) / len(args)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7, help="interleaved rounds (default 7)")
    args = parser.parse_args()
    cases = list(setups())
    best: dict = {}
    for _ in range(args.rounds):
        for label, paths, states, qp, qp_args in cases:
            best[label, "QP"] = min(best.get((label, "QP"), np.inf), per_step(qp, qp_args))
            for name, rows in paths.items():
                best[label, name] = min(best.get((label, name), np.inf), per_step(rows, states))
    names = ["general", "one-pass", "parts batched", "(b) per obstacle"]
    print("| robot / scenario | QP (ms) | " + " | ".join(f"{n} rows (ms), saving" for n in names) + " |")
    print("|---|---|" + "---|" * len(names))
    for label, paths, *_ in cases:
        qp, general = best[label, "QP"], best[label, "general"]
        cells = []
        for n in names:
            if n in paths:
                t = best[label, n]
                cells.append(f"{1e3 * t:.3f}, {100 * (general - t) / (general + qp):+.0f} %")
            else:
                cells.append("-")
        print(f"| {label} | {1e3 * qp:.3f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
