"""Results as tables: Params.label/changed, Record.summary_row/steps_table, the
short repr, cbf_lab.study.sweep, the paper's figure numbers for S1/S2 only, and the module name."""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import math
import pickle
import pydoc
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import cbf_lab
import cbf_lab.study.sweep as sweep_module
from cbf_lab import Record, load_params, load_scenario, make_scenario, simulate
from cbf_lab.build import circle_obstacle
from cbf_lab.errors import ArgumentError, ModelError, ScenarioError
from cbf_lab.models import LookAheadUnicycle
from cbf_lab.simulation import check_simulation
from cbf_lab.study.sweep import sweep
from cbf_lab.tables import format_table

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

SI, UNI = "single_integrator", "unicycle"
#: The paper's L-shaped robot, as a scenario file draws it (make_scenario's keywords).
L_ROBOT = {"robot_vertices": [[0.0, 0.0], [1.5, 0.0], [1.5, 0.8], [0.8, 0.8], [0.8, 1.5], [0.0, 1.5]],
           "robot_parts": [[0.0, 0.0, 1.5, 0.8], [0.0, 0.0, 0.8, 1.5]]}
T_MAX = 3.0  # s: 30 steps, enough for the sweep tests


@pytest.fixture(scope="module")
def s1():
    return load_scenario(SI)


@pytest.fixture(scope="module")
def s2():
    return load_scenario(UNI)


@pytest.fixture(scope="module")
def p1():
    return load_params("paper", SI)


@pytest.fixture(scope="module")
def p2():
    return load_params("paper", UNI)


@pytest.fixture(scope="module")
def arrived(s1, p1) -> Record:
    rec = simulate(s1, p1)
    assert rec.outcome == "arrived"
    return rec


@pytest.fixture(scope="module")
def collided(s1, p1) -> Record:
    """S1 with M = 4: the robot passes through the circle, then arrives (the loop's ending)."""
    rec = simulate(s1, dataclasses.replace(p1, M=4))
    assert rec.outcome == "collided" and rec.loop_outcome == "arrived"
    return rec


@pytest.fixture(scope="module")
def s2_run(s2, p2) -> Record:
    return simulate(s2, p2)


def same(a: dict, b: dict) -> bool:
    """Two rows equal key by key, NaN equal to NaN."""
    def eq(x, y):
        return (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y)) or x == y
    return list(a) == list(b) and all(eq(a[k], b[k]) for k in a)


def unparametrised(row: dict) -> dict:
    """A row without its param_ columns."""
    return {k: v for k, v in row.items() if not k.startswith("param_")}


def untimed(row: dict) -> dict:
    """A row without its wall-clock columns."""
    return {k: v for k, v in row.items() if not k.startswith("step_ms")}


# ----------------------------------------------------------------------------- Params.label / changed
def test_shipped_sets_have_their_name_as_label(p1, p2):
    for p in (p1, p2, load_params("authors", SI), load_params("authors", UNI)):
        assert p.changed == {} and p.label == p.name and p.named_set == p
    # each set is compared with its own robot's variant (the two differ in u_max, R, arrival_tolerance)
    assert p2.named_set.dynamics == UNI and p2.u_max != p1.u_max


def test_label_follows_dataclasses_replace(p1):
    p = dataclasses.replace(p1, M=4)
    assert p.name == "paper"  # the name stays ...
    assert p.changed == {"M": 4} and p.label == "paper (M=4)"  # ... the label says what changed
    # field order, whatever the order of the keywords; exact floats; pairs in parentheses
    q = dataclasses.replace(p1, u_max=(1.0, 1.5), M=8, alpha=0.1 + 0.2)
    assert q.label == dataclasses.replace(p1, alpha=0.1 + 0.2, M=8, u_max=(1.0, 1.5)).label
    assert q.label == "paper (alpha=0.30000000000000004, M=8, u_max=(1.0, 1.5))"
    assert list(q.changed) == ["alpha", "M", "u_max"]
    # a value set back to the shipped one is no change
    assert dataclasses.replace(p, M=24).label == "paper" and dataclasses.replace(p1, cbf="exact").label != "paper"
    assert len({dataclasses.replace(p1, M=m).label for m in (4, 8, 24)}) == 3


def test_a_name_of_your_own_is_its_label(p1):
    for name in ("mine", "paper + M8", "", "../paper", "paper.toml"):
        p = dataclasses.replace(p1, name=name, M=4)
        assert p.named_set is None and p.changed == {} and p.label == name


def test_a_set_without_dynamics_is_compared_with_its_closest_variant(p1, p2):
    assert dataclasses.replace(p2, dynamics=None).label == "paper"
    assert dataclasses.replace(p1, dynamics=None).label == "paper"
    own = dataclasses.replace(p2, dynamics=None, u_max=(1.0, 1.0))
    assert own.named_set.dynamics == UNI and own.label == "paper (u_max=(1.0, 1.0))"


def test_label_survives_save_and_load(collided, tmp_path):
    back = Record.load(collided.save(tmp_path / "run"))
    assert back.params.label == collided.params.label == "paper (M=4)"


# ----------------------------------------------------------------------------- repr
def test_repr_is_one_short_line(s2_run, arrived):
    for rec in (s2_run, arrived):
        text = repr(rec)
        assert "\n" not in text and len(text) < 300, text
        assert str(rec) == text
        assert text.startswith(f"Record(scenario={rec.scenario!r}, dynamics={rec.dynamics!r}, params='paper', "
                               f"outcome='arrived' (at step {rec.outcome_step}, t = {rec.t[rec.outcome_step]:.1f} s), "
                               f"steps={rec.steps}, min_clearance=")
        assert text.endswith(f"min_clearance={rec.clearance.min():.3f} m)")


def test_repr_of_a_collided_run_gives_the_verdict(collided):
    hit = collided.collision
    assert repr(collided) == (
        f"Record(scenario='single_integrator', dynamics='single_integrator', params='paper (M=4)', "
        f"outcome='collided' (with {hit.obstacle_name} at step {hit.step}, t = {collided.t[hit.step]:.1f} s; "
        f"loop: arrived at step {collided.loop_step}), steps={collided.steps}, "
        f"min_clearance={collided.clearance.min():.3f} m)")


def test_repr_of_a_run_without_obstacles(p1):
    scenario = make_scenario("empty", goal=(3.0, 0.77), dynamics=SI, **L_ROBOT)
    rec = simulate(scenario, p1)
    assert rec.arrived and repr(rec).endswith("min_clearance=none (no obstacles))")
    assert rec.summary_row()["min_clearance_obstacle"] is None and math.isnan(rec.summary_row()["min_clearance"])


# ----------------------------------------------------------------------------- summary_row
SCALARS = (str, int, float, bool, type(None))


@pytest.mark.parametrize("which", ["arrived", "collided", "s2_run"])
def test_summary_row_is_flat_and_agrees_with_summary(which, request):
    rec = request.getfixturevalue(which)
    row, nested = rec.summary_row(), rec.summary()
    bad = {k: type(v).__name__ for k, v in row.items() if type(v) not in SCALARS}
    assert not bad, bad
    for key in ("outcome", "outcome_step", "collided", "arrived", "loop_outcome", "loop_step", "steps", "solver",
                "max_qp_violation", "bounds_respected", "message", "non_finite"):
        assert row[key] == nested[key], key
    assert row["scenario"] == rec.scenario and row["dynamics"] == rec.dynamics
    assert row["params"] == rec.params.label and row["params_name"] == "paper"
    assert row["min_clearance"] == min(nested["min_clearance"]) == rec.clearance[row["min_clearance_step"],
                                                                                  rec.obstacle_names.index(row["min_clearance_obstacle"])]
    assert row["min_h"] == nested["min_h_overall"] == rec.min_h[row["min_h_step"],
                                                                 rec.obstacle_names.index(row["min_h_obstacle"])]
    for j, name in enumerate(rec.control_names):
        assert row[f"u_min_{name}"] == nested["u_min"][j] and row[f"u_max_{name}"] == nested["u_max"][j]
    for stat in ("mean", "median", "p95", "max"):
        assert row[f"step_ms_{stat}"] == nested["step_time_ms"][stat]
    assert row["cbf"] == "sampled" and row["escape"] == "none" and row["n_obstacles"] == 2
    assert row["n_rows_max"] == int(rec.n_rows.max()) and row["t_end_s"] == rec.t[-1]


def test_summary_row_of_an_arrival_and_of_a_collision(arrived, collided):
    a, c = arrived.summary_row(), collided.summary_row()
    assert a["arrival_time_s"] == arrived.arrival_time == arrived.t[arrived.outcome_step]
    assert a["collision_step"] is None and a["collision_obstacle"] is None and math.isnan(a["collision_depth_m"])
    assert not any(k.startswith("param_") for k in a)  # nothing changed from the paper's set
    hit = collided.collision
    assert math.isnan(c["arrival_time_s"]) and c["loop_outcome"] == "arrived"
    assert (c["collision_step"], c["collision_obstacle"], c["collision_depth_m"], c["collision_t_s"]) == (
        hit.step, hit.obstacle_name, hit.depth, hit.time)
    assert c["collision_depth_m"] == -c["min_clearance"] > 0.5
    assert c["param_M"] == 4 and c["params"] == "paper (M=4)"


def test_pairs_become_one_column_each(s1, p1):
    rec = simulate(s1, dataclasses.replace(p1, u_max=(1.5, 1.0), t_max=1.0))
    row = rec.summary_row()
    assert (row["param_u_max_0"], row["param_u_max_1"], row["param_t_max"]) == (1.5, 1.0, 1.0)
    assert "param_u_max" not in row and row["bounds_respected"]
    assert row["u_max_v_x"] <= 1.5 + 1e-9 and row["u_max_v_y"] <= 1.0 + 1e-9


# ----------------------------------------------------------------------------- steps_table
def test_steps_table_columns_are_the_record(s2_run):
    rec, table = s2_run, s2_run.steps_table()
    K = rec.t.size
    assert all(isinstance(v, np.ndarray) and v.shape == (K,) for v in table.values())
    assert list(table)[:5] == ["step", "t", "x", "y", "theta"]
    assert np.array_equal(table["step"], np.arange(K)) and np.array_equal(table["t"], rec.t)
    assert np.array_equal(np.column_stack([table["x"], table["y"], table["theta"]]), rec.pose)
    last = K - 1
    for j, name in enumerate(rec.control_names):  # "v", "omega"
        assert np.array_equal(table[name][:last], rec.control[:, j]) and np.isnan(table[name][last])
    assert np.array_equal(table["delta_d"][:last], rec.slack[:, 0])
    assert np.array_equal(table["delta_theta"][:last], rec.slack[:, 1])
    assert np.array_equal(table["V_d"][:last], rec.V_d) and np.array_equal(table["V_theta"][:last], rec.V_theta)
    for i, name in enumerate(rec.obstacle_names):  # "rectangle A", "rectangle B"
        assert np.array_equal(table[f"min_h_{name}"][:last], rec.min_h[:, i]) and np.isnan(table[f"min_h_{name}"][last])
        assert np.array_equal(table[f"clearance_{name}"], rec.clearance[:, i])
        assert np.array_equal(table[f"obs_{name}_x"], rec.obstacle_position[:, i, 0])
    assert np.array_equal(table["n_rows"][:last], rec.n_rows) and np.isnan(table["n_rows"][last])
    assert np.array_equal(table["step_ms"][:last], rec.step_time * 1e3)
    assert np.array_equal(table["max_violation"][:last], rec.max_violation)
    assert list(table["liveness"][:last]) == ["moving" if v == 0 else "deadlocked" for v in rec.liveness]
    assert table["liveness"][last] == ""
    assert not any(k.startswith("state_") for k in table)  # the paper's robots: the state is the pose


def test_steps_table_of_a_user_model_has_its_state(s1, p2):
    model = LookAheadUnicycle(u_max=(2.0, 1.0), lookahead=1.0)
    rec = simulate(s1, dataclasses.replace(p2, t_max=1.0), dynamics=model)
    table = rec.steps_table()
    assert [k for k in table if k.startswith("state_")] == ["state_0", "state_1", "state_2"]
    assert np.array_equal(np.column_stack([table[f"state_{i}"] for i in range(3)]), rec.state)
    assert not np.array_equal(table["x"], table["state_0"])  # the pose is the look-ahead point


def test_steps_table_names_never_collide(arrived):
    rec = dataclasses.replace(arrived, control_names=["x", "t"], obstacle_names=["bar", "bar"])
    table = rec.steps_table()
    assert np.array_equal(table["x"], rec.pose[:, 0])  # the pose keeps its column
    assert np.array_equal(table["u_x"][:-1], rec.control[:, 0]) and np.array_equal(table["u_t"][:-1], rec.control[:, 1])
    assert np.array_equal(table["clearance_bar_0"], rec.clearance[:, 0])
    assert np.array_equal(table["clearance_bar_1"], rec.clearance[:, 1])
    # every column kept: step, t, x, y, theta, 2 controls, delta_d, V_d, V_theta, 2 obstacles x (min_h,
    # clearance, x, y), n_rows, max_violation, step_ms, liveness
    assert len(table) == 5 + 2 + 3 + 8 + 4


def test_dataframe_round_trip(s2_run, arrived, collided):
    pd = pytest.importorskip("pandas")
    table = s2_run.steps_table()
    df = pd.DataFrame(table)
    assert df.shape == (s2_run.t.size, len(table)) and list(df.columns) == list(table)
    assert np.array_equal(df["clearance_rectangle A"].to_numpy(), s2_run.clearance[:, 0])
    runs = pd.DataFrame([r.summary_row() for r in (arrived, collided)])
    assert list(runs["outcome"]) == ["arrived", "collided"] and list(runs["params"]) == ["paper", "paper (M=4)"]
    assert runs["param_M"].isna().tolist() == [True, False]


def test_tables_and_sweep_do_not_import_pandas():
    code = ("import dataclasses, sys\n"
            "from cbf_lab import load_params, load_scenario, simulate\n"
            "from cbf_lab.study.sweep import sweep\n"
            "p = dataclasses.replace(load_params('paper', 'single_integrator'), t_max=0.5)\n"
            "rec = simulate(load_scenario('single_integrator'), p)\n"
            "rec.summary_row(); rec.steps_table(); sweep(scenarios=[load_scenario('single_integrator')], params=[p], n_jobs=1)\n"
            "print('pandas' in sys.modules)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "False"


# ----------------------------------------------------------------------------- sweep
@pytest.fixture(scope="module")
def grid(p1):
    return [dataclasses.replace(p1, M=m, t_max=T_MAX) for m in (4, 8, 24)]


@pytest.fixture(scope="module")
def serial_rows(s1, grid):
    return sweep(scenarios=[s1], params=grid, n_jobs=1)


def test_sweep_rows_are_the_runs_in_grid_order(s1, grid, serial_rows):
    assert [r["run"] for r in serial_rows] == [0, 1, 2]
    assert [(r["scenario_index"], r["params_index"]) for r in serial_rows] == [(0, 0), (0, 1), (0, 2)]
    assert [r["params"] for r in serial_rows] == ["paper (M=4, t_max=3.0)", "paper (M=8, t_max=3.0)",
                                                  "paper (t_max=3.0)"]
    # every row has every changed parameter, with its own value (the M = 24 run included)
    assert [(r["param_M"], r["param_t_max"]) for r in serial_rows] == [(4, 3.0), (8, 3.0), (24, 3.0)]
    for row, p in zip(serial_rows, grid):
        direct = simulate(s1, p).summary_row()
        mine = {k: v for k, v in row.items() if k not in ("run", "scenario_index", "params_index")}
        assert {k: v for k, v in direct.items() if k.startswith("param_")}.items() <= mine.items()
        assert same(untimed(unparametrised(mine)), untimed(unparametrised(direct)))
    assert serial_rows[0]["outcome"] == "collided" and serial_rows[2]["outcome"] != "collided"


def test_sweep_on_a_process_pool_gives_the_same_rows(s1, grid, serial_rows):
    pooled = sweep(scenarios=s1, params=grid, n_jobs=2)
    assert len(pooled) == 3 and all(same(untimed(a), untimed(b)) for a, b in zip(pooled, serial_rows))


def test_sweep_on_dask_gives_the_same_rows(s1, grid, serial_rows):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        rows = sweep(scenarios=[s1], params=grid, client=client)
    assert all(same(untimed(a), untimed(b)) for a, b in zip(rows, serial_rows))


def test_sweep_grid_of_names_and_of_pairs(s1, s2):
    rows = sweep(scenarios=[SI, UNI], params=["paper"], n_jobs=1)  # "paper" loaded for each robot
    assert [(r["scenario"], r["dynamics"], r["params"]) for r in rows] == [(SI, SI, "paper"), (UNI, UNI, "paper")]
    assert not any(k.startswith("param_") for k in rows[0])
    short = dataclasses.replace(load_params("paper", UNI), t_max=1.0)
    pairs = sweep(runs=[(s2, short), (SI, "authors")], n_jobs=1)
    assert [(r["run"], r["scenario"], r["params"], r["scenario_index"], r["params_index"]) for r in pairs] == [
        (0, UNI, "paper (t_max=1.0)", None, None), (1, SI, "authors", None, None)]
    assert pairs[0]["param_t_max"] == 1.0 and pairs[1]["param_t_max"] == 20.0  # the authors' own horizon
    assert pairs[0]["steps"] <= 10 < pairs[1]["steps"]


def test_sweep_with_a_model_of_your_own(s1, p2):
    model = LookAheadUnicycle(u_max=(2.0, 1.0), lookahead=1.0)
    params = [dataclasses.replace(p2, t_max=1.0, cbf=c) for c in ("sampled", "exact")]
    rows = sweep(scenarios=[s1], params=params, dynamics=model, n_jobs=2)
    assert [(r["dynamics"], r["cbf"]) for r in rows] == [("lookahead_unicycle", "sampled"), ("lookahead_unicycle", "exact")]
    direct = simulate(s1, params[1], dynamics=model).summary_row()
    assert same(untimed({k: v for k, v in rows[1].items() if k not in ("run", "scenario_index", "params_index")}),
                untimed(direct))


class _Trap:
    def __call__(self, *args, **kwargs):
        raise AssertionError("sweep started a run before refusing")


@pytest.fixture
def no_runs(monkeypatch):
    monkeypatch.setattr(sweep_module, "simulate", _Trap())


@pytest.mark.parametrize("kwargs, name, says", [
    ({"scenarios": [], "params": ["paper"]}, "scenarios", "empty"),
    ({"scenarios": [SI], "params": []}, "params", "empty"),
    ({"scenarios": [42], "params": ["paper"]}, "scenarios[0]", "not a Scenario"),
    ({"scenarios": [SI], "params": [{"M": 4}]}, "params[0]", "not a Params"),
    ({"scenarios": [SI]}, "params", "missing"),
    ({"scenarios": [SI], "params": ["paper"], "runs": [(SI, "paper")]}, "runs", "not both"),
    ({"runs": [(SI,)]}, "runs[0]", "not a (scenario, params) pair"),
    ({"scenarios": [SI], "params": ["paper"], "n_jobs": 0}, "n_jobs", "positive integer"),
    ({"scenarios": [SI], "params": ["paper"], "n_jobs": True}, "n_jobs", "positive integer"),
    ({"scenarios": [SI], "params": ["paper"], "n_jobs": 2, "client": "tcp://localhost:1"}, "n_jobs", "one of the two"),
    ({"scenarios": [SI], "params": ["paper"], "progress": "yes"}, "progress", "True or False"),
])
def test_sweep_refuses_bad_arguments_before_any_run(kwargs, name, says, no_runs):
    with pytest.raises(ArgumentError) as info:
        sweep(**kwargs)
    assert info.value.key == name and says in str(info.value) and str(info.value).startswith("sweep(): ")


def test_sweep_checks_every_run_before_the_first(s1, s2, p1, no_runs):
    # run 0 is fine, run 1 gives the single integrator's set to the unicycle: refused before run 0 starts
    with pytest.raises(ArgumentError, match=r"run 1 = \"scenario 'unicycle' under 'paper \(M=8\)'\".*dynamics"):
        sweep(scenarios=[s1, s2], params=[dataclasses.replace(p1, M=8)])
    with pytest.raises(ArgumentError, match="run 1 .*over the limit"):
        sweep(runs=[(s1, p1), (s1, dataclasses.replace(p1, M=10_000_000 // 1000, spacing=1e-6))])
    with pytest.raises(ScenarioError, match="no such scenario"):
        sweep(scenarios=["no_such_scenario"], params=["paper"])


def test_sweep_refuses_a_model_that_cannot_reach_the_workers(s1, p2, no_runs, monkeypatch):
    class Local(LookAheadUnicycle):  # a class inside a function: plain pickle cannot send it
        pass

    with pytest.raises(ArgumentError, match="dynamics = .*cannot be sent to the worker processes.*n_jobs=1"):
        sweep(scenarios=[s1], params=[p2, p2], dynamics=Local(u_max=(2.0, 1.0)), n_jobs=2)
    # a class of __main__ (a notebook's) pickles by reference, but spawned processes cannot import it
    main = type("MainModel", (LookAheadUnicycle,), {"__module__": "__main__"})
    main.__qualname__ = "MainModel"
    monkeypatch.setattr(sys.modules["__main__"], "MainModel", main, raising=False)
    monkeypatch.setattr(sweep_module, "pool_start_method", lambda: "spawn")
    with pytest.raises(ArgumentError, match="uses MainModel of __main__.*'spawn'"):
        sweep(scenarios=[s1], params=[p2, p2], dynamics=main(u_max=(2.0, 1.0)), n_jobs=2)
    monkeypatch.setattr(sweep_module, "pool_start_method", lambda: "fork")  # forked children have __main__
    with pytest.raises(RuntimeError, match="before refusing"):  # so it gets as far as running (the trap)
        sweep(scenarios=[s1], params=[p2], dynamics=main(u_max=(2.0, 1.0)), n_jobs=1)


def test_sweep_refuses_a_bad_model_naming_the_run(s1, p1, no_runs):
    class NoPose:
        name = "nopose"

    with pytest.raises(ModelError, match=r"^sweep\(\): run 0 \(scenario 'single_integrator' under 'paper'\)"):
        sweep(scenarios=[s1], params=[p1], dynamics=NoPose())


def test_sweep_progress_bar(s1, grid, serial_rows, capsys):
    pytest.importorskip("tqdm")
    rows = sweep(scenarios=[s1], params=grid[:1], n_jobs=1, progress=True)
    assert same(untimed(rows[0]), untimed(serial_rows[0]))
    assert "sweep" in capsys.readouterr().err


# ----------------------------------------------------------------------------- the paper's figures
def test_only_the_papers_scenarios_get_its_figure_numbers(s1, p1, arrived, collided, s2_run, tmp_path):
    plotting = pytest.importorskip("cbf_lab.output.plotting")
    assert plotting.paper_figures(arrived) == (2, 3) and plotting.paper_figures(s2_run) == (4, 5)
    assert plotting.paper_figures(collided) == (2, 3)  # other parameters, the same experiment
    assert plotting.paper_figures(Record.load(arrived.save(tmp_path / "s1"))) == (2, 3)
    assert plotting.fig_snapshots(arrived).get_suptitle().startswith("Fig. 2: S1: single integrator")
    assert plotting.fig_cbf_controls(s2_run).get_suptitle().startswith("Fig. 5: S2: unicycle")
    assert "[paper (M=4) parameters]" in plotting.fig_cbf_controls(collided).get_suptitle()
    short = dataclasses.replace(p1, t_max=1.0)
    others = {
        "crossing": simulate(load_scenario("crossing"), short),
        "goal moved": simulate(dataclasses.replace(s1, goal=s1.goal + 0.5), short),
        "obstacle faster": simulate(dataclasses.replace(s1, obstacles=[
            s1.obstacles[0], dataclasses.replace(s1.obstacles[1], velocity=1.5 * s1.obstacles[1].velocity)]), short),
        "own scenario named S1": simulate(make_scenario(SI, goal=(12.0, 10.0), dynamics=SI, title="mine", obstacles=[
            circle_obstacle((3.0, 3.5), 0.85, name="circle"), circle_obstacle((8.5, 10.5), 0.5, name="rectangle")],
            **L_ROBOT), short),
        "own model": simulate(s1, dataclasses.replace(load_params("paper", UNI), t_max=1.0),
                              dynamics=LookAheadUnicycle(u_max=(2.0, 1.0))),
    }
    for what, rec in others.items():
        assert plotting.paper_figures(rec) is None, what
        title = plotting.fig_snapshots(rec).get_suptitle()
        assert title.startswith(f"Snapshots: {rec.title} [") and "Fig." not in title, what
        assert plotting.fig_cbf_controls(rec).get_suptitle().startswith("CBF values and controls: "), what
    assert plotting.fig_snapshots(others["crossing"], fig_number=7).get_suptitle().startswith("Fig. 7: ")


# ----------------------------------------------------------------------------- module and function
def test_the_module_and_the_function_have_their_own_names():
    module = importlib.import_module("cbf_lab.simulation")
    assert inspect.ismodule(module) and cbf_lab.simulation is module
    assert inspect.isfunction(cbf_lab.simulate) and cbf_lab.simulate is module.simulate
    from cbf_lab import simulate as function

    assert function is module.simulate
    # nothing named cbf_lab/simulate.py is left to be hidden by the function
    assert not (Path(cbf_lab.__file__).parent / "simulate.py").exists()
    page = pydoc.render_doc(module, renderer=pydoc.plaintext)
    assert module.__doc__.splitlines()[0] in page and "check_simulation(" in page and "run_loop(" in page
    assert "Run the closed loop of a scenario" in pydoc.render_doc(cbf_lab.simulate, renderer=pydoc.plaintext)
    assert pydoc.locate("cbf_lab.simulation") is module
    assert pickle.loads(pickle.dumps(cbf_lab.simulate)) is module.simulate  # a function sends by reference


def test_check_simulation_gives_the_params_of_the_run(s1, p1, p2):
    used = check_simulation(s1, p1, cbf="exact")
    assert used == dataclasses.replace(p1, cbf="exact")
    assert simulate(s1, dataclasses.replace(p1, t_max=0.5), cbf="exact").params == dataclasses.replace(used, t_max=0.5)
    model = LookAheadUnicycle(u_max=(1.5, 0.5))
    used = check_simulation(s1, p2, dynamics=model)  # the model's bounds, no robot of the paper's
    assert used.u_max == (1.5, 0.5) and used.dynamics is None
    assert simulate(s1, dataclasses.replace(p2, t_max=0.2), dynamics=model).params == dataclasses.replace(used, t_max=0.2)
    with pytest.raises(ScenarioError, match="dynamics"):
        check_simulation(s1, p2)  # the unicycle's set for the single integrator's scenario


def test_format_table_rounds_and_aligns() -> None:
    text = format_table({"a": [1.23456, -0.0001], "name": ["x", "yy"]}, decimals=2)
    lines = text.splitlines()
    assert len(lines) == 4
    assert lines[2].split() == ["1.23", "x"]
    assert lines[3].split() == ["0.00", "yy"]  # negative zero printed as 0.00
    assert len({len(line) for line in lines}) == 1  # aligned
    with pytest.raises(ArgumentError, match=r"format_table\(\): columns = .*must all have the same length"):
        format_table({"a": [1.0], "b": [1.0, 2.0]})
