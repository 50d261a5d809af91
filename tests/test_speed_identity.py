"""The faster controller, rows and clearance give the trajectories of before.

The reference is ``tests/data/speed_reference.npz``, written by
``tests/data/make_speed_reference.py`` from main before the speed work (the commit is stored
in the file). Each case is replayed here with the current code and compared array by array, to
``REFERENCE_ATOL`` (1 nm: the reference was written on another CPU; see ``tests/tolerances.py``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

DATA = Path(__file__).parent / "data"
sys.path.insert(0, str(DATA))
from make_speed_reference import ARRAYS, CASES, run  # noqa: E402
from tolerances import CROSS_PATH_ATOL, CROSS_PATH_RTOL, REFERENCE_ATOL  # noqa: E402

REFERENCE = np.load(DATA / "speed_reference.npz", allow_pickle=False)
META = json.loads(str(REFERENCE["meta"]))

#: The exact clearance of an overlap was sampled every 1 mm before (within 0.5 mm of the
#: deepest point); it is exact now, so a negative clearance may differ by up to this.
DEPTH_TOL = 5e-4


def test_reference_names_its_commit():
    assert len(META["commit"]) == 40
    assert set(META["cases"]) == {name for name, *_ in CASES}


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_trajectory_identical_to_before(case):
    name, scenario, params_name, cbf = case
    rec = run(scenario, params_name, cbf)
    want = META["cases"][name]
    # Recorded before the collision verdict: the reference holds how the loop ended.
    if want["outcome"] == "timed_out" and rec.loop_outcome == "deadlocked":
        # Recorded before the deadlock detector, which names such a stall by the step it
        # began; the run itself still goes on to the horizon, as then.
        assert rec.steps == want["outcome_step"] and 0 < rec.loop_step <= rec.steps
    else:
        assert rec.loop_outcome == want["outcome"]
        assert rec.loop_step == want["outcome_step"]
    for key in ARRAYS:
        ref = REFERENCE[f"{name}/{key}"]
        got = getattr(rec, key)
        assert got.shape == ref.shape, key
        if key == "clearance":
            overlap = ref < 0
            np.testing.assert_allclose(got[~overlap], ref[~overlap], rtol=0, atol=REFERENCE_ATOL, err_msg=key)
            assert np.all(got[overlap] < 0), "an overlap must stay an overlap"
            np.testing.assert_allclose(got[overlap], ref[overlap], rtol=0, atol=DEPTH_TOL, err_msg=key)
        else:
            np.testing.assert_allclose(got, ref, rtol=0, atol=REFERENCE_ATOL, equal_nan=True, err_msg=key)


def _random_states(model_name: str, n: int, rng: np.random.Generator) -> np.ndarray:
    xy = rng.uniform(-1.0, 13.0, size=(n, 2))
    if model_name == "single_integrator":
        return xy
    return np.column_stack((xy, rng.uniform(-np.pi, np.pi, n)))


@pytest.mark.parametrize("key", ["single_integrator", "unicycle"])
@pytest.mark.parametrize("dh_dt", [True, False])
def test_fused_box_rows_equal_the_general_rows_bit_for_bit(key, dh_dt):
    """BoxUnionRows against point_rows (Union.sdf + pose_partials + lie_g_h) at random states."""
    import dataclasses

    from cbf_lab import load_params, load_scenario
    from cbf_lab.barriers.cbf import BoxUnionRows, point_rows
    from cbf_lab.simulation import make_cbf

    scenario = load_scenario(key)
    params = dataclasses.replace(load_params("paper", scenario.dynamics), dh_dt=dh_dt, margin=0.05)
    model = scenario.dynamics_model(params)
    cbf = make_cbf(scenario, params, model, scenario.robot_shape("union"))
    assert isinstance(cbf._boxes, BoxUnionRows)  # the paper's L takes the fused path
    rng = np.random.default_rng(12)
    n_obs = len(scenario.obstacles)
    for x in _random_states(key, 200, rng):
        positions = rng.uniform(0.0, 12.0, size=(n_obs, 2))
        velocities = rng.uniform(-1.0, 1.0, size=(n_obs, 2))
        got = cbf.rows(x, positions, velocities)
        ref = point_rows(model, cbf.robot, x, cbf.local + positions[cbf.owner], velocities[cbf.owner], cbf.owner,
                         cbf.offset, dh_dt)
        for name in ("h", "Lfh", "Lgh", "dh_dt", "obstacle"):
            assert np.array_equal(getattr(got, name), getattr(ref, name)), name


def test_points_inside_the_robot_and_on_ties_take_the_same_gradient():
    """Points inside either rectangle, in their overlap and on the diagonal ties of the box field."""
    from cbf_lab.barriers.cbf import BoxUnionRows, point_rows
    from cbf_lab.dynamics import Unicycle
    from cbf_lab.geometry.shapes import Rectangle, Union

    robot = Union([Rectangle.from_bounds(0.0, 0.0, 1.5, 0.8), Rectangle.from_bounds(0.0, 0.0, 0.8, 1.5)])
    model = Unicycle(u_max=(2.0, 1.0))
    local = np.array([[0.4, 0.4], [0.75, 0.4], [0.4, 0.75], [1.2, 0.4], [0.4, 1.2], [0.0, 0.0], [1.5, 0.8],
                      [0.8, 0.8], [-0.3, -0.3], [2.0, 2.0], [0.75, 0.75], [1.1, 0.3]])
    owner = np.zeros(len(local), dtype=int)
    kernel = BoxUnionRows.for_robot(model, robot, local, owner, np.zeros(len(local)))
    x = np.array([0.0, 0.0, 0.0])
    got = kernel.rows(x, np.zeros((1, 2)), np.array([[0.3, -0.2]]))
    ref = point_rows(model, robot, x, local, np.tile([0.3, -0.2], (len(local), 1)), owner)
    for name in ("h", "Lgh", "dh_dt"):
        assert np.array_equal(getattr(got, name), getattr(ref, name)), name
    assert (got.h < 0).sum() >= 5  # the inside cases are really inside


def test_direct_daqp_call_equals_the_qpsolvers_call():
    """The controller's own daqp call and qpsolvers' daqp wrapper on the same QP: the same point, bit for bit."""
    import qpsolvers

    from cbf_lab import load_params, load_scenario
    from cbf_lab.simulation import make_cbf

    scenario = load_scenario("unicycle")
    params = load_params("paper", "unicycle")
    model = scenario.dynamics_model(params)
    from cbf_lab.controller import CLFCBFQP

    ctrl = CLFCBFQP(model, params.R, params.slack_weight, params.gamma_d, params.gamma_theta, params.alpha)
    cbf = make_cbf(scenario, params, model, scenario.robot_shape("union"))
    tracks = [o.trajectory(params.n_steps, params.dt) for o in scenario.obstacles]
    for k, x in enumerate(REFERENCE["S2_paper/state"][:-1]):  # the states of the paper run
        positions = np.array([t[0][k] for t in tracks])
        velocities = np.array([t[1][k] for t in tracks])
        rows = cbf.rows(x, positions, velocities)
        sol = ctrl.solve(x, scenario.goal, rows)
        G_clf, h_clf, _ = ctrl.clf_rows(x, scenario.goal)
        G = np.zeros((len(h_clf) + len(rows), 4))
        G[: len(h_clf)] = G_clf
        G[len(h_clf):, :2] = -rows.Lgh
        h = np.concatenate((h_clf, rows.Lfh + rows.dh_dt + params.alpha * rows.h))
        packed = ctrl.qp(x, scenario.goal, rows)  # the public view of solve()'s packing
        # Two code paths build the same matrices: equal to rounding (the CLF row's products may
        # take another BLAS kernel on another CPU: -1.2e-16 against -2.2e-16 for a zero entry).
        for got, want in zip(packed, (ctrl.P, ctrl.q, G, h, ctrl.lb, ctrl.ub)):
            np.testing.assert_allclose(got, want, rtol=CROSS_PATH_RTOL, atol=CROSS_PATH_ATOL)
        # The same arrays through qpsolvers' wrapper: the same solver on the same input, bit for bit.
        P, q, G_p, h_p, lb, ub = packed
        ref = qpsolvers.solve_problem(qpsolvers.Problem(P, q, G_p, h_p, lb=lb, ub=ub), solver="daqp")
        assert ref.found
        assert np.array_equal(np.concatenate((sol.u, sol.delta)), ref.x)


def test_import_cbf_lab_loads_no_heavy_dependency():
    """``import cbf_lab`` leaves scipy, qpsolvers, matplotlib and shapely for their first use."""
    import subprocess

    code = ("import sys, cbf_lab\n"
            "heavy = ('scipy', 'scipy.sparse', 'qpsolvers', 'matplotlib', 'shapely')\n"
            "print(sorted(m for m in heavy if m in sys.modules and type(sys.modules[m]).__name__ != '_LazyModule'))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]"
    # and they still work when used
    code = "import cbf_lab\nfrom cbf_lab.geometry.shapes import Circle\nprint(Circle(1.0).to_shapely().geom_type)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "Polygon"


def test_lazy_import_refuses_a_missing_module():
    from cbf_lab.lazy import lazy_import

    with pytest.raises(ModuleNotFoundError, match="no_such_module_cbf"):
        lazy_import("no_such_module_cbf")


def test_constant_velocity_track_equals_the_step_by_step_sum():
    """MovingObstacle.trajectory's cumsum path against the recurrence p_{k+1} = p_k + v dt + a dt^2 / 2."""
    from cbf_lab.dynamics import MovingObstacle
    from cbf_lab.geometry.shapes import Circle

    from cbf_lab.dynamics import StopRule

    rng = np.random.default_rng(5)
    rules = [None, StopRule(0, "<=", 0.5), StopRule(1, ">=", 2.0), StopRule(0, ">=", -50.0)]
    stopped = 0
    for i in range(80):
        obs = MovingObstacle(Circle(0.5), rng.uniform(-5, 5, 2), rng.uniform(-1, 1, 2), stop=rules[i % 4])
        positions, velocities = obs.trajectory(250, 0.1)
        p, v, ref, ref_v = obs.position.copy(), obs.velocity.copy(), [], []
        halted = obs.stop is not None and obs.stop.reached(p)
        if halted:
            v = np.zeros(2)
        for _ in range(251):  # the loop of MovingObstacle.trajectory with a = 0
            ref.append(p)
            ref_v.append(v)
            p = p + v * 0.1 + 0.5 * np.zeros(2) * 0.1 * 0.1
            if not halted and obs.stop is not None and obs.stop.reached(p):
                halted, v = True, np.zeros(2)
        stopped += halted
        assert np.array_equal(positions, np.array(ref)), i
        assert np.array_equal(velocities, np.array(ref_v)), i
    assert 10 < stopped < 80  # stop rules were reached, and not all


def test_cli_simulate_no_figures_writes_the_record_only(tmp_path):
    """``python -m cbf_lab simulate ... --no-figures``: the record, no figure, matplotlib never imported."""
    import subprocess

    from cbf_lab.params import SCENARIOS_DIR

    code = ("import sys\nfrom cbf_lab.cli import main\n"
            f"status = main(['simulate', {str(SCENARIOS_DIR / 'unicycle.toml')!r}, '--out', {str(tmp_path)!r}, "
            "'--no-figures'])\n"
            "print(status, 'matplotlib' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip().splitlines()[-1] == "0 False"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["unicycle.npz"]


def _kernels():
    """The fused kernel of the paper's L on both robots, with equal blocks of points and without."""
    from cbf_lab.barriers.cbf import BoxUnionRows
    from cbf_lab.dynamics import SingleIntegrator, Unicycle
    from cbf_lab.geometry.shapes import Rectangle, Union

    robot = Union([Rectangle.from_bounds(0.0, 0.0, 1.5, 0.8), Rectangle.from_bounds(0.0, 0.0, 0.8, 1.5)])
    rng = np.random.default_rng(5)
    blocks = np.repeat(np.arange(3), 8)  # 8 points on each of 3 obstacles
    uneven = np.array([0, 0, 0, 1, 1, 2, 2, 2, 2, 2, 0, 1])  # neither equal nor contiguous
    for model in (SingleIntegrator(u_max=(2.0, 2.0)), Unicycle(u_max=(2.0, 1.0))):
        for owner in (blocks, uneven):
            for dh_dt in (True, False):
                local = rng.uniform(-0.6, 0.6, size=(len(owner), 2))
                offset = rng.uniform(0.0, 0.1, size=len(owner))
                yield model, BoxUnionRows.for_robot(model, robot, local, owner, offset, dh_dt)


def test_rows_on_a_track_equal_rows_step_by_step_bit_for_bit():
    """BoxUnionRows.on_track (points and velocities precomputed) against rows() at every step,
    with obstacles passing through the robot (inside points take the slow path)."""
    rng = np.random.default_rng(8)
    for model, kernel in _kernels():
        T = 40
        start = rng.uniform(-1.0, 3.0, size=(3, 2))
        vel = np.broadcast_to(rng.uniform(-1.0, 1.0, size=(3, 2)), (T, 3, 2)).copy()
        pos = start + np.cumsum(vel, axis=0) * 0.1
        rows_at = kernel.on_track(pos, vel)
        inside = 0
        for k in range(T):
            x = np.array([0.4, 0.3, rng.uniform(-np.pi, np.pi)])[: model.n]
            got, ref = rows_at(k, x), kernel.rows(x, pos[k], vel[k])
            inside += int((ref.h < 0).any())
            for name in ("h", "Lfh", "Lgh", "dh_dt", "obstacle"):
                assert np.array_equal(getattr(got, name), getattr(ref, name)), (name, k)
        assert inside > 0  # the slow path was taken too


def test_box_rows_without_equal_blocks_equal_the_general_rows_bit_for_bit():
    """Owners that are neither equal blocks nor contiguous take the gather path: same rows as point_rows."""
    from cbf_lab.barriers.cbf import point_rows

    rng = np.random.default_rng(9)
    for model, kernel in _kernels():
        for _ in range(30):
            x = np.concatenate((rng.uniform(-1.0, 2.0, 2), rng.uniform(-np.pi, np.pi, 1)))[: model.n]
            pos, vel = rng.uniform(-1.0, 2.0, size=(3, 2)), rng.uniform(-1.0, 1.0, size=(3, 2))
            got = kernel.rows(x, pos, vel)
            ref = point_rows(model, kernel_robot(), x, kernel.local + pos[kernel.owner], vel[kernel.owner],
                             kernel.owner, kernel.offset, kernel.include_dh_dt)
            for name in ("h", "Lfh", "Lgh", "dh_dt", "obstacle"):
                assert np.array_equal(getattr(got, name), getattr(ref, name)), name


def kernel_robot():
    from cbf_lab.geometry.shapes import Rectangle, Union

    return Union([Rectangle.from_bounds(0.0, 0.0, 1.5, 0.8), Rectangle.from_bounds(0.0, 0.0, 0.8, 1.5)])


@pytest.mark.parametrize("case", ["blocks", "unsorted", "varying", "empty", "nan"])
def test_min_per_obstacle_of_all_steps_equals_the_per_step_method(case):
    from cbf_lab.barriers.cbf import CBFRows, min_per_obstacle_steps

    rng = np.random.default_rng(4)
    n_obs, K = 4, 25
    owner = np.repeat(np.arange(3), 5)  # obstacle 3 has no rows: inf
    if case == "unsorted":
        owner = rng.permutation(owner)
    steps = []
    for _ in range(0 if case == "empty" else K):
        o = owner if case != "varying" else rng.integers(0, n_obs, size=rng.integers(1, 9))
        h = rng.normal(size=o.size)
        if case == "nan":
            h[rng.integers(o.size)] = np.nan
        steps.append((h, o))
    got = min_per_obstacle_steps(steps, n_obs)
    assert got.shape == (len(steps), n_obs)
    for k, (h, o) in enumerate(steps):
        with np.errstate(invalid="ignore"):
            want = CBFRows(h, h, np.zeros((h.size, 2)), h, o).min_per_obstacle(n_obs)
        np.testing.assert_array_equal(got[k], want)
    if case == "nan":
        assert np.isnan(got).any()


def test_euler_on_floats_equals_the_array_expression_bit_for_bit():
    """SingleIntegrator / Unicycle step x + dt xdot(x, u) on Python floats: the same numbers as the arrays."""
    from cbf_lab.dynamics import SingleIntegrator, Unicycle

    rng = np.random.default_rng(21)
    for model in (SingleIntegrator(u_max=(2.0, 2.0)), Unicycle(u_max=(2.0, 1.0))):
        for _ in range(500):
            x = rng.normal(size=model.n) * 10.0
            u = rng.uniform(-2.0, 2.0, size=model.m)
            dt = float(rng.choice([0.1, 0.05, 0.013]))
            assert np.array_equal(model.step(x, u, dt), x + dt * model.xdot(x, u))
            assert np.array_equal(model.step(x, list(u), dt), x + dt * model.xdot(x, u))


def test_rows_on_a_long_track_of_many_points_are_built_step_by_step(monkeypatch):
    """Above TRACK_PRECOMPUTE_MAX the track closure builds the rows per step: the same rows."""
    from cbf_lab.barriers import cbf as cbf_module

    rng = np.random.default_rng(3)
    model, kernel = next(iter(_kernels()))
    T = 12
    pos = rng.uniform(-1.0, 3.0, size=(T, 3, 2))
    vel = rng.uniform(-1.0, 1.0, size=(T, 3, 2))
    tables = kernel.on_track(pos, vel)
    monkeypatch.setattr(cbf_module, "TRACK_PRECOMPUTE_MAX", 0)
    steps = kernel.on_track(pos, vel)
    for k in range(T):
        x = np.array([0.4, 0.3, 0.1])[: model.n]
        a, b = tables(k, x), steps(k, x)
        for name in ("h", "Lfh", "Lgh", "dh_dt", "obstacle"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
