"""The CLF-CBF-QP of eq. (24): every constraint checked independently, and a second backend."""

from __future__ import annotations

import math

import numpy as np
import pytest
import qpsolvers

from cbf_lab.barriers.cbf import CBFRows, point_rows, smallest_per_obstacle
from cbf_lab.controller import CLFCBFQP, UNSUPPORTED_BACKENDS, available_solvers
from cbf_lab.errors import InfeasibleQPError, SolverError
from cbf_lab.params import load_params
from cbf_lab.scenario import load_scenario
from cbf_lab.simulation import collision_points, simulate

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

TOL = 1e-7
MODELS = ("single_integrator", "unicycle")
SECOND_BACKENDS = {"quadprog": 1e-5, "osqp": 1e-3}


def make_controller(params, scenario, solver=None):
    return CLFCBFQP(
        scenario.dynamics_model(params), params.R, params.slack_weight, params.gamma_d, params.gamma_theta, params.alpha,
        solver=solver or params.solver, drop_degenerate_heading_row=params.drop_degenerate_heading_row,
    )


# ---------------------------------------------------------------- independent CLF terms
def clf_terms(dynamics, x, goal):
    """[(V, L_g V)] for V_d and (unicycle) V_theta, by hand: V by its definition, L_g V by
    central differences of V along each input direction."""
    def V_d(z):
        return (z[0] - goal[0]) ** 2 + (z[1] - goal[1]) ** 2

    def V_th(z):
        c, s = math.cos(z[2]), math.sin(z[2])
        return (c * (goal[1] - z[1]) - s * (goal[0] - z[0])) ** 2

    if dynamics == "single_integrator":
        columns = [np.array([1.0, 0.0]), np.array([0.0, 1.0])]
        funcs = [V_d]
    else:
        c, s = math.cos(x[2]), math.sin(x[2])
        columns = [np.array([c, s, 0.0]), np.array([0.0, 0.0, 1.0])]
        funcs = [V_d, V_th]
    eps = 1e-6
    return [(V(x), np.array([(V(x + eps * g) - V(x - eps * g)) / (2 * eps) for g in columns])) for V in funcs]


# ---------------------------------------------------------------- states from the real scenarios
@pytest.fixture(scope="module", params=[(m, ps) for m in MODELS for ps in ("paper", "authors")],
                ids=lambda mp: f"{mp[0]}-{mp[1]}")
def cases(request):
    """(params, scenario, [(step, x, rows)]) at several states of the closed loop."""
    model, pset = request.param
    scenario = load_scenario(model)
    params = load_params(pset, model)
    rec = simulate(scenario, params)
    cp = collision_points(scenario, params)
    robot_model = scenario.dynamics_model(params)
    shape = scenario.robot_shape(params.body_model)
    # Fixed steps plus the steps where each obstacle comes closest (constraints active there).
    steps = {0, 5, 15, 30, 60, 90, 120, rec.steps - 1}
    steps |= {int(k) for k in np.argmin(rec.min_h, axis=0)}
    steps |= {int(k) + 1 for k in np.argmin(rec.min_h, axis=0) if k + 1 < rec.steps}
    out = []
    for k in sorted(s for s in steps if 0 <= s < rec.steps):
        x = rec.state[k]
        q_w = cp.local + rec.obstacle_position[k][cp.owner]
        v_w = rec.obstacle_velocity[k][cp.owner]
        rows = point_rows(robot_model, shape, x, q_w, v_w, cp.owner, cp.offset, include_dh_dt=params.dh_dt)
        out.append((k, x, smallest_per_obstacle(rows, params.rows_per_obstacle)))
    return params, scenario, out


def objective(params, u, delta):
    R = np.asarray(params.R)
    return 0.5 * float(u @ (R * u)) + params.slack_weight * float(delta @ delta)


def test_every_constraint_of_eq24_holds(cases):
    params, scenario, states = cases
    ctrl = make_controller(params, scenario)
    u_max = np.asarray(params.u_max)
    n_active = 0
    for k, x, rows in states:
        sol = ctrl.solve(x, scenario.goal, rows, step=k)
        u, delta = sol.u, sol.delta
        assert u.shape == (2,)
        # (24e) input box
        assert np.all(np.abs(u) <= u_max + TOL), (k, u)
        # (24b)-(24c) CLF rows, with the returned slacks
        terms = clf_terms(scenario.dynamics, x, scenario.goal)
        assert delta.shape == (len(terms),)
        for i, (V, LgV) in enumerate(terms):
            if i == 1 and params.drop_degenerate_heading_row and np.all(np.abs(LgV) < 1e-12):
                continue
            gamma = params.gamma_d if i == 0 else params.gamma_theta
            assert LgV @ u + gamma * V <= delta[i] + 1e-6 * (1 + abs(gamma * V)), (k, i)
            assert sol.V[i] == pytest.approx(V, rel=1e-12, abs=1e-12)
        # (24d) every CBF row handed to the QP
        lhs = rows.Lfh + rows.Lgh @ u + rows.dh_dt + params.alpha * rows.h
        assert np.all(lhs >= -TOL), (k, lhs.min())
        n_active += int(np.any(lhs < 1e-6))
    assert n_active >= 1, "no state with an active CBF row: the check would be vacuous"


@pytest.mark.parametrize("backend", list(SECOND_BACKENDS))
def test_matches_a_second_backend(cases, backend):
    params, scenario, states = cases
    assert backend in qpsolvers.available_solvers
    ctrl = make_controller(params, scenario)
    other = make_controller(params, scenario, solver=backend)
    tol = SECOND_BACKENDS[backend]
    for k, x, rows in states:
        a = ctrl.solve(x, scenario.goal, rows, step=k)
        b = other.solve(x, scenario.goal, rows, step=k)
        np.testing.assert_allclose(a.u, b.u, atol=tol, err_msg=f"step {k}")
        ja, jb = objective(params, a.u, a.delta), objective(params, b.u, b.delta)
        if backend == "quadprog":
            assert ja <= jb + 1e-9 * max(1.0, abs(jb)), (k, ja, jb)
        else:  # osqp's point is only accurate to its tolerances; compare at that accuracy
            assert ja <= jb + 1e-5 * max(1.0, abs(jb)), (k, ja, jb)


def test_matches_an_independent_formulation(cases):
    """Eq. (24) assembled here from scratch (CLF terms by finite differences, the CBF rows as given)
    and handed straight to quadprog: catches a wrong weight or a wrong row that both qpsolvers
    backends of the controller would share."""
    import quadprog

    params, scenario, states = cases
    ctrl = make_controller(params, scenario)
    R = np.asarray(params.R)
    u_max = np.asarray(params.u_max)
    for k, x, rows in states:
        terms = clf_terms(scenario.dynamics, x, scenario.goal)
        nk = len(terms)
        nz = 2 + nk
        Gq = np.diag(np.concatenate((R, np.full(nk, 2.0 * params.slack_weight))))
        cols, rhs = [], []
        for i, (V, LgV) in enumerate(terms):  # delta_i - L_g V_i u >= gamma_i V_i
            if i == 1 and params.drop_degenerate_heading_row and np.all(np.abs(LgV) < 1e-12):
                continue
            c = np.zeros(nz)
            c[:2] = -LgV
            c[2 + i] = 1.0
            cols.append(c)
            rhs.append((params.gamma_d if i == 0 else params.gamma_theta) * V)
        for j in range(len(rows)):  # L_g h u >= -(L_f h + dh/dt + alpha h)
            c = np.zeros(nz)
            c[:2] = rows.Lgh[j]
            cols.append(c)
            rhs.append(-(rows.Lfh[j] + rows.dh_dt[j] + params.alpha * rows.h[j]))
        for j in range(2):  # -u_max <= u_j <= u_max
            for sign in (1.0, -1.0):
                c = np.zeros(nz)
                c[j] = sign
                cols.append(c)
                rhs.append(-u_max[j])
        z = quadprog.solve_qp(Gq, np.zeros(nz), np.array(cols).T, np.array(rhs), 0)[0]
        sol = ctrl.solve(x, scenario.goal, rows, step=k)
        np.testing.assert_allclose(sol.u, z[:2], atol=1e-5, err_msg=f"step {k}")
        np.testing.assert_allclose(sol.delta, z[2:], atol=1e-4 * (1 + np.abs(z[2:]).max()), err_msg=f"step {k}")


@pytest.mark.parametrize("backend", available_solvers())
@pytest.mark.parametrize("model", MODELS)
def test_every_installed_backend_solves_the_first_step(backend, model):
    """The controller documents that every supported installed qpsolvers backend works."""
    scenario, params = load_scenario(model), load_params("paper", model)
    cp = collision_points(scenario, params)
    x = scenario.initial_state()
    pos = np.array([o.position for o in scenario.obstacles])
    vel = np.array([o.velocity for o in scenario.obstacles])
    rows = point_rows(scenario.dynamics_model(params), scenario.robot_shape(params.body_model), x,
                      cp.local + pos[cp.owner], vel[cp.owner], cp.owner, cp.offset)
    ref = make_controller(params, scenario, solver="quadprog").solve(x, scenario.goal, rows)
    sol = make_controller(params, scenario, solver=backend).solve(x, scenario.goal, rows)
    np.testing.assert_allclose(sol.u, ref.u, atol=1e-3)


# ---------------------------------------------------------------- failures
def infeasible_rows():
    # Two rows u_x + alpha h >= 0 with h = -3 and alpha = 1: both demand u_x >= 3 > u_max = 2.
    return CBFRows(
        h=np.array([-3.0, -3.0]), Lfh=np.zeros(2), Lgh=np.array([[1.0, 0.0], [1.0, 0.0]]),
        dh_dt=np.zeros(2), obstacle=np.array([0, 1]),
    )


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("solver", ["daqp", "quadprog", "osqp"])
def test_infeasible_qp_raises_with_details(model, solver):
    scenario = load_scenario(model)
    params = load_params("paper", model)
    assert params.alpha == 1.0 and params.u_max[0] == 2.0
    ctrl = make_controller(params, scenario, solver=solver)
    x = scenario.initial_state()
    with pytest.raises(InfeasibleQPError) as info:
        ctrl.solve(x, scenario.goal, infeasible_rows(), step=7)
    err = info.value
    assert isinstance(err, SolverError)
    assert err.step == 7
    np.testing.assert_array_equal(err.state, x)
    assert err.min_h == -3.0
    assert isinstance(err.status, str) and err.status
    msg = str(err)
    assert "step 7" in msg
    assert "smallest h -3 m" in msg


def test_feasible_rows_just_inside_the_box_solve():
    # Control: u_x >= 1.9 is feasible with u_max 2 and the solution sits on that row.
    scenario = load_scenario("single_integrator")
    params = load_params("paper", "single_integrator")
    ctrl = make_controller(params, scenario)
    rows = CBFRows(np.array([-1.9]), np.zeros(1), np.array([[1.0, 0.0]]), np.zeros(1), np.array([0]))
    # Goal straight down-left so the CLF pulls u_x negative: the CBF row must bind.
    sol = ctrl.solve(np.array([5.0, 5.0]), np.array([0.0, 0.0, 0.0]), rows)
    assert sol.u[0] == pytest.approx(1.9, abs=1e-7)


def test_unknown_solver_names_installed_backends():
    scenario = load_scenario("single_integrator")
    params = load_params("paper", "single_integrator")
    with pytest.raises(ValueError) as info:
        make_controller(params, scenario, solver="no_such_qp_backend")
    msg = str(info.value)
    assert "no_such_qp_backend" in msg
    for name in available_solvers():
        assert name in msg


@pytest.mark.parametrize("backend", sorted(UNSUPPORTED_BACKENDS))
def test_unsupported_backend_is_refused_with_the_reason(backend):
    if backend not in qpsolvers.available_solvers:
        pytest.skip(f"{backend} not installed")
    scenario = load_scenario("single_integrator")
    params = load_params("paper", "single_integrator")
    with pytest.raises(ValueError, match="not supported") as info:
        make_controller(params, scenario, solver=backend)
    assert backend in str(info.value) and "daqp" in str(info.value)
    assert backend not in available_solvers()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"R": [-1.0, 1.0]},
        {"R": [0.0, 1.0]},
        {"R": [1.0, 1.0, 1.0]},
        {"R": [1.0]},
        {"alpha": 0.0},
        {"alpha": -1.0},
        {"alpha": float("nan")},
        {"slack_weight": 0.0},
        {"gamma_d": -1.0},
        {"gamma_theta": 0.0},
    ],
    ids=lambda kw: "-".join(f"{k}={v}" for k, v in kw.items()),
)
def test_bad_controller_parameters(kwargs):
    scenario = load_scenario("unicycle")
    params = load_params("paper", "unicycle")
    args = {"R": params.R, "slack_weight": params.slack_weight, "gamma_d": params.gamma_d, "gamma_theta": params.gamma_theta,
            "alpha": params.alpha, **kwargs}
    with pytest.raises(ValueError):
        CLFCBFQP(scenario.dynamics_model(params), **args)


@pytest.mark.parametrize("solver", ["daqp", "quadprog"])
def test_a_dropped_heading_row_leaves_no_slack_on_the_first_cbf_row(solver):
    """Two CLF rows at one step, one at the next (the authors' rule drops (24c)): row 1 becomes a
    CBF row and must not keep delta_theta's -1, or that CBF row could be violated by paying slack."""
    from cbf_lab.barriers.cbf import CBFRows
    from cbf_lab.dynamics import Unicycle

    model = Unicycle(u_max=(2.0, 1.0))
    ctl = CLFCBFQP(model, [2.0, 0.2], 1000.0, 1.0, 3.0, 1.0, solver=solver, heading_clf=True,
                   drop_degenerate_heading_row=True)
    goal = np.array([10.0, 0.0])
    # One row that forbids forward motion: -L_g h u <= b with L_g h = (-1, 0) and b = 0, i.e. v <= 0.
    rows = CBFRows(np.array([0.0]), np.zeros(1), np.array([[-1.0, 0.0]]), np.zeros(1), np.array([0]))
    ctl.solve(np.array([0.0, 0.0, 0.5]), goal, rows)  # heading error: (24b) and (24c)
    _, _, G, h, _, _ = ctl.qp(np.array([0.0, 0.0, 0.0]), goal, rows)  # facing the goal: (24c) dropped
    assert G.shape[0] == 2  # (24b) and the CBF row
    np.testing.assert_array_equal(G[1], [1.0, 0.0, 0.0, 0.0])
    sol = ctl.solve(np.array([0.0, 0.0, 0.0]), goal, rows)
    assert sol.u[0] <= 1e-9  # the CBF row holds; the CLF pulls the other way at full weight
