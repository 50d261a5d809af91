"""Your own robot, obstacles and dynamics (the dynamics protocol, cbf_lab.models,
obstacles that follow a function of time, make_scenario, docs/own_model.md)."""

from __future__ import annotations

import dataclasses
import pickle
import re
import sys
import types
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from cbf_lab import (
    DoubleIntegrator, LookAheadUnicycle, ModelError, RelativeDegreeError, RobotModel, ScenarioError, Unicycle,
    check_model, circle_obstacle, load_params, load_scenario, make_scenario, rectangle_obstacle, simulate,
)
from cbf_lab.barriers.cbf import SampledCBF
from cbf_lab.barriers.clf import V_d
from cbf_lab.dynamics import MovingObstacle
from cbf_lab.errors import RecordError
from cbf_lab.record import Record
from cbf_lab.simulation import make_cbf, obstacle_tracks

pytestmark = pytest.mark.numbers

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def s1():
    return load_scenario("single_integrator")


@pytest.fixture(scope="module")
def lookahead_run(s1):
    """S1's geometry, the robot replaced by the look-ahead unicycle (exact CBF, start heading -0.5)."""
    scenario = dataclasses.replace(s1, start_heading=-0.5)
    model = LookAheadUnicycle(u_max=(2.0, 1.0), lookahead=1.0)
    return scenario, model, simulate(scenario, load_params("paper", "unicycle"), cbf="exact", dynamics=model)


def test_lookahead_unicycle_arrives_safely_on_s1(lookahead_run, tmp_path) -> None:
    scenario, model, rec = lookahead_run
    assert rec.outcome == "arrived" and not rec.collided
    assert rec.clearance.min() > 0.0
    assert rec.dynamics == "lookahead_unicycle" and rec.model["n"] == 3 and rec.model["m"] == 2
    assert rec.model["control_names"] == ["v", "omega"] and rec.model["class"] == "cbf_lab.models:LookAheadUnicycle"
    rec.validate()
    # The pose is the look-ahead point, l ahead of the axle state; it starts at the scenario's reference point.
    np.testing.assert_allclose(rec.pose[0], [*scenario.start, -0.5], atol=1e-12)
    ahead = rec.state[:, :2] + 1.0 * np.column_stack((np.cos(rec.state[:, 2]), np.sin(rec.state[:, 2])))
    np.testing.assert_allclose(rec.pose[:, :2], ahead, atol=1e-12)
    assert np.hypot(*(rec.pose[-1, :2] - scenario.goal)) <= rec.params.arrival_tolerance
    assert np.all(np.abs(rec.control) <= np.array(model.u_max) + 1e-9)
    summary = rec.summary()
    assert summary["outcome"] == "arrived" and summary["bounds_respected"] and summary["non_finite"] is None
    back = Record.load(rec.save(tmp_path / "la"))
    assert back.model == rec.model and back.dynamics == rec.dynamics
    assert np.array_equal(back.state, rec.state) and np.array_equal(back.clearance, rec.clearance)


def test_figures_of_a_user_model(lookahead_run) -> None:
    pytest.importorskip("matplotlib")
    from cbf_lab.output.plotting import fig_cbf_controls, fig_snapshots

    import matplotlib.pyplot as plt

    _, _, rec = lookahead_run
    fig = fig_snapshots(rec)
    assert len([ax for ax in fig.axes if ax.get_visible()]) == len(rec.snapshot_times)
    fig2 = fig_cbf_controls(rec)
    assert "control (m/s, rad/s)" == fig2.axes[1].get_ylabel()
    plt.close(fig)
    plt.close(fig2)


def test_lookahead_rows_match_finite_differences(s1) -> None:
    """L_g h u of every row and L_g V_d u against the change of h and V_d along the dynamics."""
    model = LookAheadUnicycle(u_max=(2.0, 1.0), lookahead=0.4)
    params = load_params("paper", "unicycle")
    cbf = make_cbf(s1, params, model, s1.robot_shape("union"))
    assert isinstance(cbf, SampledCBF) and cbf._boxes is None  # the general path, not the paper robots' kernel
    pos, vel = obstacle_tracks(s1, 1, 0.1)
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = np.array([rng.uniform(1, 5), rng.uniform(0, 4), rng.uniform(-3, 3)])
        u = rng.uniform(-1, 1, 2)
        eps = 1e-6
        x2 = x + eps * model.xdot(x, u)
        rows, rows2 = cbf.rows(x, pos[0], vel[0] * 0), cbf.rows(x2, pos[0], vel[0] * 0)
        np.testing.assert_allclose((rows2.h - rows.h) / eps, rows.Lgh @ u, atol=1e-5)
        goal = np.array([12.0, 10.0])
        V, _, LgV = V_d(model, x, goal)
        np.testing.assert_allclose((V_d(model, x2, goal)[0] - V) / eps, LgV @ u, rtol=1e-5, atol=1e-5)


def test_paper_models_keep_their_path_and_numbers(s1) -> None:
    """A paper model given as dynamics= takes the fused kernel and gives the scenario's own run bit for bit."""
    uni = load_scenario("unicycle")
    params = load_params("paper", "unicycle")
    model = uni.dynamics_model(params)
    assert make_cbf(uni, params, model, uni.robot_shape("union"))._boxes is not None
    own = simulate(uni, params)
    given = simulate(uni, params, dynamics=Unicycle(u_max=params.u_max))
    assert np.array_equal(own.state, given.state) and np.array_equal(own.control, given.control)
    assert own.model == {} and given.outcome == own.outcome


def test_relative_degree_two_is_refused(s1) -> None:
    model = DoubleIntegrator(u_max=(1.0, 1.0))
    with pytest.raises(RelativeDegreeError, match=r"relative degree 2.*higher-order CBF \(HOCBF"):
        simulate(s1, load_params("paper", "single_integrator"), dynamics=model)
    with pytest.raises(RelativeDegreeError, match="L_g h = 0"):
        check_model(model, np.array([0.0, 0.0, 1.0, 0.0]))
    check_model(model)  # its declarations are fine: only the rows are impossible


@dataclasses.dataclass(frozen=True)
class _WrongJacobian(LookAheadUnicycle):
    name: ClassVar[str] = "wrong_jacobian"

    def pose_jacobian(self, x):
        J = super().pose_jacobian(x)
        J[0, 2] = -J[0, 2]  # the sign of -l sin(theta) lost
        return J

    def lie_g_h(self, x, dh_dp, dh_dtheta):
        return RobotModel.lie_g_h(self, x, dh_dp, dh_dtheta)


@dataclasses.dataclass(frozen=True)
class _NoPose(RobotModel):
    name: ClassVar[str] = "no_pose"
    n: ClassVar[int] = 4
    m: ClassVar[int] = 2
    control_names: ClassVar[tuple] = ("a", "b")
    control_units: ClassVar[tuple] = ("m/s", "m/s")
    state_is_pose: ClassVar[bool] = False

    def g(self, x):
        return np.eye(4, 2)


@dataclasses.dataclass(frozen=True)
class _ThreeInputs(RobotModel):
    name: ClassVar[str] = "three_inputs"
    n: ClassVar[int] = 3
    m: ClassVar[int] = 3
    control_names: ClassVar[tuple] = ("v_x", "v_y", "omega")
    control_units: ClassVar[tuple] = ("m/s", "m/s", "rad/s")
    heading_clf: ClassVar[bool] = False

    def g(self, x):
        return np.eye(3)


def test_bad_models_get_errors_that_say_what_is_wrong(s1) -> None:
    params = load_params("paper", "unicycle")
    with pytest.raises(ModelError, match=r"pose_jacobian\(x\)\[0, 2\].*finite difference"):
        simulate(s1, params, dynamics=_WrongJacobian(u_max=(2.0, 1.0)))
    with pytest.raises(ModelError, match=r"does not define state_from_pose.*define pose\(x\), pose_jacobian"):
        simulate(s1, params, dynamics=_NoPose(u_max=(1.0, 1.0)))
    with pytest.raises(ModelError, match=r"RobotModel.*lacks .*pose_jacobian"):
        simulate(s1, params, dynamics=types.SimpleNamespace(name="x", n=3, m=2, g=lambda x: np.eye(3, 2)))
    with pytest.raises(ModelError, match="no R of its own"):
        simulate(s1, params, dynamics=_ThreeInputs(u_max=(1.0, 1.0, 1.0)))
    with pytest.raises(ModelError, match="u_max must be 3 positive"):
        _ThreeInputs(u_max=(1.0, 1.0))
    with pytest.raises(ModelError, match="escape 'tangent'"):
        simulate(s1, params, escape="tangent", dynamics=LookAheadUnicycle(u_max=(2.0, 1.0)))


def _down(t):
    """S1's rectangle as a function of time: its centre at (8.5, 10.5), moving at (0, -0.7) m/s."""
    t = np.asarray(t, dtype=float)
    return np.column_stack((np.full(t.shape, 8.5), 10.5 - 0.7 * t)), np.column_stack((np.zeros(t.shape), np.full(t.shape, -0.7)))


def test_a_motion_obstacle_runs_as_its_constant_velocity_twin(s1) -> None:
    params = load_params("paper", "single_integrator")
    rect = s1.obstacles[1]
    follower = MovingObstacle.following(rect.shape, _down, "rectangle")
    assert np.array_equal(follower.position, rect.position) and not follower.is_static
    twin = dataclasses.replace(s1, obstacles=(s1.obstacles[0], follower))
    a, b = simulate(s1, params), simulate(twin, params)
    assert a.outcome == b.outcome == "arrived" and a.outcome_step == b.outcome_step
    np.testing.assert_allclose(b.obstacle_position, a.obstacle_position, atol=1e-12)
    np.testing.assert_allclose(b.state, a.state, atol=1e-9)
    # The fused kernel's precomputed track gives the step-by-step rows bit for bit.
    model = twin.dynamics_model(params)
    cbf = make_cbf(twin, params, model, twin.robot_shape("union"))
    pos, vel = obstacle_tracks(twin, 30, params.dt)
    rows_at = cbf.on_track(pos, vel)
    for k in (0, 7, 30):
        x = b.state[min(k, len(b.state) - 1)]
        r1, r2 = rows_at(k, x), cbf.rows(x, pos[k], vel[k])
        assert np.array_equal(r1.h, r2.h) and np.array_equal(r1.dh_dt, r2.dh_dt)


def _weave(t):
    t = np.asarray(t, dtype=float)
    return (np.column_stack((6.0 - 0.5 * t, 4.0 + np.sin(0.5 * t))),
            np.column_stack((np.full(t.shape, -0.5), 0.5 * np.cos(0.5 * t))))


def test_dh_dt_of_a_motion_obstacle_is_the_time_derivative_of_h(s1) -> None:
    obs = rectangle_obstacle((6.0, 4.0), (1.0, 0.6), motion=_weave)
    scenario = dataclasses.replace(s1, obstacles=(obs,))
    params = load_params("paper", "unicycle")
    model = LookAheadUnicycle(u_max=(2.0, 1.0))
    cbf = make_cbf(scenario, params, model, scenario.robot_shape("union"))
    x, t, eps = np.array([3.0, 3.0, 0.4]), 2.0, 1e-6
    (p0, p1), (v0, _) = obs.motion_at([t, t + eps])[0], obs.motion_at([t, t + eps])[1]
    rows, later = cbf.rows(x, p0[None], v0[None]), cbf.rows(x, p1[None], v0[None])
    assert np.any(np.abs(rows.dh_dt) > 0.05)
    np.testing.assert_allclose((later.h - rows.h) / eps, rows.dh_dt, atol=1e-5)


def test_a_motion_whose_velocity_is_not_its_derivative_is_refused(s1) -> None:
    def lying(t):
        p, v = _weave(t)
        return p, 0.5 * v

    scenario = dataclasses.replace(s1, obstacles=(rectangle_obstacle((6.0, 4.0), (1.0, 0.6), motion=lying),))
    with pytest.raises(ScenarioError, match="velocity must be the derivative of the position"):
        simulate(scenario, load_params("paper", "single_integrator"))
    with pytest.raises(ScenarioError, match=r"np.column_stack"):
        MovingObstacle.following(s1.obstacles[0].shape, lambda t: (np.vstack((t, t)), np.vstack((t, t))))
    with pytest.raises(ScenarioError, match="starts at"):
        circle_obstacle((0.0, 0.0), 0.5, motion=_weave)


def test_make_scenario_is_checked_like_a_file(s1) -> None:
    parts = [(0.0, 0.0, 1.5, 0.8), (0.0, 0.0, 0.8, 1.5)]
    made = make_scenario("l", goal=(12.0, 10.0), robot_parts=parts, obstacles=[circle_obstacle((3.0, 3.5), 0.85)])
    from cbf_lab.geometry.shapes import Polygon

    assert Polygon(made.robot_vertices).area == pytest.approx(Polygon(s1.robot_vertices).area, abs=1e-12)
    assert len(made.robot_parts) == 2 and made.obstacles[0].name == "circle"
    with pytest.raises(ScenarioError, match="starts overlapping the robot"):
        make_scenario("l", goal=(12.0, 10.0), robot_parts=parts, obstacles=[circle_obstacle((1.0, 1.0), 0.5)])
    with pytest.raises(ScenarioError, match="inside the static obstacle"):
        make_scenario("l", goal=(3.0, 3.5), robot_parts=parts, obstacles=[circle_obstacle((3.0, 3.5), 0.85)])
    with pytest.raises(ScenarioError, match="union of the parts is not one polygon"):
        make_scenario("l", goal=(12.0, 10.0), robot_parts=[(0, 0, 1, 1), (3, 3, 4, 4)])


def test_records_of_user_models_validate_and_bad_ones_are_refused(lookahead_run) -> None:
    _, _, rec = lookahead_run
    with pytest.raises(RecordError, match="does not match the record's dynamics"):
        dataclasses.replace(rec, model={**rec.model, "name": "other"}).validate()
    with pytest.raises(RecordError, match="no model description"):
        dataclasses.replace(rec, model={}).validate()
    with pytest.raises(RecordError, match="has keys"):
        dataclasses.replace(rec, model={"name": rec.dynamics}).validate()
    with pytest.raises(RecordError, match=r"array 'state' has shape \(\d+, 3\); expected \(\d+, 4\)"):
        dataclasses.replace(rec, model={**rec.model, "n": 4}).validate()


def test_models_pickle(lookahead_run) -> None:
    scenario, model, rec = lookahead_run
    back = pickle.loads(pickle.dumps(model))
    assert back == model
    again = simulate(scenario, load_params("paper", "unicycle"), cbf="exact", dynamics=back)
    assert np.array_equal(again.state, rec.state)  # deterministic, whatever process runs it


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.MULTILINE | re.DOTALL)


def test_the_docs_page_runs_as_written(capsys) -> None:
    pytest.importorskip("matplotlib")
    pytest.importorskip("ipywidgets")  # the page's explorer panel
    import matplotlib.pyplot as plt

    blocks = _python_blocks((ROOT / "docs" / "own_model.md").read_text(encoding="utf-8"))
    assert len(blocks) == 5
    module = types.ModuleType("own_model_page")
    sys.modules[module.__name__] = module  # dataclasses look the module up
    try:
        for block in blocks:
            exec(compile(block, "docs/own_model.md", "exec"), module.__dict__)
    finally:
        del sys.modules[module.__name__]
        plt.close("all")
    out = capsys.readouterr().out.splitlines()
    assert out[:3] == ["omni arrived", "3 ['v_x', 'v_y', 'omega']", "True"]
    assert out[3] == "arrived False"
    assert out[4].startswith("no input moves the pose")
    assert out[5:] == ["['alpha', 'M', 't'] arrived", "2 paper + alpha=0.5, cbf=exact"]
