"""The deadlock escapes (cbf_lab.liveness): selectable, CBF rows untouched, safe, and live where promised."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from cbf_lab import config
from cbf_lab.cli import main
from cbf_lab.controller import CLFCBFQP
from cbf_lab.errors import ScenarioError
from cbf_lab.liveness import ESCAPE_CLASSES, ESCAPES, Escape, escape_class, make_escape
from cbf_lab.study.bakeoff import BakeoffResult, bakeoff, run_pair
from cbf_lab.study.deadlock_scenarios import FAMILIES, deadlock_mapping, deadlock_scenario, deadlock_seeds
from cbf_lab.params import SCENARIOS_DIR, load_params, params_from_mapping
from cbf_lab.record import Record
from cbf_lab.scenario import load_scenario
from cbf_lab.simulation import make_cbf, simulate
from cbf_lab.study.generator import random_scenario
from cbf_lab.study.runner import method_params
from cbf_lab.barriers.cbf import smallest_per_obstacle

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

LIVE = [e for e in ESCAPES if e != "none"]


def test_three_escapes_besides_none():
    assert len(LIVE) >= 3 and ESCAPES["none"].name == "none"


def test_escape_registry_matches_the_accepted_names_and_loads_each_class_by_its_name():
    """The names Params and --escape accept are the registry's; each entry is the class of that name."""
    assert tuple(ESCAPE_CLASSES) == tuple(ESCAPES) == config.ESCAPES
    for name in ESCAPES:
        assert escape_class(name) is ESCAPES[name] and issubclass(ESCAPES[name], Escape) and ESCAPES[name].name == name
    with pytest.raises(ValueError, match="unknown escape 'nope'; use one of none, tangent"):
        escape_class("nope")


@pytest.mark.parametrize("escape", LIVE)
def test_escape_hands_the_qp_the_cbf_rows_unchanged(escape, monkeypatch):
    """Every row the QP sees is the row builder's own row at that state: an escape changes only the goal."""
    sc = random_scenario(2, "single_integrator")
    p = dataclasses.replace(method_params(sc, load_params("paper", sc.dynamics), "exact_guard"), t_max=8.0)
    seen = []
    original = CLFCBFQP.solve

    def spy(self, x, goal, rows, step=-1):
        seen.append((np.array(x), np.array(goal), rows))
        return original(self, x, goal, rows, step)

    monkeypatch.setattr(CLFCBFQP, "solve", spy)
    rec = simulate(sc, p, escape=escape)
    model = sc.dynamics_model(p)
    builder = make_cbf(sc, p, model, sc.robot_shape(p.body_model))
    moved = 0
    for k, (x, goal, rows) in enumerate(seen):
        ref = smallest_per_obstacle(builder.rows(x, rec.obstacle_position[k], rec.obstacle_velocity[k]),
                                    p.rows_per_obstacle)
        for field in ("h", "Lfh", "Lgh", "dh_dt", "obstacle"):
            assert np.array_equal(getattr(rows, field), getattr(ref, field)), (k, field)
        moved += not np.array_equal(goal[:2], sc.goal[:2])
    assert moved > 0  # the escape did act on this seed (it deadlocks without one)


@pytest.mark.parametrize("escape", LIVE)
def test_s1_arrives_under_the_exact_cbf_with_each_escape(escape):
    sc = load_scenario("single_integrator")
    p = method_params(sc, load_params("paper", sc.dynamics), "exact_guard")
    assert simulate(sc, p).outcome == "deadlocked"
    rec = simulate(sc, p, escape=escape)
    assert rec.outcome == "arrived", rec.outcome
    assert rec.clearance.min() >= 0.0


def test_s2_arrives_under_the_exact_cbf_with_the_planner():
    sc = load_scenario("unicycle")
    rec = simulate(sc, load_params("paper", sc.dynamics), cbf="exact", escape="planner")
    assert rec.outcome == "arrived" and rec.clearance.min() >= 0.0


@pytest.mark.parametrize("seed,dynamics", [(0, "single_integrator"), (1, "unicycle"), (4, "single_integrator"),
                                           (7, "unicycle")])
def test_no_escape_lets_the_exact_clearance_below_the_guard_promise(seed, dynamics):
    """exact + guard promises clearance >= 0 at every recorded state (up to 1e-9 m); each escape keeps it."""
    sc = random_scenario(seed, dynamics)
    p = method_params(sc, load_params("paper", dynamics), "exact_guard")
    for escape in ESCAPES:
        rec = simulate(sc, p, escape=escape)
        assert rec.clearance.min() >= -1e-9, (escape, rec.clearance.min())


def test_saved_bakeoff_has_no_exact_run_below_minus_1mm():
    res = BakeoffResult.load(SCENARIOS_DIR.parent / "study" / "bakeoff")
    exact = [r for r in res.runs if r.method == "exact_guard"]
    assert {r.escape for r in exact} == set(ESCAPES)
    assert len({(r.seed, r.dynamics) for r in exact if r.set == "study"}) == 60
    assert min(r.min_clearance for r in exact) > -1e-3
    # a spot check that the saved rows are what the code computes now (wall-clock step times aside)
    for r in (exact[0], next(r for r in exact if r.set == "deadlock" and r.escape == "planner")):
        assert run_pair(r.set, r.seed, r.dynamics, r.method, r.escape).agrees_with(r)  # stored on another machine


@pytest.mark.parametrize("escape", LIVE)
def test_escapes_are_deterministic(escape):
    sc = deadlock_scenario(0, "single_integrator")
    p = method_params(sc, load_params("paper", sc.dynamics), "exact_guard")
    a, b = simulate(sc, p, escape=escape), simulate(sc, p, escape=escape)
    assert np.array_equal(a.state, b.state) and a.outcome == b.outcome


def test_planner_escapes_a_pocket_that_traps_the_plain_controller():
    sc = deadlock_scenario(0, "single_integrator")
    assert "pocket" in sc.title
    p = method_params(sc, load_params("paper", sc.dynamics), "exact_guard")
    assert simulate(sc, p).outcome == "deadlocked"
    assert simulate(sc, p, escape="planner").outcome == "arrived"


def test_deadlock_scenarios_are_seeded_and_cover_the_families():
    assert deadlock_mapping(5, "unicycle") == deadlock_mapping(5, "unicycle")
    assert deadlock_mapping(5, "unicycle") != deadlock_mapping(8, "unicycle")
    seeds = deadlock_seeds()
    assert len(seeds) >= 20
    titles = {deadlock_scenario(s, d).title.rsplit(": ", 1)[1] for s, d in seeds[:3]}
    assert titles == set(FAMILIES)
    with pytest.raises(ValueError):
        deadlock_mapping(-1, "unicycle")


def test_escape_key_in_a_parameter_file_and_bad_values():
    base = {"name": "t", "common": {k: v for k, v in dataclasses.asdict(load_params("paper", "unicycle")).items()
                                    if k not in ("name", "dynamics")}}
    base["common"]["u_max"], base["common"]["R"] = list(base["common"]["u_max"]), list(base["common"]["R"])
    assert params_from_mapping({**base, "common": {**base["common"], "escape": "tangent"}}, "unicycle").escape == "tangent"
    with pytest.raises(ScenarioError, match="escape") as err:
        params_from_mapping({**base, "common": {**base["common"], "escape": "bogus"}}, "unicycle", "f.toml")
    assert "f.toml" in str(err.value) and "bogus" in str(err.value)
    with pytest.raises(ScenarioError, match="escape"):
        dataclasses.replace(load_params("paper", "unicycle"), escape=float("nan"))
    sc = load_scenario("single_integrator")
    with pytest.raises(ScenarioError, match="bogus"):
        simulate(sc, load_params("paper", sc.dynamics), escape="bogus")
    with pytest.raises(ValueError, match="unknown escape"):
        make_escape("bogus", None)


def test_cli_simulate_escape_flag(tmp_path, capsys):
    scen = SCENARIOS_DIR / "single_integrator.toml"
    assert main(["simulate", str(scen), "--out", str(tmp_path), "--cbf", "exact", "--escape", "tangent"]) == 0
    rec = Record.load(tmp_path / "single_integrator.npz")
    assert rec.params.escape == "tangent" and rec.outcome == "arrived"
    with pytest.raises(SystemExit) as exit_:
        main(["simulate", str(scen), "--out", str(tmp_path), "--escape", "bogus"])
    assert exit_.value.code == 2


def test_cli_study_escape_flags(tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["study", "bakeoff", "--out", str(out), "--sets", "paper", "--methods", "exact_guard",
                 "--escape", "none,perturb", "--n-jobs", "1"]) == 0
    data = json.loads((out / "bakeoff.json").read_text())
    assert {r["escape"] for r in data["runs"]} == {"none", "perturb"} and len(data["runs"]) == 4
    assert (out / "bakeoff.png").read_bytes()[:4] == b"\x89PNG"
    assert "exact_guard+perturb" in (out / "bakeoff.md").read_text()
    capsys.readouterr()
    assert main(["study", "sampling", "--out", str(tmp_path / "s"), "--escape", "bogus"]) == 2
    assert "unknown escape 'bogus'" in capsys.readouterr().err
    assert main(["study", "bakeoff", "--out", str(tmp_path / "x"), "--escape", "bogus", "--sets", "paper"]) == 2
    assert main(["study", "bakeoff", "--out", str(tmp_path / "x"), "--sets", "nowhere"]) == 2


def test_run_pair_scores_the_exact_clearance_and_path():
    r = run_pair("paper", 1, "single_integrator", "exact_guard", "tangent")
    assert r.outcome == "arrived" and r.arrival_time is not None
    assert r.path_length > np.hypot(12 - 0.7667, 10 - 0.7667)  # no shorter than the straight line
    assert r.min_clearance >= 0.0 and r.median_step_ms <= r.p99_step_ms <= r.max_step_ms
    with pytest.raises(ValueError, match="unknown escape"):
        run_pair("paper", 1, "single_integrator", "exact_guard", "bogus")
    with pytest.raises(ValueError, match="unknown set"):
        bakeoff(["exact_guard"], ["none"], ["nowhere"])
