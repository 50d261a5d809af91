"""The scale-optimisation baseline (cbf_lab/barriers/scale_opt.py): beta against HiGHS, gradients
against finite differences and the LP's duals, the kinks, the erratum's numbers, the naive L."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import shapely
from scipy.optimize import linprog

import cbf_lab
from cbf_lab.simulation import obstacle_tracks
from cbf_lab.barriers.scale_opt import (
    CENTRE_INSIDE, SCALE_OPT_SHAPES, ScaleOptCBF, check_convex, convex_hull, faces, kernel_polygon, pose_gradients,
    robot_pieces, scale_factor,
)
from cbf_lab.config import SCALE_OPT_SHAPES as CONFIG_SHAPES
from cbf_lab.errors import ScaleOptError, ScenarioError
from cbf_lab.geometry.shapes import PAPER_L_VERTICES
from cbf_lab.params import SCENARIOS_DIR

pytestmark = pytest.mark.numbers

RECT = np.array([[-1.0, -0.5], [1.0, -0.5], [1.0, 0.5], [-1.0, 0.5]])  # the authors' 2 x 1 robot


def rect(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def rot(theta):
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def place(body, centre_b, pose):
    """World polygon and centre of a body-frame polygon at pose (x, y, theta)."""
    R = rot(pose[2])
    return body @ R.T + pose[:2], R @ centre_b + pose[:2]


def lp(V, c, Q):
    """The 3-variable LP: min beta over (x, beta), x in Q, A (x - c) <= beta b, beta >= 0 (HiGHS)."""
    A, b = faces(V, c)
    N, d = faces(Q, np.zeros(2))
    A_ub = np.vstack([np.column_stack([A, -b]), np.column_stack([N, np.zeros(len(N))])])
    b_ub = np.concatenate([A @ c, d])
    res = linprog([0, 0, 1], A_ub=A_ub, b_ub=b_ub, bounds=[(None, None), (None, None), (0, None)], method="highs",
                  options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10})
    assert res.status == 0
    return res, len(A)


def random_pair(rng):
    V = convex_hull(rng.normal(size=(int(rng.integers(3, 10)), 2)) * rng.uniform(0.3, 2.0, size=2))
    Q = convex_hull(rng.normal(size=(int(rng.integers(3, 10)), 2)) * rng.uniform(0.2, 2.0) + rng.normal(size=2) * 3)
    return V, V.mean(axis=0), Q


def test_beta_matches_highs_on_random_convex_pairs():
    rng = np.random.default_rng(21)
    kinds = set()
    for _ in range(300):
        V, c, Q = random_pair(rng)
        res = scale_factor(V, c, Q)
        ref, _ = lp(V, c, Q)
        assert res.beta == pytest.approx(ref.fun, abs=1e-9 * max(1.0, ref.fun))
        assert np.allclose(res.value, res.beta, atol=1e-8 * max(1.0, res.beta))
        kinds.update(res.kind.tolist())
        kinds.add("overlap" if res.beta < 1 else "apart")
    assert kinds >= {0, 1, "overlap", "apart"}


def test_centre_inside_gives_zero():
    res = scale_factor(RECT, np.zeros(2), rect(-0.2, -3, 0.3, 3))
    assert res.beta == 0.0 and res.kind.tolist() == [CENTRE_INSIDE] and not res.m.any()
    assert lp(RECT, np.zeros(2), rect(-0.2, -3, 0.3, 3))[0].fun == pytest.approx(0.0, abs=1e-12)


def _single_piece_cases(n, seed):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        V, c, Q = random_pair(rng)
        res = scale_factor(V, c, Q)
        # away from kinks: one piece, and the next candidate well above it
        if len(res) == 1 and res.beta > 0.05:
            out.append((V, c, Q, res))
    return out


def test_lp_duals_agree_with_the_obstacle_translation_gradient():
    for V, c, Q, res in _single_piece_cases(100, 3):
        ref, n_robot = lp(V, c, Q)
        N, _ = faces(Q, np.zeros(2))
        dual = N.T @ ref.ineqlin.marginals[n_robot:]  # d beta / d b_ub of the rows n_j . x <= d_j + n_j . o
        assert np.allclose(dual, res.m[0], atol=1e-7 * max(1.0, np.abs(res.m).max()))
        A, _ = faces(V, c)
        assert np.allclose(A.T @ ref.ineqlin.marginals[:n_robot], -res.m[0], atol=1e-7 * max(1.0, np.abs(res.m).max()))


def _beta_at(body, centre_b, pose, Q):
    V, c = place(body, centre_b, pose)
    return scale_factor(V, c, Q).beta


def test_gradients_match_central_differences_away_from_kinks():
    rng = np.random.default_rng(5)
    checked = 0
    for V, c, Q, _ in _single_piece_cases(60, 7):
        pose = np.array([*rng.normal(size=2), rng.uniform(-np.pi, np.pi)])
        body = (V - c) @ rot(0.3)  # any body frame: reference point at the origin, centre off it
        centre_b = np.array([0.1, -0.05])
        body = body + centre_b
        Vw, cw = place(body, centre_b, pose)
        res = scale_factor(Vw, cw, Q)
        if len(res) != 1 or res.beta < 0.05:
            continue
        g_p, g_th, g_o = pose_gradients(res, pose[:2])
        e = 1e-6
        fd = [(_beta_at(body, centre_b, pose + e * d, Q) - _beta_at(body, centre_b, pose - e * d, Q)) / (2 * e)
              for d in np.eye(3)]
        fd_o = [(_beta_at(body, centre_b, pose, Q + e * d) - _beta_at(body, centre_b, pose, Q - e * d)) / (2 * e)
                for d in np.eye(2)]
        scale = max(1.0, abs(res.beta))
        assert np.allclose(fd, [*g_p[0], g_th[0]], atol=1e-6 * scale, rtol=1e-6)
        assert np.allclose(fd_o, g_o[0], atol=1e-6 * scale, rtol=1e-6)
        checked += 1
    assert checked >= 30


def one_sided_theta(Q, e=1e-7):
    b0 = _beta_at(RECT, np.zeros(2), np.zeros(3), Q)
    right = (_beta_at(RECT, np.zeros(2), np.array([0, 0, e]), Q) - b0) / e
    left = (b0 - _beta_at(RECT, np.zeros(2), np.array([0, 0, -e]), Q)) / e
    return right, left


@pytest.mark.parametrize("Q, n_pieces, right, left", [
    (rect(2, 0.2, 3, 1.2), 2, 0.2, 1.0),   # parallel faces: min of an obstacle-vertex and a robot-vertex piece
    (rect(2, 1, 3, 2), 4, 1.0, -4.0),      # corner on corner
])
def test_kinks_give_one_piece_per_side(Q, n_pieces, right, left):
    res = scale_factor(RECT, np.zeros(2), Q)
    assert res.beta == pytest.approx(2.0, abs=1e-12) and len(res) == n_pieces
    _, g_th, g_o = pose_gradients(res, np.zeros(2))
    fd_right, fd_left = one_sided_theta(Q)
    assert fd_right == pytest.approx(right, abs=1e-5) and fd_left == pytest.approx(left, abs=1e-5)
    # each side's one-sided derivative is one active piece's gradient, and every piece is one side's
    assert np.isclose(g_th, fd_right, atol=1e-5).any() and np.isclose(g_th, fd_left, atol=1e-5).any()
    assert (np.isclose(g_th, fd_right, atol=1e-5) | np.isclose(g_th, fd_left, atol=1e-5)).all()
    # translating the obstacle along x (both pieces touch x = 2): the same one-sided rate for all
    e = 1e-7
    fd_o = (_beta_at(RECT, np.zeros(2), np.zeros(3), Q + [e, 0]) - 2.0) / e
    assert np.allclose(g_o[:, 0][np.abs(g_o[:, 0]) > 0.1], fd_o, atol=1e-5)


def authors_case1(theta, robot_A, robot_b0, p_r, index_r, obs_A, obs_b0, p_o, index_obs):
    """numpy port of the authors' gradient_case1 (two robot faces active), their index_obs[:1]."""
    R = rot(theta)
    Ar = robot_A @ R.T
    A = np.vstack([Ar[index_r[0]], Ar[index_r[1]]])
    Ai = np.linalg.pinv(A)
    B = np.array([-robot_b0[index_r[0]], -robot_b0[index_r[1]]]).reshape(-1, 1)
    C = obs_A[index_obs[0]].reshape(1, -1)
    E = (A @ p_r).reshape(-1, 1)
    F = obs_A[index_obs[0]] @ p_o + obs_b0[index_obs[0]]
    Lam, The = C @ Ai @ E - F, C @ Ai @ B
    dRT = np.array([[-math.sin(theta), math.cos(theta)], [-math.cos(theta), -math.sin(theta)]])
    dA = np.vstack([robot_A[index_r[0]], robot_A[index_r[1]]]) @ dRT
    dAi = -Ai @ dA @ Ai
    dE = dA @ p_r.reshape(-1, 1)
    return float(((C @ dAi @ E + C @ Ai @ dE) / The - (Lam / The ** 2) * (C @ dAi @ B))[0, 0])


def authors_case2(theta, robot_A, robot_b0, p_r, index_r, obs_A, obs_b0, p_o, index_obs):
    """numpy port of the authors' gradient_case2 (one robot face, two obstacle faces)."""
    A = np.vstack([obs_A[index_obs[0]], obs_A[index_obs[1]]])
    E = np.array([obs_A[j] @ p_o + obs_b0[j] for j in index_obs[:2]])
    dRT = np.array([[-math.sin(theta), math.cos(theta)], [-math.cos(theta), -math.sin(theta)]])
    return float(robot_A[index_r[0]] @ dRT @ (p_r - np.linalg.pinv(A) @ E) / -robot_b0[index_r[0]])


def test_erratum_numbers():
    """The module docstring's numbers: the authors' single gradient is right on one side of a kink only."""
    A, b0 = faces(RECT, np.zeros(2))
    for Q, x_star, sides in [(rect(2, 0.2, 3, 1.2), None, (0.2, 1.0)), (rect(2, 1, 3, 2), None, (1.0, -4.0))]:
        p_o = Q.mean(axis=0)
        N, d = faces(Q, p_o)
        right, left = one_sided_theta(Q)
        assert (right, left) == pytest.approx(sides, abs=1e-5)
        # robot corner (1, 0.5) scaled to (2, 1): robot faces 0.. (right = 1, top = 2); active obstacle faces there
        corner = np.array([2.0, 1.0])
        idx_obs = np.flatnonzero(np.abs(N @ (corner - p_o) - d) < 1e-4)
        case1 = authors_case1(0.0, A, b0, np.zeros(2), [1, 2], N, d, p_o, idx_obs[:1])
        if Q[0, 1] == 0.2:
            # their LP may return the robot's corner (case 1) or the obstacle's corner (2, 0.2) (case 2)
            case2 = authors_case2(0.0, A, b0, np.zeros(2), [1], N, d, p_o, [0, 3])
            assert case1 == pytest.approx(1.0, abs=1e-12) and case2 == pytest.approx(0.2, abs=1e-12)
            assert abs(case1 - right) == pytest.approx(0.8, abs=1e-5) and abs(case2 - left) == pytest.approx(0.8, abs=1e-5)
        else:
            assert idx_obs.tolist() == [0, 3]  # bottom and left: they take face 0
            assert case1 == pytest.approx(-4.0, abs=1e-12) and right == pytest.approx(1.0, abs=1e-5)
        res = scale_factor(RECT, np.zeros(2), Q)
        _, g_th, _ = pose_gradients(res, np.zeros(2))
        assert set(np.round(g_th, 9).tolist()) == set(sides)


def L_at(pose):
    body = PAPER_L_VERTICES - PAPER_L_VERTICES.mean(axis=0)
    return body @ rot(pose[2]).T + pose[:2]


def test_naive_L_reports_no_contact_while_the_bodies_overlap():
    body = PAPER_L_VERTICES - PAPER_L_VERTICES.mean(axis=0)
    parts = [np.array([0.0, 0.0, 1.5, 0.8]) - np.tile(PAPER_L_VERTICES.mean(axis=0), 2),
             np.array([0.0, 0.0, 0.8, 1.5]) - np.tile(PAPER_L_VERTICES.mean(axis=0), 2)]
    obstacle = rect(1.1, 0.2, 1.4, 0.5) - PAPER_L_VERTICES.mean(axis=0)  # over the tip of the L's lower arm (body frame, pose 0)
    assert shapely.Polygon(body).intersects(shapely.Polygon(obstacle))
    assert shapely.Polygon(body).intersection(shapely.Polygon(obstacle)).area > 0.05
    (naive, c_naive), = robot_pieces(body, parts, "naive")
    assert np.allclose(np.sort(naive, axis=0), np.sort(rect(0, 0, 0.8, 0.8) - PAPER_L_VERTICES.mean(axis=0), axis=0))
    beta_naive = scale_factor(naive, c_naive, obstacle).beta
    assert beta_naive > 1.0  # "no contact"
    # what a direct LP on the L's six edge half-planes gives, about its vertex mean: the same number
    assert lp(body, np.zeros(2), obstacle)[0].fun == pytest.approx(beta_naive, abs=1e-9)
    (hull, c_hull), = robot_pieces(body, parts, "hull")
    assert scale_factor(hull, c_hull, obstacle).beta < 1.0
    assert min(scale_factor(v, c, obstacle).beta for v, c in robot_pieces(body, parts, "parts")) < 1.0


def test_hull_reports_contact_in_the_notch():
    body = PAPER_L_VERTICES - PAPER_L_VERTICES.mean(axis=0)
    notch = rect(1.0, 1.0, 1.3, 1.3) - PAPER_L_VERTICES.mean(axis=0)  # inside the hull, outside the L
    assert not shapely.Polygon(body).intersects(shapely.Polygon(notch))
    (hull, c_hull), = robot_pieces(body, (), "hull")
    assert scale_factor(hull, c_hull, notch).beta < 1.0


def test_polygon_checks():
    with pytest.raises(ScaleOptError, match="convex"):
        check_convex(PAPER_L_VERTICES)
    with pytest.raises(ScaleOptError, match="convex"):
        check_convex(RECT[::-1])
    with pytest.raises(ScaleOptError, match="strictly inside"):
        scale_factor(RECT, [5.0, 0.0], rect(2, 0, 3, 1))
    with pytest.raises(ScaleOptError, match="scale_opt_shape"):
        robot_pieces(RECT, (), "star")
    assert np.allclose(kernel_polygon(RECT), RECT)
    assert SCALE_OPT_SHAPES == CONFIG_SHAPES


@pytest.mark.parametrize("scenario", ["single_integrator", "unicycle"])
@pytest.mark.parametrize("shape", SCALE_OPT_SHAPES)
def test_rows_match_finite_differences_through_the_model(scenario, shape):
    sc = cbf_lab.load_scenario(scenario)
    params = cbf_lab.load_params("paper", sc.dynamics)
    model = sc.dynamics_model(params)
    builder = ScaleOptCBF(model, sc.robot_vertices, tuple(sc.robot_parts), [o.shape for o in sc.obstacles],
                          shape=shape)
    assert builder.beta_min == (1.5 if scenario == "unicycle" else 1.2)
    x = np.array([*(sc.start + [1.0, 1.0]), 0.4][: model.n])
    pos, vel = obstacle_tracks(sc, 1, params.dt)
    rows = builder.rows(x, pos[0], vel[0])
    assert len(rows) >= builder.pairs and np.isfinite(rows.Lgh).all()
    e = 1e-6
    for j in range(model.m):
        u = np.zeros(model.m)
        u[j] = 1.0
        xdot = model.g(x) @ u
        fd = (builder.rows(x + e * xdot, pos[0], vel[0]).h - builder.rows(x - e * xdot, pos[0], vel[0]).h) / (2 * e)
        assert np.allclose(fd, rows.Lgh[:, j], atol=1e-5)
    fd_t = (builder.rows(x, pos[0] + e * vel[0], vel[0]).h - builder.rows(x, pos[0] - e * vel[0], vel[0]).h) / (2 * e)
    assert np.allclose(fd_t, rows.dh_dt, atol=1e-5)


@pytest.mark.parametrize("key, value", [("beta_min", math.nan), ("beta_min", math.inf), ("beta_min", 0.5),
                                        ("beta_min", -1.0), ("scale_opt_shape", "star"), ("cbf", "scale")])
def test_params_refuse_bad_values(key, value):
    params = cbf_lab.load_params("paper", "unicycle")
    with pytest.raises(ScenarioError) as info:
        dataclasses.replace(params, **{key: value})
    message = str(info.value)
    assert "\n" not in message and f"'{key}'" in message


def test_simulate_runs_the_baseline():
    sc = cbf_lab.load_scenario("single_integrator")
    params = dataclasses.replace(cbf_lab.load_params("paper", sc.dynamics), scale_opt_shape="hull", beta_min=1.3)
    rec = cbf_lab.simulate(sc, params, cbf="scale_opt")
    assert rec.params.cbf == "scale_opt" and rec.params.beta_min == 1.3 and len(rec.t) > 10


def test_study_methods_name_the_baseline():
    from cbf_lab.study.methods import Method, method_params

    for shape in SCALE_OPT_SHAPES:
        method = Method.parse(f"scale_opt_{shape}")
        assert method == Method("scale_opt", shape=shape) and method.label == f"scale_opt_{shape}"
        sc = cbf_lab.load_scenario("unicycle")
        p = method_params(sc, cbf_lab.load_params("paper", "unicycle"), method)
        assert (p.cbf, p.scale_opt_shape) == ("scale_opt", shape)
    for bad in (dict(cbf="scale_opt"), dict(cbf="scale_opt", shape="hull", M=24), dict(cbf="exact", shape="hull")):
        with pytest.raises(ValueError):
            Method(**bad)
    with pytest.raises(ValueError, match="scale_opt_<naive|hull|parts>"):
        Method.parse("scale_opt_star")


def test_band_adds_near_active_pieces_above_beta():
    """band > 0: every candidate within the band of beta, each value >= beta; band 0: the active pieces only."""
    robot = np.array([[-1.0, -0.5], [1.0, -0.5], [1.0, 0.5], [-1.0, 0.5]])
    obstacle = np.array([[2.0, 0.3], [3.0, 0.25], [3.0, 1.2], [2.0, 1.2]])
    active = scale_factor(robot, np.zeros(2), obstacle)
    near = scale_factor(robot, np.zeros(2), obstacle, band=0.5)
    assert near.beta == active.beta and len(near) > len(active)
    assert (near.value >= near.beta - 1e-12).all() and (near.value <= near.beta + 0.5 + 1e-12).all()
    assert np.isclose(np.sort(near.value)[0], active.beta)


def test_band_removes_the_s2_hull_collision():
    """S2 hull: the active pieces only collide (chattering); the default band keeps the L clear."""
    sc = cbf_lab.load_scenario("unicycle")
    base = dataclasses.replace(cbf_lab.load_params("paper", sc.dynamics), cbf="scale_opt", scale_opt_shape="hull")
    assert base.scale_opt_band == 0.02
    assert cbf_lab.simulate(sc, dataclasses.replace(base, scale_opt_band=0.0)).collided
    rec = cbf_lab.simulate(sc, base)
    assert not rec.collided and float(np.asarray(rec.clearance).min()) > 0.25


def test_authors_moving_rectangles_one_row_per_obstacle():
    """The authors' unicycle among two moving rectangles (benchmarks/results/scale_opt_authors.md).

    Their code adds one CBF row per obstacle (rows_per_obstacle = 1 in scale_opt_authors.toml): step 0
    is their omega = 1.8 (10 - 1.5) / 16 = 0.95625 rad/s (rectangle 2's row binds) and the run arrives at
    step 136 as theirs. Every tied piece as its own row (rows_per_obstacle = 0): a piece of rectangle 1
    with dbeta/dtheta = -12 binds at omega = 1.8 (6 - 1.5) / 12 = 0.675 rad/s, and the run ends infeasible.
    """
    sc = cbf_lab.load_scenario(SCENARIOS_DIR / "scale_opt" / "unicycle_dynamic.toml")
    params = cbf_lab.load_params("scale_opt_authors", sc.dynamics)
    assert params.rows_per_obstacle == 1
    one = cbf_lab.simulate(sc, params)
    assert np.allclose(one.control[0], [2.0, 0.95625], rtol=0, atol=1e-9)
    assert one.arrived and one.outcome_step == 136 and round(float(one.clearance.min()), 3) == 0.249
    every = cbf_lab.simulate(sc, dataclasses.replace(params, rows_per_obstacle=0))
    assert np.allclose(every.control[0], [2.0, 0.675], rtol=0, atol=1e-9) and every.n_rows[0] == 8
    assert every.loop_outcome == "infeasible" and every.outcome_step == 30
