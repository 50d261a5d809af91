"""Checkers of notebook 05 (S1, the single integrator): the QP of eq. (24) in standard form, the
closed loop in about 30 lines (checked equal to :func:`cbf_lab.simulate`), and a question (the
authors' set's CBF rows per step, which no cell prints).

Besides the checkers, two display helpers show the student's code next to the library's
(:func:`show_qp`, :func:`show_closed_loop`); like the checkers they never raise.
"""

from __future__ import annotations

import functools
from typing import Any, Callable

import numpy as np

from cbf_lab.controller import CLFCBFQP
from cbf_lab.course.checks.common import QP, QP_NAMES, compare_qp, infinite_bounds, library_qp, qp_hints
from cbf_lab.course.exercises import Wrong, as_array, exercise, number, unpack
from cbf_lab.params import Params, load_params
from cbf_lab.scenario import Scenario, load_scenario
from cbf_lab.simulation import collision_points, simulate

LOOP = QP + (
    "cbf_lab.simulation:simulate",
    "cbf_lab.simulation:run_loop",
    "cbf_lab.simulation:make_controller",
    "cbf_lab:simulate",
    "cbf_lab.course.teaching:point_robot_run",
    "cbf_lab.panels.rerun:rerun",
    "cbf_lab.panels.rerun:sweep",
)


def _controller(scenario: Scenario, params: Params) -> CLFCBFQP:
    model = scenario.dynamics_model(params)
    return CLFCBFQP(model, params.R, params.slack_weight, params.gamma_d, params.gamma_theta, params.alpha,
                    solver=params.solver, heading_clf=False)


def _step_inputs(scenario: Scenario, params: Params, x: np.ndarray, k: int):
    """The CBF rows of every collision point at state x with the obstacles at step k."""
    traj = [obs.trajectory(k, params.dt) for obs in scenario.obstacles]
    positions = np.array([p[k] for p, _ in traj])
    velocities = np.array([v[k] for _, v in traj])
    return collision_points(scenario, params).rows(x, positions, velocities)


@functools.cache
def _runs() -> tuple[tuple[Params, np.ndarray], ...]:
    """S1's two parameter sets (paper, authors), each with the states simulate() records."""
    scenario = load_scenario("single_integrator")
    sets = [load_params(name, "single_integrator") for name in ("paper", "authors")]
    return tuple((params, simulate(scenario, params).state) for params in sets)


@exercise("05.1", "the QP of eq. (24) for the single integrator in qpsolvers' standard form", hide=QP, cases=12,
          passed="(P, q, G, h, lb, ub) is the library's QP at {n} random steps of S1 (both parameter sets)")
def qp_eq24(student: Callable[..., Any], rng: np.random.Generator, i: int) -> None:
    scenario = load_scenario("single_integrator")
    params, states = _runs()[i % 2]
    k = int(rng.integers(0, len(states) - 1))   # a random step of the closed loop: the QP is feasible
    x = states[k]
    rows = _step_inputs(scenario, params, x, k)
    want = library_qp(_controller(scenario, params), x, scenario.goal, rows)
    hints = qp_hints(want, m=2, k=1, gamma=params.gamma_d, alpha=params.alpha if params.alpha != 1 else 2.0)
    compare_qp(student(x.copy(), scenario.goal.copy(), rows, params), want, hints)


@exercise("05.2", "the closed loop of S1 in about 30 lines, equal to simulate()", hide=LOOP)
def closed_loop(student: Callable[..., Any]) -> str:
    scenario = load_scenario("single_integrator")
    worst = 0.0
    for params, want in _runs():
        got = np.asarray(student(scenario, params), dtype=float)
        if got.ndim != 2 or got.shape[1] != 2:
            raise Wrong(f"return the states as an array of shape (K, 2), got shape {got.shape}")
        if len(got) != len(want):
            raise Wrong(f"with the {params.name} set simulate() records {len(want)} states (start included, "
                        f"stop once within arrival_tolerance of the goal), yours {len(got)}")
        got = as_array(got, "states", want.shape)
        diff = float(np.max(np.abs(got - want)))
        if diff > 1e-9:
            first = int(np.argmax(np.any(np.abs(got - want) > 1e-9, axis=1)))
            hint = ""
            if first == 1:
                hint = " (already after the first step: check the QP, or the obstacles' positions at step k)"
            raise Wrong(f"with the {params.name} set your trajectory leaves simulate()'s at state {first}, by up "
                        f"to {diff:.3g} m{hint}")
        worst = max(worst, diff)
    return "your closed loop gives simulate()'s trajectory with both parameter sets " + (
        "bit for bit" if worst == 0.0 else f"(largest difference {worst:.1e} m)")


@exercise("05.3", "how many CBF rows does the QP of S1 have at every step with the authors' set?", kind="question")
def rows_per_step(answer: Any) -> str:
    scenario = load_scenario("single_integrator")
    params = load_params("authors", "single_integrator")
    owner = collision_points(scenario, params).owner
    n_rows, n_obstacles = len(owner), len(scenario.obstacles)
    paper = len(collision_points(scenario, load_params("paper", "single_integrator")).owner)
    return number(answer, n_rows, 1e-9, [
        (paper, f"{paper} is the paper's set; the authors' set differs in M and exact_circles"),
        (n_obstacles * params.M, f"exact_circles: the circle is one exact row (at its centre), not M = {params.M} points"),
        (params.M, f"{params.M} is the rectangle's points alone; the circle adds its row"),
        (n_rows + 1, "the CLF row (24b) is not a CBF row"),
    ])


# --------------------------------------------------------------------------------------
# display helpers
# --------------------------------------------------------------------------------------


def _fmt(a: np.ndarray) -> str:
    return np.array2string(np.asarray(a, dtype=float), precision=3, suppress_small=True, floatmode="fixed",
                           max_line_width=200, separator=" ")


def show_qp(student: Callable[..., Any], scenario: Scenario, params: Params) -> None:
    """Print the student's (P, q, G, h, lb, ub) at the start of S1 beside the library's (3 decimals).

    Shows P, q, lb, ub and the first four rows of (G, h) (the CLF row, then CBF rows), says
    whether all arrays agree to 1e-9, and returns None. A stub gives one "not yet
    implemented" line, an error one line with its reason.
    """
    x = scenario.initial_state()
    rows = _step_inputs(scenario, params, x, 0)
    want = library_qp(_controller(scenario, params), x, scenario.goal, rows)
    try:
        got = unpack(student(x.copy(), scenario.goal.copy(), rows, params), QP_NAMES)
        got = tuple(infinite_bounds(np.asarray(a, dtype=float)) for a in got)
    except NotImplementedError:
        print("[05.1] not yet implemented: write qp_eq24 above to see it beside the library's QP")
        return None
    except Exception as exc:  # a display helper never raises
        print(f"[05.1] your qp_eq24 raised {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
        return None
    print(f"eq. (24) at the start of S1 ({params.name} set): z = (v_x, v_y, delta_d), "
          f"{want[2].shape[0]} rows in G (1 CLF + {want[2].shape[0] - 1} CBF)")
    for name, mine, lib in zip(QP_NAMES, got, want):
        if name in ("G", "h"):
            mine, lib = mine[:4], lib[:4]
        lines_m, lines_l = _fmt(mine).split("\n"), _fmt(lib).split("\n")
        width = max(len(s) for s in lines_m)
        label = f"{name} (first 4 rows)" if name in ("G", "h") else name
        for j, (a, b) in enumerate(zip(lines_m, lines_l)):
            print(f"{label if j == 0 else '':16s} yours {a:{width}s}   library {b}")
    try:
        compare_qp(got, want, {})
        print("all six arrays agree with the library's to 1e-9 (rows in any order)")
    except Wrong as exc:
        print(f"not the library's QP yet: {exc}")
    return None


def show_closed_loop(student: Callable[..., Any], scenario: Scenario, params: Params) -> None:
    """Run the student's closed loop and :func:`simulate` on S1 and print how far apart they are; returns None."""
    want = simulate(scenario, params).state
    try:
        got = np.asarray(student(scenario, params), dtype=float)
    except NotImplementedError:
        print("[05.2] not yet implemented: write closed_loop above to compare it with simulate()")
        return None
    except Exception as exc:  # a display helper never raises
        print(f"[05.2] your closed_loop raised {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
        return None
    if got.shape != want.shape:
        print(f"{params.name} set: yours has {got.shape[0]} states of shape {got.shape[1:]}, simulate() "
              f"{want.shape[0]} of shape {want.shape[1:]}")
        return None
    diff = float(np.max(np.abs(got - want)))
    same = "identical bit for bit" if np.array_equal(got, want) else f"largest difference {diff:.1e} m"
    print(f"{params.name} set: {len(got)} states (arrival at t = {(len(got) - 1) * params.dt:.1f} s), "
          f"your loop vs simulate(): {same}")
    return None
