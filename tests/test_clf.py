"""The CLFs of eqs. (12)-(14): values by hand, Lie derivatives by finite differences, errata 2-3."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cbf_lab import errata
from cbf_lab.barriers import clf
from cbf_lab.dynamics import SingleIntegrator, Unicycle

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

SI = SingleIntegrator((2.0, 2.0))
UNI = Unicycle((2.0, 1.0))
SEEDS = range(10)


# ---------------------------------------------------------------- independent references
def V_d_ref(x, goal):
    return (x[0] - goal[0]) ** 2 + (x[1] - goal[1]) ** 2


def V_theta_ref(x, goal):
    """e^2 with e the goal's lateral offset in the body frame: rotate (goal - p) by -theta, take y."""
    d = np.array([goal[0] - x[0], goal[1] - x[1]])
    c, s = math.cos(x[2]), math.sin(x[2])
    lateral = -s * d[0] + c * d[1]
    return lateral**2


def xdot_ref(model, x, u):
    if model.n == 2:
        return np.array([u[0], u[1]])
    return np.array([u[0] * math.cos(x[2]), u[0] * math.sin(x[2]), u[1]])


def fd_along_flow(V, model, x, u, goal, eps=1e-6):
    """d/dt V(x + t (f + g u)) at t = 0, central difference."""
    xd = xdot_ref(model, x, u)
    return (V(x + eps * xd, goal) - V(x - eps * xd, goal)) / (2 * eps)


def fd_gradient(V, x, goal, eps=1e-6):
    g = np.empty(x.size)
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = eps
        g[i] = (V(x + e, goal) - V(x - e, goal)) / (2 * eps)
    return g


def random_state(rng, model):
    if model.n == 2:
        return rng.uniform(-5.0, 15.0, size=2)
    return np.array([*rng.uniform(-5.0, 15.0, size=2), rng.uniform(-math.pi, math.pi)])


def random_u(rng, model):
    return rng.uniform(-1.0, 1.0, size=model.m) * np.asarray(model.u_max)


# ---------------------------------------------------------------- values by hand
def test_V_d_value_by_hand_single_integrator():
    V, LfV, LgV = clf.V_d(SI, np.array([1.0, 2.0]), np.array([4.0, 6.0, 0.0]))
    assert V == pytest.approx(25.0)  # 3^2 + 4^2
    assert LfV == 0.0
    np.testing.assert_allclose(LgV, [-6.0, -8.0])  # 2 (p - p_d), g = I


def test_V_d_value_by_hand_unicycle():
    # Facing +y (theta = pi/2), goal 3 m right and 4 m up: driving forward changes V at 2 (p - p_d) . (0, 1) = -8.
    V, LfV, LgV = clf.V_d(UNI, np.array([1.0, 2.0, math.pi / 2]), np.array([4.0, 6.0]))
    assert V == pytest.approx(25.0)
    assert LfV == 0.0
    np.testing.assert_allclose(LgV, [-8.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(
    "theta, expected_e",
    [
        (0.0, 4.0),                 # facing +x, goal at (3, 4): 4 m to the left
        (math.pi / 2, -3.0),        # facing +y: goal 3 m to the right
        (math.pi, -4.0),            # facing -x: goal 4 m to the right
        (math.atan2(4.0, 3.0), 0.0),  # facing the goal
    ],
)
def test_V_theta_value_by_hand(theta, expected_e):
    x = np.array([0.0, 0.0, theta])
    goal = np.array([3.0, 4.0, 0.0])
    V, LfV, LgV = clf.V_theta(UNI, x, goal)
    assert V == pytest.approx(expected_e**2, abs=1e-12)
    assert clf.heading_error(x, goal) == pytest.approx(expected_e, abs=1e-12)
    assert LfV == 0.0
    # Driving straight ahead keeps the lateral offset e: dV/dx . (cos, sin, 0) = 2e (s c - c s) = 0.
    assert LgV[0] == pytest.approx(0.0, abs=1e-12)


def test_V_theta_needs_a_heading():
    with pytest.raises(ValueError, match="heading"):
        clf.V_theta(SI, np.array([0.0, 0.0]), np.array([1.0, 1.0]))


# ---------------------------------------------------------------- Lie derivatives by finite differences
@pytest.mark.parametrize("model", [SI, UNI], ids=["single_integrator", "unicycle"])
@pytest.mark.parametrize("seed", SEEDS)
def test_LgV_d_u_matches_time_derivative(model, seed):
    rng = np.random.default_rng(seed)
    x, u = random_state(rng, model), random_u(rng, model)
    goal = np.array([12.0, 10.0, 0.0])
    V, LfV, LgV = clf.V_d(model, x, goal)
    assert V == pytest.approx(V_d_ref(x, goal), rel=1e-12)
    assert LgV.shape == (model.m,)
    fd = fd_along_flow(V_d_ref, model, x, u, goal)
    assert LfV + LgV @ u == pytest.approx(fd, rel=1e-6, abs=1e-6)


@pytest.mark.parametrize("seed", SEEDS)
def test_LgV_theta_u_matches_time_derivative(seed):
    rng = np.random.default_rng(50 + seed)
    x, u = random_state(rng, UNI), random_u(rng, UNI)
    goal = np.array([12.0, 10.0, 0.0])
    V, LfV, LgV = clf.V_theta(UNI, x, goal)
    assert V == pytest.approx(V_theta_ref(x, goal), rel=1e-10, abs=1e-12)
    fd = fd_along_flow(V_theta_ref, UNI, x, u, goal)
    assert LfV + LgV @ u == pytest.approx(fd, rel=1e-6, abs=1e-6)
    # Each input separately (unit inputs), so a swapped or missing column cannot cancel out.
    for j in range(UNI.m):
        e = np.zeros(UNI.m)
        e[j] = 1.0
        assert LgV[j] == pytest.approx(fd_along_flow(V_theta_ref, UNI, x, e, goal), rel=1e-6, abs=1e-6)


# ---------------------------------------------------------------- errata 2-3
@pytest.mark.parametrize("seed", SEEDS)
def test_erratum_2_printed_gradient_is_twice_the_true_one(seed):
    rng = np.random.default_rng(80 + seed)
    x = random_state(rng, UNI)
    goal = np.array([12.0, 10.0, 0.0])
    true_grad = fd_gradient(V_theta_ref, x, goal)
    printed = errata.V_theta_gradient_as_printed(x, goal)
    np.testing.assert_allclose(printed, 2.0 * true_grad, rtol=1e-6, atol=1e-6)
    assert np.linalg.norm(printed - true_grad) > 0.1 * np.linalg.norm(true_grad)
    # The library's (corrected) L_g V_theta equals the true gradient times g(x).
    g = np.array([[math.cos(x[2]), 0.0], [math.sin(x[2]), 0.0], [0.0, 1.0]])
    np.testing.assert_allclose(clf.V_theta(UNI, x, goal)[2], true_grad @ g, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("seed", SEEDS)
def test_erratum_3_printed_LgV_theta_lacks_factor_2e(seed):
    rng = np.random.default_rng(120 + seed)
    x = random_state(rng, UNI)
    goal = np.array([12.0, 10.0, 0.0])
    e = V_theta_ref(x, goal) ** 0.5 * np.sign(
        math.cos(x[2]) * (goal[1] - x[1]) - math.sin(x[2]) * (goal[0] - x[0])
    )
    true_LgV = np.array(
        [fd_along_flow(V_theta_ref, UNI, x, np.array([1.0, 0.0]), goal),
         fd_along_flow(V_theta_ref, UNI, x, np.array([0.0, 1.0]), goal)]
    )
    printed = errata.LgV_theta_as_printed(x, goal)
    np.testing.assert_allclose(2.0 * e * printed, true_LgV, rtol=1e-6, atol=1e-6)
    if abs(2.0 * e - 1.0) > 0.1 and abs(true_LgV[1]) > 1e-3:
        assert abs(printed[1] - true_LgV[1]) > 1e-3
