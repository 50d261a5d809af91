"""The sampling study (cbf_lab.study: methods, runner, results): identical serially, on a process pool
and on Dask; its table, files and CLI; the spacing option it relies on; and the saved results of the full study."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from cbf_lab.barriers.cbf import SampledCBF, boundary_length
from cbf_lab.cli import main
from cbf_lab.dynamics import SingleIntegrator
from cbf_lab.errors import ScenarioError
from cbf_lab.study.generator import SEED_SET, load_seed_set
from cbf_lab.params import DATA_DIR, load_params
from cbf_lab.geometry.shapes import Circle, Rectangle, paper_L
from cbf_lab.study.methods import DEFAULT_METHODS, NAMED_METHODS, Method
from cbf_lab.study.results import PENETRATION_TOL, RunResult, StudyResult
from cbf_lab.study.runner import run_one, sampling_study
from cbf_lab.verdict import COLLISION_TOL

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

PAIRS = [(0, "single_integrator"), (1, "unicycle"), (4, "single_integrator")]
METHODS_SMALL = ["M8", "exact"]
T_MAX = 2.5  # s: 25 steps, enough to differ between methods and cheap
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
RESULTS = DATA_DIR / "study" / "results"


@pytest.fixture(scope="module")
def serial() -> StudyResult:
    return sampling_study(PAIRS, METHODS_SMALL, n_jobs=1, progress=False, t_max=T_MAX)


def test_serial_rows_in_task_order(serial):
    assert [(r.seed, r.dynamics, r.method) for r in serial.runs] == [
        (s, d, m) for s, d in PAIRS for m in METHODS_SMALL]
    assert serial.meta["backend"] == "serial" and serial.meta["t_max"] == T_MAX
    for r in serial.runs:
        assert r.outcome in ("arrived", "collided", "timed_out", "infeasible", "solver_failure")
        assert r.collided == (r.min_clearance < -COLLISION_TOL)  # the verdict, and nothing else, says collided
        assert r.loop_outcome in ("arrived", "timed_out", "infeasible", "solver_failure")
        assert 0 < r.steps <= 25 and r.median_step_ms > 0 and math.isfinite(r.min_clearance)


def test_process_pool_is_bit_identical(serial):
    pooled = sampling_study(PAIRS, METHODS_SMALL, n_jobs=2, progress=False, t_max=T_MAX)
    assert pooled.meta["backend"] == "process pool" and pooled.meta["workers"] == 2
    assert pooled.identity() == serial.identity()


def test_dask_local_cluster_is_bit_identical(serial):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        on_dask = sampling_study(PAIRS, METHODS_SMALL, client=client, progress=False, t_max=T_MAX)
    assert on_dask.meta["backend"] == "dask" and on_dask.meta["workers"] == 2
    assert on_dask.identity() == serial.identity()


def test_dask_scheduler_address(serial):
    """A scheduler address (as --scheduler takes it): the study opens and closes its own Client."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tcp://127.0.0.1:")
        on_dask = sampling_study(PAIRS[:1], METHODS_SMALL, client=address, progress=False, t_max=T_MAX)
    assert on_dask.identity() == serial.identity()[: len(METHODS_SMALL)]


def test_run_one_is_the_worker(serial):
    r = run_one(1, "unicycle", "exact", t_max=T_MAX)
    assert r.identity() == serial.runs[3].identity()


# ------------------------------------------------------------ table and files
def test_table_counts(serial):
    table = serial.table()
    assert [t["method"] for t in table] == METHODS_SMALL
    for t in table:
        runs = serial.of(t["method"])
        assert t["runs"] == len(PAIRS) == (t["arrived"] + t["collided"] + t["stalled"] + t["infeasible"]
                                           + t["solver_failure"] + t["deadlocked"])
        assert t["collided"] == sum(r.min_clearance < -COLLISION_TOL for r in runs)
        assert t["penetrating"] == sum(r.min_clearance < -PENETRATION_TOL for r in runs)
        assert t["worst_clearance"] == min(r.min_clearance for r in runs)
        assert t["median_step_ms"] > 0
    by_dyn = serial.table(by_dynamics=True)
    assert {(t["method"], t["dynamics"]) for t in by_dyn} == {
        (m, d) for m in METHODS_SMALL for d in ("single_integrator", "unicycle")}
    assert sum(t["runs"] for t in by_dyn) == len(serial.runs)
    md = serial.markdown()
    assert "| M8 | 3 |" in md and "## Collided runs" in md


def test_save_and_load(serial, tmp_path):
    paths = serial.save(tmp_path / "out")
    assert {p.name for p in paths.values()} == {"study.md", "study.json", "study.png"}
    assert paths["png"].read_bytes()[:8] == PNG_MAGIC
    data = json.loads(paths["json"].read_text())
    assert set(data) == {"meta", "methods", "table", "table_by_dynamics", "runs"}
    back = StudyResult.load(tmp_path / "out")
    assert back.identity() == serial.identity() and back.methods == serial.methods
    assert [r.median_step_ms for r in back.runs] == [r.median_step_ms for r in serial.runs]


def test_cli_writes_the_study(tmp_path, serial, capsys):
    seeds = tmp_path / "seeds.toml"
    seeds.write_text("single_integrator = [0, 4]\nunicycle = [1]\n")
    out = tmp_path / "study"
    status = main(["study", "sampling", "--out", str(out), "--seeds", str(seeds), "--methods", "M8,exact",
                   "--t-max", str(T_MAX), "--n-jobs", "1", "--no-progress"])
    assert status == 0
    for name in ("study.md", "study.json", "study.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0
    printed = capsys.readouterr().out
    assert "| method | runs | arrived | collided | stalled (timed out) |" in printed and "wrote study.md" in printed
    # seed file order is by seed: 0 (si), 1 (uni), 4 (si) -- the same tasks as the fixture
    assert StudyResult.load(out / "study.json").identity() == serial.identity()


@pytest.mark.parametrize("argv, match", [
    (["--methods", "M8,bogus"], "unknown method 'bogus'"),
    (["--seeds", "missing.toml"], "seed-set file not found"),
    (["--t-max", "-1"], "--t-max -1.0: the horizon must be a positive finite number of seconds; e.g. 20"),
    (["--n-jobs", "0"], "--n-jobs 0: the number of worker processes must be a positive integer"),
])
def test_cli_errors(tmp_path, capsys, argv, match):
    status = main(["study", "sampling", "--out", str(tmp_path), "--no-progress", *argv])
    assert status == 2
    assert match in capsys.readouterr().err


def test_cli_unknown_study(capsys):
    with pytest.raises(SystemExit):
        main(["study", "sideways", "--out", "x"])
    assert "invalid choice" in capsys.readouterr().err


# ------------------------------------------------------------ arguments
def test_method_names():
    assert Method.parse("M24") == Method(M=24) and Method(M=24).overrides() == {"cbf": "sampled", "M": 24}
    assert Method.parse("M7").overrides() == {"cbf": "sampled", "M": 7}
    assert Method.parse("spacing0.05").overrides() == {"cbf": "sampled", "spacing": 0.05}
    assert Method.parse("exact") == Method("exact") and Method("exact").overrides() == {"cbf": "exact"}
    assert Method.parse("exact_guard0.02").overrides() == {"cbf": "exact", "discrete_guard": 0.02}
    assert Method.parse("exact_guard") == Method("exact", guard=True)  # sized per scenario by method_params
    assert Method("exact", guard=True).overrides() == {"cbf": "exact"}
    assert set(DEFAULT_METHODS) <= set(NAMED_METHODS.values())
    assert [m.label for m in DEFAULT_METHODS] == ["M8", "M16", "M24", "M48", "spacing0.1", "exact", "exact_guard"]
    for label in ("M8", "M24", "spacing0.1", "spacing2", "spacing0.00001", "exact", "exact_guard", "exact_guard0.02"):
        assert Method.parse(label).label == label and Method.parse(Method.parse(label)) == Method.parse(label)
    for bad in ("M2", "m24", "M", "M2.5", "spacing0", "spacing-1", "spacing1e-3", "spacing", "exact_guard0",
                "exact_guard-1", "sampled", "", 24, None):
        with pytest.raises(ValueError, match="unknown method|must be a string"):
            Method.parse(bad)


@pytest.mark.parametrize("kwargs, match", [
    ({}, "exactly one of M and spacing"),
    ({"M": 8, "spacing": 0.1}, "exactly one of M and spacing"),
    ({"M": 2}, "M must be an integer >= 3"),
    ({"M": 8.0}, "M must be an integer >= 3"),
    ({"M": True}, "M must be an integer >= 3"),
    ({"spacing": 0.0}, "spacing must be a positive finite"),
    ({"spacing": math.nan}, "spacing must be a positive finite"),
    ({"spacing": math.inf}, "spacing must be a positive finite"),
    ({"M": 8, "guard": True}, "a guard is for the exact method only"),
    ({"cbf": "exact", "M": 8}, "the exact method takes no M or spacing"),
    ({"cbf": "exact", "guard": -0.1}, "guard must be True, False or a positive finite"),
    ({"cbf": "exact", "guard": math.nan}, "guard must be True, False or a positive finite"),
    ({"cbf": "exact", "guard": math.inf}, "guard must be True, False or a positive finite"),
    ({"cbf": "sideways"}, "method cbf must be one of sampled, exact"),
])
def test_bad_methods(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Method(**kwargs)


def test_bad_arguments():
    with pytest.raises(TypeError, match="seed must be a non-negative integer"):
        sampling_study([(1.5, "unicycle")], ["M8"], n_jobs=1, progress=False)
    with pytest.raises(TypeError, match="seed must be a non-negative integer"):
        sampling_study([(True, "unicycle")], ["M8"], n_jobs=1, progress=False)
    with pytest.raises(TypeError, match="pairs"):
        sampling_study([3], ["M8"], n_jobs=1, progress=False)
    with pytest.raises(ValueError, match="unknown dynamics"):
        sampling_study([(3, "car")], ["M8"], n_jobs=1, progress=False)
    with pytest.raises(ValueError, match="unknown method 'M8x'"):
        sampling_study(PAIRS, ["M8x"], n_jobs=1, progress=False)
    with pytest.raises(ValueError, match="listed twice"):
        sampling_study(PAIRS, ["M8", "M8"], n_jobs=1, progress=False)
    with pytest.raises(ValueError, match="no methods"):
        sampling_study(PAIRS, [], n_jobs=1, progress=False)
    with pytest.raises(TypeError, match="client must be"):
        sampling_study(PAIRS, ["M8"], client=object(), progress=False, t_max=0.1)


def test_run_result_round_trip():
    r = RunResult(3, "unicycle", "exact", "infeasible", 0, 0, 0.5, 0, 1, math.inf, 2.5, 0.0, 0.0, math.nan)
    d = json.loads(json.dumps(r.to_dict()))
    assert d["min_h"] is None and d["median_step_ms"] is None
    back = RunResult.from_dict(d)
    assert back.identity() == r.identity() and math.isnan(back.median_step_ms)


# ------------------------------------------------------------ sampling by spacing
def test_spacing_sets_points_per_obstacle():
    model = SingleIntegrator((2.0, 2.0))
    circle, rect = Circle(0.85), Rectangle(1.0, 0.5)
    cbf = SampledCBF(model, paper_L(), [circle, rect], M=24, spacing=0.1)
    assert cbf.points_for(circle) == math.ceil(2 * math.pi * 0.85 / 0.1) == 54
    assert cbf.points_for(rect) == 60  # perimeter 6 m, no extra point from rounding
    assert len(cbf.local) == 114 and (cbf.owner == 0).sum() == 54
    assert boundary_length(rect) == (6.0, 4)
    tiny = SampledCBF(model, paper_L(), [Circle(0.01)], spacing=0.1)
    assert tiny.points_for(Circle(0.01)) == 3
    per_edge = SampledCBF(model, paper_L(), [Rectangle(1.0, 0.26)], sampling="per_edge", spacing=0.1)
    assert per_edge.points_for(Rectangle(1.0, 0.26)) == 52  # ceil(5.04 / 0.1) = 51, up to a multiple of 4
    assert SampledCBF(model, paper_L(), [rect], M=24).points_for(rect) == 24  # spacing 0: M


def test_spacing_in_params_and_simulation():
    params = load_params("paper", "single_integrator")
    assert params.spacing == 0.0
    with pytest.raises(ScenarioError, match="spacing"):
        dataclasses.replace(params, spacing=-0.1)
    r = run_one(0, "single_integrator", "spacing0.1", t_max=0.5)
    assert r.points_per_obstacle > 24


# ------------------------------------------------------------ the saved full study
def test_saved_study_results():
    """data/study/results holds the full study over the seed set (what notebook 09 loads)."""
    for name in ("study.md", "study.json", "study.png"):
        assert (RESULTS / name).is_file(), name
    result = StudyResult.load(RESULTS)
    pairs = load_seed_set(SEED_SET)
    assert result.meta["params"] == "paper" and result.meta["t_max"] == 20.0
    assert list(result.methods[:6]) == ["M8", "M16", "M24", "M48", "spacing0.1", "exact"]
    assert [(r.seed, r.dynamics) for r in result.runs[:: len(result.methods)]] == pairs
    table = {t["method"]: t for t in result.table()}
    assert table["exact_guard"]["penetrating"] == 0  # the target: no run below -1e-3 m
    assert table["exact_guard"]["collided"] == 0  # nor below -COLLISION_TOL: the verdict
    assert table["M24"]["collided"] >= table["M24"]["penetrating"] > 0  # every deep run is a collided run
    assert result.meta["collision_tolerance_m"] == COLLISION_TOL  # the saved rows carry the verdict
    assert table["exact_guard"]["worst_clearance"] >= 0.0
    guards = {r.discrete_guard for r in result.of("exact_guard", "unicycle")}
    assert min(guards) == pytest.approx(0.0542, abs=1e-4) and max(guards) <= 0.11
    assert {r.discrete_guard for r in result.of("exact_guard", "single_integrator")} == {0.0}
    assert table["M24"]["penetrating"] > 0 and table["M24"]["worst_clearance"] < -0.05
    worst = [table[m]["worst_clearance"] for m in ("M8", "M16", "M24", "M48")]
    assert worst == sorted(worst)  # denser sampling, smaller gap, never none
    assert table["spacing0.1"]["worst_clearance"] < -PENETRATION_TOL
    # a spot check that the saved rows are what the code computes now
    r0 = result.runs[result.methods.index("exact")]
    again = run_one(r0.seed, r0.dynamics, "exact")
    assert (again.outcome, again.outcome_step, again.steps, again.loop_outcome) == (
        r0.outcome, r0.outcome_step, r0.steps, r0.loop_outcome)
    assert again.min_clearance == pytest.approx(r0.min_clearance, abs=1e-9)
    assert np.isfinite([r.min_clearance for r in result.runs]).all()


def test_process_pool_with_spawn(serial, monkeypatch):
    """The "spawn" start method (taken when the caller has threads) gives the same rows."""
    import multiprocessing

    import cbf_lab.study.runner as study

    monkeypatch.setattr(study, "_pool_context", lambda: multiprocessing.get_context("spawn"))
    spawned = sampling_study(PAIRS[:2], METHODS_SMALL, n_jobs=2, progress=False, t_max=T_MAX)
    assert spawned.identity() == serial.identity()[: 2 * len(METHODS_SMALL)]


def test_a_failing_run_is_named(monkeypatch):
    """A run that raises stops the study with the seed and method in the message (serial and pool)."""
    import cbf_lab.study.runner as study

    def broken(seed, dynamics, method, params="paper", t_max=None, escape="none"):
        raise ArithmeticError("boom")

    monkeypatch.setattr(study, "run_one", broken)
    with pytest.raises(RuntimeError, match=r"seed=0 dynamics=single_integrator method=M8 failed: ArithmeticError: boom"):
        sampling_study(PAIRS, ["M8"], n_jobs=1, progress=False)


def test_bakeoff_runs_on_the_scheduler_it_is_given(tmp_path, capsys):
    """``study bakeoff --scheduler ADDR`` ran locally and said nothing; it runs on that cluster."""
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "b"
    argv = ["study", "bakeoff", "--out", str(out), "--sets", "paper", "--methods", "M8", "--escape", "none",
            "--t-max", "0.5"]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        assert main([*argv, "--scheduler", cluster.scheduler_address]) == 0
    on_dask = json.loads((out / "bakeoff.json").read_text())
    assert on_dask["meta"]["backend"] == "dask" and on_dask["meta"]["workers"] == 1
    assert main([*argv, "--n-jobs", "1"]) == 0
    local = json.loads((out / "bakeoff.json").read_text())
    assert local["meta"]["backend"] == "serial"

    def identity(data):
        return [{k: v for k, v in r.items() if not k.endswith("_ms")} for r in data["runs"]]

    assert identity(on_dask) == identity(local) and len(local["runs"]) == 2
    capsys.readouterr()


def test_scale_opt_methods_run_on_two_study_seeds(tmp_path, capsys):
    """``--methods scale_opt_hull,scale_opt_parts`` parses and runs on two study seeds (one per robot)."""
    seeds = tmp_path / "seeds.toml"
    seeds.write_text("single_integrator = [0]\nunicycle = [1]\n")
    out = tmp_path / "study"
    status = main(["study", "sampling", "--out", str(out), "--seeds", str(seeds), "--methods",
                   "scale_opt_hull,scale_opt_parts", "--t-max", str(T_MAX), "--n-jobs", "1", "--no-progress"])
    assert status == 0
    result = StudyResult.load(out / "study.json")
    assert list(result.methods) == ["scale_opt_hull", "scale_opt_parts"]
    assert len(result.runs) == 4 and {r.method for r in result.runs} == {"scale_opt_hull", "scale_opt_parts"}
    assert "scale_opt_hull" in capsys.readouterr().out
