"""The bake-off's tables: per robot model apart, and the failed runs with the pairs that solve them."""

from __future__ import annotations

import math

import pytest

from cbf_lab.study.bakeoff import BakeoffResult, BakeoffRun

pytestmark = pytest.mark.numbers  # reads aggregated floats


def _run(seed: int, dyn: str, pair: str, outcome: str, clearance: float = 0.1) -> BakeoffRun:
    method, escape = pair.split("+")
    arrived = outcome == "arrived"
    return BakeoffRun(set="study", seed=seed, dynamics=dyn, method=method, escape=escape, outcome=outcome,
                      outcome_step=100 if arrived else 200, min_clearance=clearance,
                      arrival_time=10.0 if arrived else None, path_length=12.0, median_step_ms=0.5,
                      p99_step_ms=4.0, max_step_ms=9.0, loop_outcome=outcome)


@pytest.fixture
def result() -> BakeoffResult:
    runs = [
        _run(1, "unicycle", "exact_guard+planner", "arrived"),
        _run(1, "unicycle", "M24+none", "timed_out"),
        _run(2, "unicycle", "exact_guard+planner", "timed_out"),
        _run(2, "unicycle", "M24+none", "arrived"),
        _run(3, "single_integrator", "exact_guard+planner", "infeasible"),
        _run(3, "single_integrator", "M24+none", "deadlocked"),
    ]
    return BakeoffResult(runs, ["exact_guard+planner", "M24+none"],
                         {"params": "paper", "t_max": 20.0, "dt": 0.1, "backend": "serial", "workers": 1,
                          "wall_time_s": 1.0, "backup": "brake_turn"})


def test_table_per_robot_counts_only_that_robot(result):
    uni = {r["pair"]: r for r in result.table("study", "unicycle")}
    si = {r["pair"]: r for r in result.table("study", "single_integrator")}
    assert uni["exact_guard+planner"]["runs"] == 2 and uni["exact_guard+planner"]["arrived"] == 1
    assert uni["exact_guard+planner"]["timed_out_moving"] == 1
    assert si["exact_guard+planner"]["runs"] == 1 and si["exact_guard+planner"]["infeasible"] == 1
    assert si["M24+none"]["deadlocked"] == 1 and si["M24+none"]["arrived"] == 0
    both = {r["pair"]: r for r in result.table("study")}
    assert both["M24+none"]["runs"] == 3 and both["M24+none"]["arrived"] == 1
    assert math.isclose(both["M24+none"]["time_to_goal_s"], 10.0)


def test_failures_name_the_pairs_that_arrive_on_them(result):
    fails = {f["pair"]: f for f in result.failures("study")}
    planner = fails["exact_guard+planner"]
    assert planner["failed"] == [(2, "unicycle", "timed_out"), (3, "single_integrator", "infeasible")]
    assert planner["by"] == {(2, "unicycle"): ["M24+none"], (3, "single_integrator"): []}
    assert planner["solved"] == 1
    assert fails["M24+none"]["solved"] == 1  # seed 1 arrives under the planner, seed 3 under none


def test_markdown_has_robot_tables_and_the_failure_section(result):
    md = result.markdown()
    assert "## The 3 study seeds" in md
    assert "### Unicycle runs (2)" in md and "### Single-integrator runs (1)" in md
    assert "| exact_guard+planner | 2 | 1 | 2 U timed_out (M24+none); 3 SI infeasible (none) |" in md
    assert "p99 step (ms)" in md and "p95" not in md
