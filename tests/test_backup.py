"""The backup of an infeasible QP (cbf_lab.backup, ``Params.backup``): a constructed case, the record field, the key."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cbf_lab.backup import Backup, policies
from cbf_lab.barriers.cbf import CBFRows
from cbf_lab.errors import ScenarioError
from cbf_lab.params import load_params
from cbf_lab.record import Record
from cbf_lab.scenario import scenario_from_mapping
from cbf_lab.simulation import simulate

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

L = {"vertices": [[0.0, 0.0], [1.5, 0.0], [1.5, 0.8], [0.8, 0.8], [0.8, 1.5], [0.0, 1.5]],
     "parts": [[0.0, 0.0, 1.5, 0.8], [0.0, 0.0, 0.8, 1.5]], "heading": 0.0}


def crossing():
    """The L heading for (12, 0.4); a 1 m square crosses its path from above at 0.8 m/s, faster than the
    robot may drive (v <= 0.5 m/s, omega <= 1 rad/s): the exact CBF's QP becomes infeasible at step 23."""
    scenario = scenario_from_mapping({
        "name": "crossing", "title": "unicycle, a square crossing its path", "dynamics": "unicycle", "robot": L,
        "goal": {"position": [12.0, 0.4]},
        "obstacles": [{"name": "square", "shape": "polygon", "velocity": [0.0, -0.8],
                       "vertices": [[2.0, 3.0], [3.0, 3.0], [3.0, 4.0], [2.0, 4.0]]}]})
    params = dataclasses.replace(load_params("paper", "unicycle"), u_max=(0.5, 1.0), t_max=8.0)
    return scenario, params


@pytest.fixture(scope="module")
def runs():
    scenario, params = crossing()
    without = simulate(scenario, params, cbf="exact")
    with_backup = simulate(scenario, dataclasses.replace(params, backup="brake_turn"), cbf="exact")
    return without, with_backup


def test_without_a_backup_the_qp_is_infeasible(runs):
    without, _ = runs
    assert without.outcome == "infeasible" and without.outcome_step == 23
    assert without.backup.shape == (23,) and not without.backup.any() and without.backup_steps == 0


def test_with_the_backup_the_run_goes_on_clear(runs):
    without, rec = runs
    assert rec.params.backup == "brake_turn"
    assert rec.outcome not in ("infeasible", "collided") and rec.steps > without.steps
    used = np.flatnonzero(rec.backup)
    assert used.size >= 1 and used[0] == 23 and rec.backup_steps == used.size
    assert set(rec.backup[used].tolist()) <= {1, 2}
    assert rec.clearance.min() >= 0.0  # the exact clearance never negative
    # up to the first backup step the two runs are the same, bit for bit
    np.testing.assert_array_equal(rec.state[:24], without.state)
    np.testing.assert_array_equal(rec.control[:23], without.control)
    # a backup step's input is in the box; its recorded violation says the QP's rows were not all held
    assert np.all(np.abs(rec.control[used]) <= rec.u_max + 1e-12)
    assert np.all(rec.max_violation[used] > 0.0) and np.all(np.isfinite(rec.slack[used]))
    assert rec.summary()["backup_steps"] == rec.summary_row()["backup_steps"] == used.size


def test_the_backup_field_round_trips(runs, tmp_path):
    rec = runs[1]
    back = Record.load(rec.save(tmp_path / "run"))
    np.testing.assert_array_equal(back.backup, rec.backup)
    assert back.backup.dtype == rec.backup.dtype and back.outcome == rec.outcome


def test_a_record_saved_before_the_backup_loads_with_zeros(runs, tmp_path):
    rec = runs[0]
    path = rec.save(tmp_path / "new.npz")
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files if k != "backup"}
    old = tmp_path / "old.npz"
    np.savez_compressed(old, **arrays)
    back = Record.load(old)
    assert back.backup.shape == (rec.steps,) and not back.backup.any() and back.backup_steps == 0


def test_a_bad_backup_array_is_refused(runs):
    with pytest.raises(Exception, match="array 'backup'"):
        dataclasses.replace(runs[1], backup=np.full(runs[1].steps, 7, dtype=np.int8)).validate()


@pytest.mark.parametrize("value", ["bogus", math.nan, math.inf, 1, True])
def test_params_refuse_a_bad_backup(value):
    with pytest.raises(ScenarioError) as err:
        dataclasses.replace(load_params("paper", "unicycle"), backup=value)
    msg = str(err.value)
    assert "backup" in msg and repr(value) in msg and "none, brake_turn" in msg and "\n" not in msg


def test_the_shipped_sets_keep_the_papers_behaviour():
    for name in ("paper", "authors"):
        for model in ("single_integrator", "unicycle"):
            assert load_params(name, model).backup == "none"


def test_policies_are_the_grid_of_the_box():
    u = policies(np.array([2.0, 1.0]))
    assert u.shape == (9, 2) and np.array_equal(u[0], [0.0, 0.0])
    assert {tuple(r) for r in u.tolist()} == {(a * 2.0, b * 1.0) for a in (-1, 0, 1) for b in (-1, 0, 1)}


def test_the_committed_rollout_is_followed_then_dropped(monkeypatch):
    scenario, params = crossing()
    model = scenario.dynamics_model(params)
    from cbf_lab.geometry.shapes import Polygon

    pos = np.zeros((100, 1, 2)) + [20.0, 20.0]
    b = Backup(model, Polygon(scenario.robot_vertices), [o.shape for o in scenario.obstacles], pos, np.zeros_like(pos),
               params.dt, params.integrator, params.alpha)
    rows = CBFRows(np.zeros(0), np.zeros(0), np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=int))
    x = np.array([0.0, 0.0, 0.0])
    first = b.choose(5, x, rows)
    assert first is not None and first.code == 1 and first.min_clearance > 0
    monkeypatch.setattr(b, "track_clearances", lambda k, states: np.full(states.shape[0], -1.0))  # nothing verifies any more
    follow = b.choose(6, x, rows)
    assert follow is not None and follow.code == 2 and np.array_equal(follow.u, first.u)
    assert b.choose(8, x, rows) is None  # a step was skipped: the state left the committed path
    b.choose(9, x, rows)
    monkeypatch.undo()
    b.choose(20, x, rows)
    monkeypatch.setattr(b, "track_clearances", lambda k, states: np.full(states.shape[0], -1.0))
    assert all(b.choose(k, x, rows).code == 2 for k in range(21, 20 + b.n_steps))
    assert b.choose(20 + b.n_steps, x, rows) is None  # beyond the verified horizon
