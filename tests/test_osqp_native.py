"""OSQP called natively on the rescaled eq. (24) (cbf_lab/osqp_native.py).

The rescaled QP is checked to be the same QP (same minimiser, found by daqp, on every recorded
state of S1 and S2), the closed loop with OSQP against daqp's (constraints to 1e-6, positions to
1e-6 m), and the workspace's padding, growth and warm start.
"""

from __future__ import annotations

from ctypes import c_int

import daqp
import numpy as np
import pytest

from cbf_lab import load_params, load_scenario, simulate
from cbf_lab.barriers.cbf import point_rows, smallest_per_obstacle
from cbf_lab.controller import SLACK_BOUND, CLFCBFQP
from cbf_lab.osqp_native import KKT_TOL, NativeOSQP, kkt_errors
from cbf_lab.simulation import collision_points

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

MODELS = ("single_integrator", "unicycle")


def make_controller(params, scenario, solver):
    return CLFCBFQP(scenario.dynamics_model(params), params.R, params.slack_weight, params.gamma_d,
                    params.gamma_theta, params.alpha, solver=solver,
                    drop_degenerate_heading_row=params.drop_degenerate_heading_row)


def daqp_solve(P, G, h, lb, ub):
    """daqp on 1/2 z'Pz s.t. G z <= h, lb <= z <= ub: (z, multipliers of the rows, of the bounds)."""
    nz = P.shape[0]
    bupper = np.concatenate((ub, h))
    blower = np.concatenate((lb, np.full(h.shape[0], -SLACK_BOUND)))
    z, _, exitflag, info = daqp.solve(P, np.zeros(nz), G, bupper, blower, np.zeros(nz + h.shape[0], dtype=c_int))
    assert exitflag > 0
    lam = np.asarray(info["lam"])
    return np.asarray(z), lam[nz:], lam[:nz]


@pytest.fixture(scope="module", params=MODELS)
def recorded(request):
    """(params, scenario, daqp's record, [(G, h, nc, P, lb, ub)] at every step of daqp's run)."""
    model = request.param
    scenario, params = load_scenario(model), load_params("paper", model)
    rec = simulate(scenario, params, solver="daqp")
    cp = collision_points(scenario, params)
    robot = scenario.dynamics_model(params)
    shape = scenario.robot_shape(params.body_model)
    ctrl = make_controller(params, scenario, "daqp")
    qps = []
    for k in range(rec.steps):
        x = rec.state[k]
        rows = point_rows(robot, shape, x, cp.local + rec.obstacle_position[k][cp.owner],
                          rec.obstacle_velocity[k][cp.owner], cp.owner, cp.offset, include_dh_dt=params.dh_dt)
        rows = smallest_per_obstacle(rows, params.rows_per_obstacle)
        P, _, G, h, lb, ub = ctrl.qp(x, scenario.goal, rows)
        qps.append((G, h, G.shape[0] - len(rows), P, lb, ub))
    return params, scenario, rec, qps


def native_for(params, scenario, **kwargs):
    model = scenario.dynamics_model(params)
    k = 2 if model.n == 3 else 1
    return NativeOSQP(np.asarray(params.R), params.slack_weight, k, model.u_min_array, model.u_max_array, **kwargs)


# ---------------------------------------------------------------- the rescaled QP is the same QP
def test_rescaled_qp_has_daqps_minimiser(recorded):
    """daqp on the rescaled QP, mapped back (delta = sigma w), gives daqp's minimiser of eq. (24)."""
    params, scenario, rec, qps = recorded
    native = native_for(params, scenario)
    worst_u, worst_delta = 0.0, 0.0
    for G, h, nc, P, lb, ub in qps:
        z_ref, _, _ = daqp_solve(P, G, h, lb, ub)
        P_s, G_s, h_s, sigma, c = native.scaled_qp(G, h, nc)
        m = native.m
        x, _, _ = daqp_solve(P_s, G_s, h_s, np.concatenate((lb[:m], -lb[m:] * 0 - SLACK_BOUND)),
                             np.concatenate((ub[:m], ub[m:] * 0 + SLACK_BOUND)))
        z = np.concatenate((x[:m], sigma * x[m:]))
        worst_u = max(worst_u, float(np.abs(z[:m] - z_ref[:m]).max()))
        worst_delta = max(worst_delta, float(np.max(np.abs(z[m:] - z_ref[m:]) / np.maximum(1.0, np.abs(z_ref[m:])))))
    assert worst_u <= 1e-9 and worst_delta <= 1e-9, (worst_u, worst_delta)


def test_rescaled_qp_is_the_same_objective_and_rows(recorded):
    """At random points: objective / c and (rows - rhs) times a positive factor per row."""
    params, scenario, _, qps = recorded
    native = native_for(params, scenario)
    rng = np.random.default_rng(12)
    for G, h, nc, P, lb, ub in qps[::10]:
        P_s, G_s, h_s, sigma, c = native.scaled_qp(G, h, nc)
        assert np.all(sigma >= 1.0) and float(c) > 0
        # the objective at u = 0 with the slacks u = 0 needs (|h| of each CLF row) is O(1)
        w0 = np.abs(h[:nc]) / sigma[:nc]
        x0 = np.concatenate((np.zeros(native.m), w0, np.zeros(native.k - nc)))
        assert 0.0 <= 0.5 * x0 @ P_s @ x0 <= native.k
        assert np.abs(P_s).max() <= 1.0 + 1e-12
        for _ in range(20):
            z = np.concatenate((rng.uniform(lb[:native.m], ub[:native.m]), rng.normal(0.0, 100.0, native.k)))
            x = np.concatenate((z[:native.m], z[native.m:] / sigma))
            assert 0.5 * x @ P_s @ x == pytest.approx(0.5 * z @ P @ z / float(c), rel=1e-12)
            factor = np.ones(G.shape[0])
            factor[:nc] = 1.0 / sigma[:nc]
            np.testing.assert_allclose(G_s @ x - h_s, factor * (G @ z - h), rtol=1e-12, atol=1e-9)


# ---------------------------------------------------------------- closed loop against daqp
@pytest.fixture(scope="module", params=MODELS)
def osqp_run(request):
    scenario, params = load_scenario(request.param), load_params("paper", request.param)
    return request.param, simulate(scenario, params, solver="daqp"), simulate(scenario, params, solver="osqp")


def test_every_osqp_step_meets_the_constraints_and_follows_daqp(osqp_run):
    _, ref, rec = osqp_run
    assert rec.outcome == ref.outcome == "arrived" and rec.outcome_step == ref.outcome_step
    assert rec.max_violation.shape == (rec.steps,) and float(rec.max_violation.max()) <= 1e-6
    distance = np.hypot(*(rec.pose[:, :2] - ref.pose[:, :2]).T)
    assert float(distance.max()) <= 1e-6


def test_osqp_runs_are_deterministic(osqp_run):
    key, _, rec = osqp_run
    again = simulate(load_scenario(key), load_params("paper", key), solver="osqp")
    np.testing.assert_array_equal(again.pose, rec.pose)
    np.testing.assert_array_equal(again.control, rec.control)


@pytest.mark.parametrize("name, pset", [("single_integrator", "authors"), ("unicycle", "authors"), ("crossing", "paper"),
                                        ("crossing", "authors"), ("large_obstacle", "paper")])
def test_other_scenarios_and_the_authors_set_follow_daqp(name, pset):
    """Beyond the targets' S1/S2: the other shipped scenarios and the authors' parameter set."""
    scenario = load_scenario(name)
    params = load_params(pset, scenario.dynamics)
    ref, rec = simulate(scenario, params, solver="daqp"), simulate(scenario, params, solver="osqp")
    assert (rec.outcome, rec.outcome_step) == (ref.outcome, ref.outcome_step)
    assert float(rec.max_violation.max()) <= 1e-6
    assert float(np.hypot(*(rec.pose[:, :2] - ref.pose[:, :2]).T).max()) <= 1e-6


def test_every_answer_is_verified_and_matches_daqp(recorded):
    """The QPs of daqp's run in order (warm start from step to step): each answer passes the KKT check."""
    params, scenario, _, qps = recorded
    native = native_for(params, scenario)
    attempts = []
    for G, h, nc, P, lb, ub in qps:
        z_ref, _, _ = daqp_solve(P, G, h, lb, ub)
        answer = native.solve(G, h, nc)
        assert answer.verified, answer.status
        attempts.append(answer.attempts)
        np.testing.assert_allclose(answer.z[:native.m], z_ref[:native.m], rtol=0, atol=1e-8)
    # most steps are solved by the first, loose attempt; the re-runs are the exception
    assert np.mean(np.array(attempts) == 1) >= 0.75, attempts


# ---------------------------------------------------------------- KKT check, padding, growth, warm start
def test_kkt_errors_accept_the_optimum_and_reject_a_wrong_point(recorded):
    params, scenario, _, qps = recorded
    native = native_for(params, scenario)
    m = native.m
    for G, h, nc, P, lb, ub in qps[::15]:
        z, lam_rows, lam_bounds = daqp_solve(P, G, h, lb, ub)
        lam_box = lam_bounds[:m]
        ok = kkt_errors(native.P_diag, G, h, native.u_min, native.u_max, z, lam_rows, lam_box)
        assert all(e <= tol for e, tol in zip(ok, KKT_TOL.values())), ok
        # the same multipliers at a moved point: not stationary (or infeasible)
        moved = z.copy()
        moved[:m] += 1e-3
        bad = kkt_errors(native.P_diag, G, h, native.u_min, native.u_max, moved, lam_rows, lam_box)
        assert bad[0] > KKT_TOL["primal"] or bad[1] > KKT_TOL["stationarity"], bad
        # the optimum without the multiplier of its largest active row: not stationary
        dropped = lam_rows.copy()
        dropped[np.argmax(lam_rows)] = 0.0
        bad = kkt_errors(native.P_diag, G, h, native.u_min, native.u_max, z, dropped, lam_box)
        assert bad[1] > KKT_TOL["stationarity"], bad


def test_padding_and_growing_row_counts(recorded):
    """Fewer rows than the capacity are padded; more grow it (a new setup); the answers stay daqp's."""
    params, scenario, _, qps = recorded
    G, h, nc, P, lb, ub = qps[len(qps) // 3]
    n_cbf = G.shape[0] - nc
    native = native_for(params, scenario, capacity=4)
    assert native.capacity == 4
    capacities = []
    for n in (3, 10, n_cbf, 5, n_cbf, 1):
        Gn, hn = G[:nc + n], h[:nc + n]
        answer = native.solve(Gn, hn, nc)
        z_ref, _, _ = daqp_solve(P, Gn, hn, lb, ub)
        assert answer.verified, (n, answer.status)
        np.testing.assert_allclose(answer.z[:native.m], z_ref[:native.m], rtol=0, atol=1e-8, err_msg=f"{n} rows")
        capacities.append(native.capacity)
    assert capacities == [4, 20, 2 * n_cbf, 2 * n_cbf, 2 * n_cbf, 2 * n_cbf]
    assert native.setups == 3  # first setup, growth to 20, growth to 2 N; shrinking pads instead


def test_a_dropped_heading_row_is_padding():
    """The authors' rule drops (24c) in some steps: k = 2 slacks, one CLF row; delta_theta is then 0."""
    scenario, params = load_scenario("unicycle"), load_params("paper", "unicycle")
    rec = simulate(scenario, params, solver="daqp")
    cp = collision_points(scenario, params)
    robot = scenario.dynamics_model(params)
    ctrl = make_controller(params, scenario, "daqp")
    native = native_for(params, scenario)
    for k in (0, 40, 120):
        x = rec.state[k]
        rows = point_rows(robot, scenario.robot_shape(params.body_model), x, cp.local + rec.obstacle_position[k][cp.owner],
                          rec.obstacle_velocity[k][cp.owner], cp.owner, cp.offset)
        P, _, G, h, lb, ub = ctrl.qp(x, scenario.goal, rows)
        for Gk, hk, nc in ((G, h, 2), (np.delete(G, 1, axis=0), np.delete(h, 1), 1), (G, h, 2)):
            answer = native.solve(Gk, hk, nc)
            z_ref, _, _ = daqp_solve(P, Gk, hk, lb, ub)
            assert answer.verified, answer.status
            np.testing.assert_allclose(answer.z[:2], z_ref[:2], rtol=0, atol=1e-8)
            if nc == 1:
                assert abs(answer.z[3]) <= 1e-9


def test_warm_start_takes_fewer_iterations_than_cold_starts(recorded):
    """The same QPs in order, warm started from the previous answer or cold (x = 0, y = 0) each time."""
    params, scenario, _, qps = recorded
    warm, cold = native_for(params, scenario), native_for(params, scenario)
    iterations = {"warm": [], "cold": []}
    for G, h, nc, *_ in qps:
        a = warm.solve(G, h, nc)
        cold.reset()
        b = cold.solve(G, h, nc)
        assert a.verified and b.verified, (a.status, b.status)
        np.testing.assert_allclose(a.z[:2], b.z[:2], rtol=0, atol=1e-8)
        iterations["warm"].append(a.iterations)
        iterations["cold"].append(b.iterations)
    # OSQP's iteration counts follow the last bits of its input, which depend on the CPU's BLAS
    # kernel. Measured under five OpenBLAS kernels and with numpy's SIMD off (tools/portability.py):
    # median warm/cold 0.18 (S1) and 0.55-0.65 (S2), total 0.47-0.80, warm <= cold in 84-87 % of the
    # steps. The bounds leave room for that spread and still fail if warm starting stops helping.
    warm_it, cold_it = np.array(iterations["warm"]), np.array(iterations["cold"])
    assert np.median(warm_it) < 0.75 * np.median(cold_it), iterations
    assert warm_it.sum() < 0.9 * cold_it.sum(), iterations
    assert np.mean(warm_it <= cold_it) >= 0.75, iterations


def test_controller_uses_the_native_path():
    scenario, params = load_scenario("single_integrator"), load_params("paper", "single_integrator")
    ctrl = make_controller(params, scenario, "osqp")
    ref = make_controller(params, scenario, "daqp")
    cp = collision_points(scenario, params)
    x = scenario.initial_state()
    pos = np.array([o.position for o in scenario.obstacles])
    vel = np.array([o.velocity for o in scenario.obstacles])
    rows = point_rows(scenario.dynamics_model(params), scenario.robot_shape(params.body_model), x,
                      cp.local + pos[cp.owner], vel[cp.owner], cp.owner, cp.offset)
    sol = ctrl.solve(x, scenario.goal, rows)
    assert ctrl.osqp_answer is not None and ctrl.osqp_answer.verified
    np.testing.assert_allclose(sol.u, ref.solve(x, scenario.goal, rows).u, rtol=0, atol=1e-8)
    assert "OSQP status 'solved'" in ctrl.osqp_answer.status


def test_an_unknown_osqp_setting_is_refused_at_construction():
    scenario, params = load_scenario("single_integrator"), load_params("paper", "single_integrator")
    with pytest.raises(ValueError, match=r"unknown OSQP setting\(s\) \['no_such_setting'\]") as info:
        native_for(params, scenario, settings={"no_such_setting": 1})
    assert "eps_abs" in str(info.value) and "\n" not in str(info.value)
    assert native_for(params, scenario, settings={"eps_abs": 1e-4}).settings["eps_abs"] == 1e-4
