"""cbf_lab.course.exercises and the checkers: every exercise accepts the instructor's solution (taken
from the notebook itself), refuses a stub, a call to the library and the usual mistakes, and
prints exactly one line."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import nbformat
import numpy as np
import pytest

import cbf_lab.barriers.clf as clf_module
from cbf_lab import load_params, load_scenario, simulate
from cbf_lab.barriers import cbf, clf
from cbf_lab.barriers.clf import V_d  # a from-import: hiding must reach this module's globals too
from cbf_lab.controller import CLFCBFQP
from cbf_lab.course import edition, exercises, teaching
from cbf_lab.course.checks import nb11
from cbf_lab.course.exercises import CourseError, LibraryCallError, evaluate, hidden
from cbf_lab.dynamics import SingleIntegrator, Unicycle
from cbf_lab.geometry import frames, sampling_gap
from cbf_lab.errata import rectangle_sdf_as_printed
from cbf_lab.geometry.clearance import clearance
from cbf_lab.geometry.shapes import Circle, Polygon, Rectangle

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
REGISTRY = exercises.registry()
IMPLEMENT = [ex for ex in REGISTRY.values() if ex.kind == "implement"]
QUESTIONS = [ex for ex in REGISTRY.values() if ex.kind == "question"]


def solutions(number: str) -> dict:
    """Execute the solution cells of notebook ``number`` (instructor edition) in one namespace."""
    path = next(NOTEBOOKS.glob(f"{number}_*.ipynb"))
    nb = nbformat.read(path, as_version=4)
    ns: dict = {"np": np, "frames": frames, "__name__": f"solutions_{number}"}
    for cell in nb.cells:
        if cell.cell_type == "code" and (edition.BEGIN_SOLUTION in cell.source or edition.BEGIN_ANSWER in cell.source):
            source = "\n".join(line for line in cell.source.split("\n") if "exercises.check" not in line)
            exec(compile(source, f"{path.name}", "exec"), ns)
    return ns


SOLUTION_NAMES = {
    "01.1": "cbf_row", "01.2": "point_robot_qp", "01.4": "clf_only_qp", "02.1": "circle_sdf", "02.2": "rectangle_sdf", "02.5": "corner_depth",
    "03.1": "pose_derivatives", "03.2": "tv_cbf_rows", "03.4": "margin", "04.1": "V_d_unicycle", "04.2": "V_theta_parts", "04.4": "turn_rate",
    "05.1": "qp_eq24", "05.2": "closed_loop", "06.1": "unicycle_f_g", "06.2": "heading_errors",
    "06.4": "keep_rows", "09.2": "polygon_distance", "11.1": "shared_row",
}
ANSWER_NAMES = {"01.3": "my_answer", "02.3": "my_answer", "02.4": "my_choice", "03.3": "my_answer",
                "04.3": "my_answer", "05.3": "my_answer", "06.3": "my_choice",
                "09.1": "my_answer", "11.2": "my_answer", "11.3": "my_choice"}


@pytest.fixture(scope="module")
def sol() -> dict:
    out = {}
    for number in sorted({ex.notebook for ex in REGISTRY.values()}):
        ns = solutions(number)
        for ex in exercises.exercises_of(number):
            name = SOLUTION_NAMES.get(ex.id) or ANSWER_NAMES[ex.id]
            out[ex.id] = ns[name]
    return out


# ------------------------------------------------------------------ registry


def test_at_least_twelve_implement_exercises_two_per_notebook() -> None:
    assert len(IMPLEMENT) >= 12
    for number in ("01", "02", "03", "04", "05", "06"):
        assert sum(ex.notebook == number for ex in IMPLEMENT) >= 2, number
    assert set(SOLUTION_NAMES) == {ex.id for ex in IMPLEMENT}
    assert set(ANSWER_NAMES) == {ex.id for ex in QUESTIONS}


def test_every_exercise_has_a_check_cell_in_its_notebook() -> None:
    for ex in REGISTRY.values():
        path = next(NOTEBOOKS.glob(f"{ex.notebook}_*.ipynb"))
        sources = "\n".join(cell.source for cell in nbformat.read(path, as_version=4).cells)
        assert f'exercises.check("{ex.id}"' in sources, (ex.id, path.name)


def test_bad_registrations_are_refused() -> None:
    with pytest.raises(CourseError, match="twice"):
        exercises.exercise("01.1", "again")(lambda a: "ok")
    with pytest.raises(CourseError, match="NN.k"):
        exercises.exercise("1.1", "bad id")
    with pytest.raises(CourseError, match="kind"):
        exercises.exercise("99.1", "bad kind", kind="essay")
    with pytest.raises(CourseError, match="unknown exercise"):
        evaluate("99.9", None)


# ------------------------------------------------------------------ hiding


@pytest.mark.parametrize("ex", list(REGISTRY.values()), ids=lambda e: e.id)
def test_every_hide_spec_names_a_library_object_and_is_restored(ex) -> None:
    before = [exercises._resolve(spec)[2] for spec in ex.hide]
    with hidden(ex.hide):
        for spec in ex.hide:
            owner, attr, _, _ = exercises._resolve(spec)
            with pytest.raises(LibraryCallError, match="does not count"):
                getattr(owner, attr)(None)
    assert [exercises._resolve(spec)[2] for spec in ex.hide] == before


def test_hidden_reaches_from_imports_and_restores_after_an_error() -> None:
    original = clf_module.V_d
    ns = {"V_d": original, "other": 1}
    with pytest.raises(RuntimeError):
        with hidden(["cbf_lab.barriers.clf:V_d"], [ns]):
            with pytest.raises(LibraryCallError):
                ns["V_d"](None, None, None)
            with pytest.raises(LibraryCallError):  # the controller module imported it by name
                import cbf_lab.controller as controller_module

                controller_module.V_d(None, None, None)
            raise RuntimeError("boom")
    assert clf_module.V_d is original and ns["V_d"] is original and ns["other"] == 1
    import cbf_lab.controller as controller_module

    assert controller_module.V_d is original


#: A fresh interpreter: the exact CBF (loaded on first use) is first imported inside the block.
LATE_IMPORT_PROBE = """
import sys
import cbf_lab.barriers.cbf as cbf
from cbf_lab.course.exercises import LibraryCallError, hidden
assert "cbf_lab.barriers.exact_cbf" not in sys.modules, "the probe needs the exact CBF not yet loaded"
original = cbf.rows_from_partials
with hidden(["cbf_lab.barriers.cbf:rows_from_partials"]):
    import cbf_lab.barriers.exact_cbf as exact
    try:
        exact.rows_from_partials()
        raise SystemExit("the hidden function was callable inside the block")
    except LibraryCallError:
        pass
assert exact.rows_from_partials is original, exact.rows_from_partials
"""


def test_hidden_restores_what_a_module_first_imported_inside_the_block_took() -> None:
    proc = subprocess.run([sys.executable, "-c", LATE_IMPORT_PROBE], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_hiding_an_inherited_method_removes_the_override_afterwards() -> None:
    assert "f" not in vars(Unicycle)
    with hidden(["cbf_lab.dynamics:Unicycle.f"]):
        with pytest.raises(LibraryCallError):
            Unicycle(u_max=(1.0, 1.0)).f(np.zeros(3))
    assert "f" not in vars(Unicycle)
    assert np.array_equal(Unicycle(u_max=(1.0, 1.0)).f(np.zeros(3)), np.zeros(3))


def test_a_stale_hide_spec_is_the_checkers_fault_not_the_students() -> None:
    with pytest.raises(CourseError, match="names nothing"):
        with hidden(["cbf_lab.barriers.clf:no_such_function"]):
            pass


# ------------------------------------------------------------------ solutions, stubs, cheats


@pytest.mark.parametrize("ex", IMPLEMENT, ids=lambda e: e.id)
def test_the_instructors_solution_passes(ex, sol) -> None:
    result = evaluate(ex.id, sol[ex.id])
    assert result.status == "pass", result.line()


@pytest.mark.parametrize("ex", QUESTIONS, ids=lambda e: e.id)
def test_the_instructors_answer_passes_and_none_is_not_answered(ex, sol) -> None:
    # a multiple choice's key is a hidden test (grading/tests.py): its self-check says "answered"
    assert evaluate(ex.id, sol[ex.id]).status == ("answered" if ex.id in ("02.4", "06.3", "11.3") else "pass")
    assert evaluate(ex.id, None).status == "not_answered"
    assert evaluate(ex.id, "zz").status == "fail"


@pytest.mark.parametrize("ex", IMPLEMENT, ids=lambda e: e.id)
def test_a_stub_is_not_yet_implemented(ex) -> None:
    def stub(*args, **kwargs):
        raise NotImplementedError("write your code here")

    result = evaluate(ex.id, stub)
    assert result.status == "not_implemented" and not result.passed
    assert result.line().startswith(f"[{ex.id}] not yet implemented: ")


def _u(x) -> Unicycle:
    return Unicycle(u_max=(2.0, 1.0))


CHEATS = {
    "01.1": lambda x, c, r, alpha: (-teaching.point_robot_rows(x, c, r).Lgh[0], alpha * teaching.point_robot_rows(x, c, r).h[0]),
    "01.2": lambda x, goal, c, r, alpha, gamma, R, w, u_max: CLFCBFQP(SingleIntegrator(u_max=(u_max, u_max)), R, w,
                                                                       gamma, 1.0, alpha).P,
    "01.4": lambda x, goal, gamma, R, w: CLFCBFQP(SingleIntegrator(u_max=(1e3, 1e3)), tuple(R), w, gamma, 1.0, 1.0).solve(
        x, goal, teaching.point_robot_rows(x, x + 50.0 * (x - goal), 1.0)).u,
    "02.1": lambda q, r: Circle(r).sdf(q),
    "02.2": lambda q, l, w: Rectangle(l, w).sdf(q),
    "02.5": lambda s, phi: np.array([0.5 * si - sampling_gap.corner_points_h(0.5 * si, f, si)[1] for si, f in zip(s, phi)]),
    "03.1": lambda grad_b, q_w, p, theta: frames.chain_rule(grad_b, q_w, p, theta),
    "03.2": lambda x, q_w, v_o, h, grad_b, alpha: cbf.rows_from_body_gradient(
        _u(x), x, q_w - x[:2], h, grad_b, np.cos(x[2]), np.sin(x[2]), v_o, np.zeros(len(h), dtype=int)),
    "03.4": lambda normals, u_max, v_o: cbf.cbf_margin(normals, u_max, v_o),
    "04.1": lambda x, goal: V_d(_u(x), x, goal),  # the from-import above
    "04.2": lambda x, goal: clf.V_theta(_u(x), x, goal),
    "04.4": lambda X, goal, g: np.array([-g * clf.V_theta(_u(x), x, goal)[0] / clf.V_theta(_u(x), x, goal)[2][1] for x in X]),
    "05.1": lambda x, goal, rows, params: CLFCBFQP(SingleIntegrator(u_max=params.u_max), params.R,
                                                   params.slack_weight, 1.0, 1.0, 1.0).P,
    "05.2": lambda scenario, params: simulate(scenario, params).state,
    "06.1": lambda x: (_u(x).f(x), _u(x).g(x)),
    "06.2": lambda X, goal: np.array([clf.heading_error(x, goal) for x in X]),
    "06.4": lambda h, obstacle, k: np.isin(h, cbf.smallest_per_obstacle(
        cbf.CBFRows(h, 0 * h, np.zeros((len(h), 2)), 0 * h, obstacle), k).h),
    "09.2": lambda A, B: clearance(Polygon(A), Polygon(B)),
    "11.1": lambda h, dh_dxi, dh_dxj, x_i, xdot_j, alpha, sharing: nb11.library_row(h, dh_dxi, dh_dxj, x_i, xdot_j,
                                                                                    alpha, sharing),
}


@pytest.mark.parametrize("ex", IMPLEMENT, ids=lambda e: e.id)
def test_calling_the_library_does_not_count(ex) -> None:
    result = evaluate(ex.id, CHEATS[ex.id])
    assert result.status == "fail" and "does not count" in result.message, result.line()


# ------------------------------------------------------------------ the usual mistakes get their hint


def _wrap(fn, post):
    return lambda *args: post(fn(*args), *args)


def _flip_first(out, *args):
    return (-np.asarray(out[0]),) + tuple(out[1:])


def _halve_slack_weight(out, *args):
    P = np.array(out[0], dtype=float)
    P[2, 2] /= 2
    return (P,) + tuple(out[1:])


def _flip_cbf_rows(out, *args):
    G = np.array(out[2], dtype=float)
    G[1:, :2] *= -1
    return tuple(out[:2]) + (G,) + tuple(out[3:])


def _printed(q, l, w):
    """Eq. (22) exactly as printed, by hand (the library's copy is hidden while the checker runs)."""
    dx, dy = q[:, 0] - l, q[:, 1] - w
    return np.minimum(np.maximum(dx, dy), 0.0) + np.maximum(dx, 0.0) ** 2 + np.maximum(dy, 0.0) ** 2


def test_the_hand_copy_of_the_printed_formula_is_the_librarys() -> None:
    q = np.random.default_rng(3).uniform(-3, 3, (50, 2))
    assert np.allclose(_printed(q, 1.0, 0.5), rectangle_sdf_as_printed(q, 1.0, 0.5), atol=1e-12)


def _k_smallest_overall(h, k):
    """06.4's usual mistake: the k smallest rows of all obstacles together (k <= 0: every row)."""
    keep = np.zeros(len(h), dtype=bool)
    keep[np.argsort(h)[:k] if k > 0 else slice(None)] = True
    return keep


MISTAKES = {
    "01.1": (_flip_first, "sign"),
    "01.2": (_halve_slack_weight, "factor 2"),
    "01.4": (lambda out, x, goal, gamma, R, w: (out[0], gamma * ((x - goal) @ (x - goal))), "slack of u = 0"),
    "02.1": (lambda out, q, r: (out[0] + r, out[1]), "radius is missing"),
    "02.2": (lambda out, q, l, w: (_printed(q, l, w), out[1]), "erratum 4"),
    "02.5": (lambda out, s, phi: s / 2.0, "right angle only"),
    "03.1": (_flip_first, "sign"),
    "03.2": (lambda out, x, q_w, v_o, h, grad_b, alpha: (out[0], alpha * h), "dh/dt term is missing"),
    "03.4": (lambda out, normals, u_max, v_o: out - 2 * normals @ v_o, "sign of dh/dt"),
    "04.1": (lambda out, x, goal: (out[0], out[1], 2 * (x[:2] - goal)), "single integrator"),
    "04.2": (lambda out, x, goal: (out[0], 2 * out[1], out[2]), "erratum 2"),  # eq. (14) as printed: 2 t_2 = 4e
    "04.4": (lambda out, X, goal, g: -np.asarray(out), "sign"),
    "05.1": (_flip_cbf_rows, "sign of the CBF rows"),
    "05.2": (lambda out, scenario, params: out[:-1], "records"),
    "06.1": (lambda out, x: (out[0], np.array(out[1])[[1, 0, 2]]), "swapped"),
    "06.2": (lambda out, X, goal: -np.asarray(out), "sign"),
    "06.4": (lambda out, h, obstacle, k: _k_smallest_overall(h, k), "over all obstacles"),
    "09.2": (lambda out, A, B: float(np.linalg.norm(A[:, None, :] - B[None], axis=-1).min()), "closest pair of vertices"),
    "11.1": (lambda out, h, dh_dxi, dh_dxj, x_i, xdot_j, alpha, sharing: (out[0], -alpha * h), "half"),
}


@pytest.mark.parametrize("ex", IMPLEMENT, ids=lambda e: e.id)
def test_the_usual_mistake_gets_its_hint(ex, sol) -> None:
    post, hint = MISTAKES[ex.id]
    result = evaluate(ex.id, _wrap(sol[ex.id], post))
    assert result.status == "fail" and hint in result.message, result.line()


def test_the_rectangle_checker_catches_an_unsigned_gradient(sol) -> None:
    result = evaluate("02.2", _wrap(sol["02.2"], lambda out, q, l, w: (out[0], np.abs(out[1]))))
    assert result.status == "fail" and "sign of q" in result.message


def test_the_closed_loop_checker_reports_where_a_wrong_loop_leaves(sol) -> None:
    def off_loop(scenario, params):  # the right length, every state off by 1e-6 relative
        return sol["05.2"](scenario, params) * (1 + 1e-6)

    result = evaluate("05.2", off_loop)
    assert result.status == "fail" and "leaves simulate()'s" in result.message


def test_wrong_shapes_and_nan_are_named(sol) -> None:
    assert "shape" in evaluate("02.1", lambda q, r: (np.zeros(3), np.zeros((3, 2)))).message
    assert "NaN" in evaluate("02.1", lambda q, r: (np.full(len(q), np.nan), np.zeros((len(q), 2)))).message
    assert "inf" in evaluate("06.2", lambda X, goal: np.full(len(X), np.inf)).message
    assert "tuple" in evaluate("01.1", lambda x, c, r, alpha: 1.0).message
    assert "function" in evaluate("01.1", 3.0).message


def test_a_raising_function_fails_with_its_reason_not_a_traceback() -> None:
    result = evaluate("04.1", lambda x, goal: 1 / 0)
    assert result.status == "fail" and "ZeroDivisionError" in result.message


# ------------------------------------------------------------------ check(): one line, None, the log


def test_check_prints_one_line_and_returns_none(capsys, sol) -> None:
    assert exercises.check("02.1", sol["02.1"]) is None
    assert exercises.check("02.4", None) is None
    assert exercises.check("02.4", "a") is None
    assert exercises.check("02.4", "z") is None
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("[02.1] pass: ")
    assert lines[1].startswith("[02.4] not yet answered: ")
    assert lines[2].startswith("[02.4] answered: you chose 'a'") and "grader" in lines[2]
    assert lines[3].startswith("[02.4] fail: ")
    assert len(lines) == 4


def test_check_swallows_the_students_prints(capsys, sol) -> None:
    def chatty(q, r):
        print("debug output")
        return sol["02.1"](q, r)

    exercises.check("02.1", chatty)
    assert capsys.readouterr().out.count("\n") == 1


def test_check_writes_nothing_and_is_skipped_in_a_grading_kernel(tmp_path, monkeypatch, capsys, sol) -> None:
    monkeypatch.chdir(tmp_path)
    exercises.check("02.1", sol["02.1"])
    monkeypatch.setenv(exercises.GRADING_ENV, "1")
    exercises.check("02.1", sol["02.1"])
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("[02.1] pass") and "skipped" in lines[1]
    assert list(tmp_path.iterdir()) == []  # no grade log, no file of any kind
    assert not hasattr(exercises, "GRADE_LOG_ENV")


def test_a_wrong_answer_without_a_targeted_hint_names_the_case_and_the_component(sol) -> None:
    def off(q, r):  # right shape, off by 1e-3 at the third point only
        h, g = sol["02.1"](q, r)
        h = h.copy()
        h[min(2, len(h) - 1)] += 1e-3
        return h, g

    message = evaluate("02.1", off).message
    assert message.startswith("case 1: q[") and "r = " in message and "(component " in message
    assert "expected h[" in message and ", got " in message


def test_checker_output_is_the_same_on_every_run(sol) -> None:
    ex = "03.2"
    assert evaluate(ex, sol[ex]) == evaluate(ex, sol[ex])
    assert re.search(r"on \d+ random", evaluate(ex, sol[ex]).message)


def test_the_closed_loop_cannot_borrow_simulates_loop() -> None:
    from cbf_lab.simulation import collision_points, make_controller, obstacle_tracks, run_loop

    def borrowed(scenario, params):
        model = scenario.dynamics_model(params)
        pos, vel = obstacle_tracks(scenario, params.n_steps, params.dt)
        return run_loop(model, make_controller(model, params), collision_points(scenario, params),
                        scenario.initial_state(), scenario.goal, pos, vel, params)

    result = evaluate("05.2", borrowed)
    assert result.status == "fail" and "does not count" in result.message


def test_the_closed_loop_solution_is_simulate_bit_for_bit(sol) -> None:
    scenario = load_scenario("single_integrator")
    for name in ("paper", "authors"):
        params = load_params(name, "single_integrator")
        assert np.array_equal(sol["05.2"](scenario, params), simulate(scenario, params).state)


def test_the_row_selection_takes_the_graders_json_mask(sol) -> None:
    # the grader reads a student's outputs back as JSON numbers: a mask of 0.0 / 1.0 is still a mask
    as_numbers = _wrap(sol["06.4"], lambda out, h, obstacle, k: np.asarray(out, dtype=float))
    assert evaluate("06.4", as_numbers).status == "pass"
    assert "boolean mask" in evaluate("06.4", lambda h, obstacle, k: np.full(len(h), 0.5)).message
