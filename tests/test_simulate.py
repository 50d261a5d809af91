"""The closed loop: S1 / S2 reproduce claims C1-C3, C6-C8; determinism; records; failures;
and the authors' configuration against the numbers of the authors' own code (docs/reference.md, section 3)."""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib

import numpy as np
import pytest

from cbf_lab.errors import InfeasibleQPError, ScenarioError, StateError
from cbf_lab.params import SCENARIOS_DIR, Params, load_params
from cbf_lab.record import Record
from cbf_lab.scenario import load_scenario, scenario_from_mapping
from cbf_lab.simulation import simulate

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

MODELS = ("single_integrator", "unicycle")
ARRAYS = (
    "t", "state", "pose", "control", "slack", "V_d", "V_theta", "min_h", "clearance",
    "obstacle_position", "obstacle_velocity", "step_time", "n_rows", "max_violation",
    "goal", "robot_vertices", "u_max", "collision_points", "collision_owner",
)


@pytest.fixture(scope="module")
def paper_runs():
    out = {}
    for model in MODELS:
        scenario, params = load_scenario(model), load_params("paper", model)
        out[model] = (scenario, params, simulate(scenario, params))
    return out


@pytest.fixture(scope="module")
def authors_runs():
    return {m: simulate(load_scenario(m), load_params("authors", m)) for m in MODELS}


# ---------------------------------------------------------------- the paper's claims
@pytest.mark.parametrize("model", MODELS)
def test_paper_run_arrives_safely_within_bounds(paper_runs, model):
    scenario, params, rec = paper_runs[model]
    K = rec.state.shape[0]
    n_obs = len(scenario.obstacles)
    # C1 / C6: arrival, within the tolerance of the goal
    assert rec.outcome == "arrived"
    assert rec.outcome_step == K - 1 == rec.steps
    assert np.hypot(*(rec.state[-1, :2] - scenario.goal[:2])) <= params.arrival_tolerance
    assert np.all(np.hypot(*(rec.state[:-1, :2] - scenario.goal[:2]).T) > params.arrival_tolerance)
    assert rec.arrival_time == pytest.approx(rec.steps * params.dt)
    # C2 / C7: the sampled CBF value of every obstacle stays positive, and so does the exact clearance
    assert rec.min_h.shape == (K - 1, n_obs)
    assert np.all(rec.min_h > 0)
    assert rec.clearance.shape == (K, n_obs)
    assert np.all(rec.clearance > 0)
    # The union field is the exact distance outside the robot, and the samples lie on the obstacle's
    # boundary, so the smallest sampled h can never be below the exact clearance.
    assert np.all(rec.min_h >= rec.clearance[:-1] - 1e-9)
    # C3 / C8: controls inside the box
    u_max = np.asarray(params.u_max)
    assert rec.control.shape == (K - 1, 2)
    assert np.all(np.abs(rec.control) <= u_max + 1e-9)
    # Controller time of every step is recorded
    assert rec.step_time.shape == (K - 1,)
    assert np.all(np.isfinite(rec.step_time)) and np.all(rec.step_time > 0)
    assert rec.t.shape == (K,)
    np.testing.assert_allclose(rec.t, np.arange(K) * params.dt, atol=1e-12)


@pytest.mark.parametrize("model", MODELS)
def test_states_follow_forward_euler(paper_runs, model):
    """x_{k+1} = x_k + dt (f + g u_k), with the dynamics written out here by hand."""
    _, params, rec = paper_runs[model]
    x, u = rec.state[:-1], rec.control
    if model == "single_integrator":
        xdot = u
    else:
        xdot = np.column_stack((u[:, 0] * np.cos(x[:, 2]), u[:, 0] * np.sin(x[:, 2]), u[:, 1]))
    np.testing.assert_allclose(rec.state[1:], x + params.dt * xdot, atol=1e-12)


def test_rk4_equals_euler_for_the_single_integrator(paper_runs):
    scenario, params, rec = paper_runs["single_integrator"]
    rk = simulate(scenario, dataclasses.replace(params, integrator="rk4"))
    assert rk.outcome_step == rec.outcome_step
    np.testing.assert_allclose(rk.state, rec.state, atol=1e-9)


@pytest.mark.parametrize("model", MODELS)
def test_deterministic(paper_runs, model):
    scenario, params, rec = paper_runs[model]
    again = simulate(scenario, params)
    for key in ("state", "control", "slack", "min_h", "clearance", "obstacle_position"):
        a, b = getattr(rec, key), getattr(again, key)
        assert a.shape == b.shape and a.dtype == b.dtype
        assert a.tobytes() == b.tobytes(), key
    assert again.outcome == rec.outcome and again.outcome_step == rec.outcome_step


@pytest.mark.parametrize("model", MODELS)
def test_record_round_trip(paper_runs, model, tmp_path):
    _, _, rec = paper_runs[model]
    path = rec.save(tmp_path / f"{model}.npz")
    assert path.exists()
    back = Record.load(path)
    for key in ARRAYS:
        a, b = getattr(rec, key), getattr(back, key)
        assert a.shape == b.shape, key
        np.testing.assert_array_equal(a, b, err_msg=key)
    assert len(back.obstacle_outlines) == len(rec.obstacle_outlines)
    for a, b in zip(rec.obstacle_outlines, back.obstacle_outlines):
        np.testing.assert_array_equal(a, b)
    # The parameters come back as an equal Params (a dict only on disk).
    assert isinstance(back.params, Params) and back.params == rec.params
    for key in ("scenario", "title", "dynamics", "solver", "obstacle_names", "control_names",
                "control_units", "outcome", "outcome_step", "message", "snapshot_times"):
        assert getattr(back, key) == getattr(rec, key), key
    assert back.summary() == rec.summary()
    # A second save of the loaded record gives the same arrays again.
    again = Record.load(back.save(tmp_path / "again.npz"))
    for key in ARRAYS:
        np.testing.assert_array_equal(getattr(again, key), getattr(rec, key), err_msg=key)


def test_stop_rules_are_honoured(paper_runs):
    """S2: A moves at -0.6 m/s from x = 6 and stops once x <= 0.5; B at +0.55 m/s from 4.5, stops at x >= 14."""
    _, params, rec = paper_runs["unicycle"]
    dt = params.dt
    K = rec.state.shape[0]
    ax, bx = rec.obstacle_position[:, 0, 0], rec.obstacle_position[:, 1, 0]
    # A: first k with 6 - 0.06 k <= 0.5 is k = 92 (5.5 / 0.06 = 91.67)
    k_a = math.ceil(5.5 / (0.6 * dt))
    assert k_a == 92 and K > k_a + 5
    np.testing.assert_allclose(ax[: k_a + 1], 6.0 - 0.6 * dt * np.arange(k_a + 1), atol=1e-9)
    assert ax[k_a] <= 0.5 and ax[k_a - 1] > 0.5
    assert np.all(ax[k_a:] == ax[k_a])  # no change at all once stopped
    np.testing.assert_array_equal(rec.obstacle_velocity[k_a:, 0], 0.0)
    np.testing.assert_allclose(rec.obstacle_velocity[:k_a, 0], [[-0.6, 0.0]] * k_a)
    # y never changes
    np.testing.assert_array_equal(rec.obstacle_position[:, 0, 1], 3.5)
    # B: first k with 4.5 + 0.055 k >= 14 is k = 173
    k_b = math.ceil(9.5 / (0.55 * dt))
    assert k_b == 173 and K > k_b + 5
    np.testing.assert_allclose(bx[: k_b + 1], 4.5 + 0.55 * dt * np.arange(k_b + 1), atol=1e-9)
    assert np.all(bx[k_b:] == bx[k_b])


def test_s1_rectangle_moves_at_constant_velocity(paper_runs):
    _, params, rec = paper_runs["single_integrator"]
    K = rec.state.shape[0]
    np.testing.assert_allclose(rec.obstacle_position[:, 1], np.column_stack(
        (np.full(K, 8.5), 10.5 - 0.7 * params.dt * np.arange(K))), atol=1e-9)
    np.testing.assert_array_equal(rec.obstacle_position[:, 0], np.tile([3.0, 3.5], (K, 1)))


def test_timed_out_is_recorded():
    scenario, params = load_scenario("single_integrator"), load_params("paper", "single_integrator")
    rec = simulate(scenario, dataclasses.replace(params, t_max=1.0))
    assert rec.outcome == "timed_out"
    assert rec.steps == 10 and rec.state.shape == (11, 2)
    assert rec.arrival_time is None


def test_scenario_without_obstacles_arrives():
    """No obstacles is a valid scenario (``obstacles`` is optional): the CLF alone drives to the goal."""
    data = copy.deepcopy(tomllib.loads((SCENARIOS_DIR / "single_integrator.toml").read_text()))
    data["obstacles"] = []
    scenario = scenario_from_mapping(data, file="empty.toml")
    assert scenario.obstacles == ()
    rec = simulate(scenario, load_params("paper", "single_integrator"))
    assert rec.outcome == "arrived"
    K = rec.state.shape[0]
    assert rec.min_h.shape == (K - 1, 0) and rec.clearance.shape == (K, 0)
    assert np.all(np.abs(rec.control) <= 2.0 + 1e-9)
    # Free space, R isotropic: wherever the box is not active, u points straight at the goal.
    d = scenario.goal[:2] - rec.state[:-1]
    free = np.all(np.abs(rec.control) < 2.0 - 1e-6, axis=1)
    assert free.sum() >= 10
    cross = d[free, 0] * rec.control[free, 1] - d[free, 1] * rec.control[free, 0]
    along = np.einsum("ij,ij->i", d[free], rec.control[free])
    assert np.all(np.abs(cross) <= 1e-6 * np.abs(along) + 1e-12) and np.all(along > 0)


# ---------------------------------------------------------------- failures
@pytest.mark.parametrize("model", MODELS)
def test_nan_start_is_refused_when_the_scenario_is_built(model):
    # A Scenario checks its values when it is built, so a NaN start never reaches
    # simulate (whose StateError on a non-finite start state stays as a guard).
    scenario = load_scenario(model)
    with pytest.raises(ScenarioError) as info:
        dataclasses.replace(scenario, start=np.array([np.nan, 0.0]))
    assert info.value.key == "start" and "NaN" in str(info.value)


def test_nan_start_heading_is_refused_when_the_scenario_is_built():
    scenario = load_scenario("unicycle")
    with pytest.raises(ScenarioError) as info:
        dataclasses.replace(scenario, start_heading=float("nan"))
    assert info.value.key == "robot.heading" and "NaN" in str(info.value)


def crushing_scenario():
    """A 2 m x 4 m rectangle 0.05 m right of the L's lower arm, coming at 50 m/s: no input can escape."""
    data = copy.deepcopy(tomllib.loads((SCENARIOS_DIR / "single_integrator.toml").read_text()))
    data["name"] = "crush"
    data["obstacles"] = [{"name": "wall", "shape": "rectangle", "center": [1.5 + 0.05 + 1.0, 0.75],
                          "size": [2.0, 4.0], "velocity": [-50.0, 0.0]}]
    return scenario_from_mapping(data, file="crush.toml")


def test_infeasible_is_recorded_by_default():
    scenario = crushing_scenario()
    np.testing.assert_allclose(
        scenario.obstacles[0].position - np.array([1.0, 0.0]), [1.55, 0.75])  # left face at x = 1.55
    rec = simulate(scenario, load_params("paper", "single_integrator"))
    assert rec.outcome == "infeasible"
    assert rec.outcome_step == 0
    assert "infeasible" in rec.message and "step 0" in rec.message
    assert rec.steps == 0 and rec.control.shape == (0, 2) and rec.state.shape == (1, 2)
    assert rec.clearance[0, 0] == pytest.approx(0.05, abs=1e-9)
    assert not rec.summary()["arrived"]


def test_infeasible_raises_when_asked():
    with pytest.raises(InfeasibleQPError) as info:
        simulate(crushing_scenario(), load_params("paper", "single_integrator"), raise_on_failure=True)
    assert info.value.step == 0
    assert info.value.min_h == pytest.approx(0.05, abs=1e-6)  # the nearest sample is on the left face


# ---------------------------------------------------------------- the authors' own numbers
# From the authors' public code with their configuration (docs/reference.md, section 3): an independent
# implementation, so agreement to 2 mm and one step is a genuine reproduction.
AUTHORS = {
    "single_integrator": {"arrival": 155, "min_h": [0.378, 0.668], "min_step": [19, 50]},
    "unicycle": {"arrival": 198, "min_h": [0.192, 0.020], "min_step": [52, 130]},
}


@pytest.mark.parametrize("model", MODELS)
def test_authors_configuration_reproduces_authors_code(authors_runs, model):
    rec, ref = authors_runs[model], AUTHORS[model]
    assert rec.outcome == "arrived"
    assert abs(rec.outcome_step - ref["arrival"]) <= 1
    min_h = rec.min_h.min(axis=0)
    np.testing.assert_allclose(min_h, ref["min_h"], atol=0.002)
    assert np.all(np.abs(np.argmin(rec.min_h, axis=0) - np.array(ref["min_step"])) <= 2)
    # Both inputs reach their bounds (v +-2 m/s and w +-1 rad/s for the unicycle).
    peak = np.abs(rec.control).max(axis=0)
    np.testing.assert_allclose(peak, rec.u_max, atol=1e-6)


def test_authors_exact_circle_h_is_the_exact_clearance(authors_runs):
    """With exact_circles, the circle's h = RC-ESDF(centre) - r is the exact robot-circle distance."""
    rec = authors_runs["single_integrator"]
    np.testing.assert_allclose(rec.min_h[:, 0], rec.clearance[:-1, 0], atol=1e-9)


# ---------------------------------------------------------------- CBF method per scenario and per call
def test_cbf_method_per_scenario_file_and_per_call(tmp_path):
    """A scenario file may set cbf = "exact"; a per-call cbf overrides file and parameters."""
    data = tomllib.loads((SCENARIOS_DIR / "unicycle.toml").read_text())
    params = load_params("paper", "unicycle")
    assert params.cbf == "sampled"
    exact_file = scenario_from_mapping({**data, "cbf": "exact"}, "exact.toml")
    by_file = simulate(exact_file, params)
    by_call = simulate(load_scenario("unicycle"), params, cbf="exact")
    sampled = simulate(exact_file, params, cbf="sampled")
    assert by_file.params.cbf == by_call.params.cbf == "exact"
    assert sampled.params.cbf == "sampled"
    np.testing.assert_array_equal(by_file.state, by_call.state)
    assert by_file.n_rows[0] == 32 and sampled.n_rows[0] == 48  # vertices only vs M = 24 per obstacle
    with pytest.raises(ScenarioError, match="cbf"):
        scenario_from_mapping({**data, "cbf": "exakt"}, "typo.toml")


# ---------------------------------------------------------------- the pieces simulate() composes
@pytest.mark.parametrize("model", MODELS)
def test_simulate_is_its_pieces_composed(paper_runs, model):
    """make_controller + make_cbf + obstacle_tracks + run_loop give the record's states and controls bit for bit."""
    from cbf_lab.simulation import make_cbf, make_controller, obstacle_tracks, run_loop

    scenario, params, rec = paper_runs[model]
    dyn = scenario.dynamics_model(params)
    controller = make_controller(dyn, params)
    assert controller.k == (2 if dyn.n == 3 else 1) and controller.solver == params.solver
    pos, vel = obstacle_tracks(scenario, params.n_steps, params.dt)
    assert pos.shape == vel.shape == (params.n_steps + 1, len(scenario.obstacles), 2)
    for i, obs in enumerate(scenario.obstacles):
        p_i, v_i = obs.trajectory(params.n_steps, params.dt)
        np.testing.assert_array_equal(pos[:, i], p_i)
        np.testing.assert_array_equal(vel[:, i], v_i)
    run = run_loop(dyn, controller, make_cbf(scenario, params, dyn, scenario.robot_shape(params.body_model)),
                   scenario.initial_state(), scenario.goal, pos, vel, params)
    assert (run.outcome, run.outcome_step) == (rec.outcome, rec.outcome_step)
    np.testing.assert_array_equal(np.array(run.states), rec.state)
    np.testing.assert_array_equal(np.array(run.controls), rec.control)
    np.testing.assert_array_equal(np.array(run.min_h), rec.min_h)
    assert len(run.step_time) == len(run.n_rows) == len(run.max_violation) == rec.steps


def test_obstacle_tracks_without_obstacles():
    from cbf_lab.simulation import obstacle_tracks

    scenario = dataclasses.replace(load_scenario("single_integrator"), obstacles=())
    pos, vel = obstacle_tracks(scenario, 5, 0.1)
    assert pos.shape == vel.shape == (6, 0, 2)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_run_loop_refuses_a_non_finite_start(paper_runs, bad):
    from cbf_lab.simulation import make_cbf, make_controller, obstacle_tracks, run_loop

    scenario, params, _ = paper_runs["unicycle"]
    dyn = scenario.dynamics_model(params)
    pos, vel = obstacle_tracks(scenario, params.n_steps, params.dt)
    x0 = scenario.initial_state().copy()
    x0[2] = bad
    with pytest.raises(StateError, match="start state is not finite"):
        run_loop(dyn, make_controller(dyn, params), make_cbf(scenario, params, dyn, scenario.robot_shape("union")),
                 x0, scenario.goal, pos, vel, params)
