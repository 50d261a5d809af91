"""The deadlock detector (cbf_lab.liveness.detector) on constructed cases with known answers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cbf_lab.barriers.cbf import CBFRows
from cbf_lab.barriers.clf import V_d
from cbf_lab.controller import CLFCBFQP
from cbf_lab.dynamics import SingleIntegrator
from cbf_lab.liveness.detector import DEADLOCKED, MOVING, DeadlockDetector, active_rows, in_kkt_cone
from cbf_lab.params import load_params
from cbf_lab.record import OUTCOMES, Record
from cbf_lab.scenario import load_scenario
from cbf_lab.simulation import simulate

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel


def test_cone_membership_known_answers():
    # -grad = (-1, 0) is the normal itself: inside, residual 0
    assert in_kkt_cone(np.array((1.0, 0.0)), np.array(((-1.0, 0.0),))) == (True, 0.0)
    # -grad = (-1, -1) is a positive combination of (-1, 0) and (0, -1): inside
    inside, res = in_kkt_cone(np.array((1.0, 1.0)), np.array(((-1.0, 0.0), (0.0, -1.0))))
    assert inside and res < 1e-12
    # the same -grad against one normal only: residual = sin 45 degrees
    inside, res = in_kkt_cone(np.array((1.0, 1.0)), np.array(((-1.0, 0.0),)))
    assert not inside and res == pytest.approx(np.sqrt(0.5))
    # a normal pointing the other way does not oppose the CLF at all
    inside, res = in_kkt_cone(np.array((1.0, 0.0)), np.array(((1.0, 0.0),)))
    assert not inside and res == pytest.approx(1.0)
    assert in_kkt_cone(np.array((1.0, 0.0)), np.zeros((0, 2))) == (False, 1.0)
    assert in_kkt_cone(np.zeros(2), np.zeros((0, 2)))[0]  # at the CLF's minimum


def _point_robot_run(h_and_grad, x0, goal, steps=150):
    """A point single integrator under eq. (24) with one hand-built CBF row per step; (statuses, states)."""
    model = SingleIntegrator(u_max=(2.0, 2.0))
    qp = CLFCBFQP(model, (2.0, 2.0), 1000.0, 1.0, 3.0, 1.0)
    det = DeadlockDetector()
    x = np.asarray(x0, dtype=float)
    states = [x]
    for _ in range(steps):
        h, grad = h_and_grad(x)
        rows = CBFRows(h=np.array((h,)), Lfh=np.zeros(1), Lgh=grad[None, :], dh_dt=np.zeros(1), obstacle=np.zeros(1, int))
        sol = qp.solve(x, goal, rows)
        det.update(float(np.hypot(*(x - goal[:2]))), sol.u, float(sol.delta[0]), V_d(model, x, goal)[2], rows, 1.0)
        x = model.step(x, sol.u, 0.1)
        states.append(x)
    return det, np.array(states)


def test_point_robot_straight_behind_a_circle_is_deadlocked():
    centre, radius = np.array((2.0, 0.0)), 1.0

    def circle(x):
        d = x - centre
        r = float(np.hypot(*d))
        return r - radius, d / r

    det, states = _point_robot_run(circle, (0.0, 0.0), np.array((5.0, 0.0, 0.0)))
    assert det.status[-1] == DEADLOCKED
    k = det.deadlocked_since()
    assert k is not None and 0 < k < len(det.status) - 1
    assert all(s == DEADLOCKED for s in det.status[k:])
    assert abs(states[-1, 1]) < 1e-12 and states[-1, 0] < 1.0  # parked on the line, in front of the circle
    assert det.cone_residual[-1] < 1e-6
    assert det.codes()[-1] == 1


def test_point_robot_sliding_along_a_wall_is_moving():
    # wall: the half-plane y <= 0; the goal lies below it and far along it, the CLF pulls into and along it
    det, states = _point_robot_run(lambda x: (float(x[1]), np.array((0.0, 1.0))), (0.0, 0.5),
                                   np.array((30.0, -1.0, 0.0)), steps=60)
    sliding = slice(20, 60)
    assert np.all(np.abs(states[20:, 1]) < 0.1)            # on the wall (h -> 0 as exp(-alpha t))
    assert np.all(np.diff(states[20:, 0]) > 0.1)           # and sliding along it
    assert all(s == MOVING for s in det.status[sliding])
    assert det.deadlocked_since() is None


def test_active_rows_mask():
    rows = CBFRows(h=np.array((0.0, 1.0)), Lfh=np.zeros(2), Lgh=np.array(((1.0, 0.0), (1.0, 0.0))),
                   dh_dt=np.zeros(2), obstacle=np.zeros(2, int))
    assert active_rows(rows, np.zeros(2), 1.0).tolist() == [True, False]


@pytest.mark.parametrize("kwargs", [{"window": 0}, {"window": 2.5}, {"window": True}, {"u_tol": float("nan")},
                                    {"cone_tol": float("inf")}, {"progress_tol": -1.0}])
def test_detector_refuses_bad_settings(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        DeadlockDetector(**kwargs)


def test_s1_under_the_exact_cbf_ends_deadlocked_not_timed_out():
    sc = load_scenario("single_integrator")
    rec = simulate(sc, load_params("paper", sc.dynamics), cbf="exact")
    assert rec.outcome == "deadlocked" and rec.deadlocked and not rec.arrived
    assert 0 < rec.outcome_step < rec.steps
    assert rec.liveness.shape == (rec.steps,)
    assert np.all(rec.liveness[rec.outcome_step:] == 1)
    assert "deadlocked" in OUTCOMES


def test_a_run_that_arrives_has_no_deadlock_outcome():
    sc = load_scenario("single_integrator")
    rec = simulate(sc, load_params("paper", sc.dynamics))  # the paper's sampled CBF reaches the goal
    assert rec.outcome == "arrived"


def test_record_keeps_the_liveness_codes(tmp_path):
    sc = load_scenario("single_integrator")
    p = dataclasses.replace(load_params("paper", sc.dynamics), cbf="exact", t_max=8.0)
    rec = simulate(sc, p)
    back = Record.load(rec.save(tmp_path / "r.npz"))
    assert back.outcome == rec.outcome == "deadlocked"
    assert np.array_equal(back.liveness, rec.liveness)


def test_panels_name_a_deadlock():
    
    sc = load_scenario("single_integrator")
    rec = simulate(sc, load_params("paper", sc.dynamics), cbf="exact")
    assert rec.outcome_text().startswith(f"deadlocked from t = {rec.t[rec.outcome_step]:.1f} s (step {rec.outcome_step})")


def test_cli_exit_status_of_a_deadlocked_run(tmp_path, capsys):
    from cbf_lab.cli import main
    from cbf_lab.params import SCENARIOS_DIR

    status = main(["simulate", str(SCENARIOS_DIR / "single_integrator.toml"), "--out", str(tmp_path), "--cbf", "exact"])
    assert status == 5 and "deadlocked at step" in capsys.readouterr().err


def test_the_clf_gradient_may_come_as_a_function_called_only_when_needed():
    """The closed loop hands the detector L_g V_d as a function: it is not called while the slack
    is inactive, and when it is called the verdict equals the one from the array itself."""
    rows = CBFRows(np.array([0.0]), np.zeros(1), np.array([[-1.0, 0.0]]), np.zeros(1), np.array([0]))
    grad = np.array([-2.0, 0.0])  # the CLF pulls along +x, the one active row pushes back along -x

    def never():
        raise AssertionError("L_g V_d computed although the slack is inactive")

    status, residual = DeadlockDetector().classify(1.0, np.zeros(2), 0.0, never, rows, 1.0)
    assert status == MOVING and np.isnan(residual)
    calls = []

    def lazily():
        calls.append(1)
        return grad

    with_array = DeadlockDetector().classify(1.0, np.zeros(2), 1.0, grad, rows, 1.0)
    with_function = DeadlockDetector().classify(1.0, np.zeros(2), 1.0, lazily, rows, 1.0)
    assert with_array == with_function and with_array[0] == DEADLOCKED and calls == [1]
def test_the_detector_cone_test_is_nnls_in_closed_form():
    """The detector's planar cone test gives in_kkt_cone's verdict on random
    normals, and its residual to 1e-12: inside sectors, outside, on rays, near the tolerance; a few rows
    (plain floats) and many (arrays)."""
    from cbf_lab.liveness.detector import _in_cone_2d

    rng = np.random.default_rng(3)
    verdicts = set()
    for trial in range(3000):
        n = int(rng.integers(1, 6)) if trial % 2 else int(rng.integers(1, 14))
        normals = rng.normal(size=(n, 2)) * rng.uniform(0.1, 3.0, (n, 1))
        grad = rng.normal(size=2)
        if trial % 5 == 0:  # -grad at a residual of about the tolerance from one normal's ray
            angle = np.arctan2(normals[0, 1], normals[0, 0]) + rng.choice((-1, 1)) * np.arcsin(0.05 + rng.normal(0, 1e-3))
            grad = -np.array((np.cos(angle), np.sin(angle))) * rng.uniform(0.5, 2.0)
            normals = normals[:1]
        if trial % 7 == 0:
            normals[-1] = 0.0  # a zero row is left out by both
        want = in_kkt_cone(grad, normals, 0.05)
        got = _in_cone_2d(grad, normals, 0.05)
        assert got[0] == want[0], trial
        assert got[1] == pytest.approx(want[1], abs=1e-12), trial
        verdicts.add(got[0])
    assert verdicts == {True, False}
    for grad, normals in ((np.array((1.0, 0.0)), np.array(((-1.0, 0.0),))), (np.zeros(2), np.zeros((0, 2))),
                          (np.array((1.0, 0.0)), np.zeros((0, 2))), (np.array((1.0, 0.0)), np.zeros((2, 2)))):
        assert _in_cone_2d(grad, normals, 0.05) == in_kkt_cone(grad, normals, 0.05)
