"""Notebook 11's helpers (cbf_lab.course.fleet_view): the stored study, the pair rate through both robots,
the pictures and the swap panel, headless."""

from __future__ import annotations

import json

import numpy as np
import pytest
from matplotlib.figure import Figure

from cbf_lab.course import fleet_view as fv
from cbf_lab.errors import ArgumentError, RecordError
from cbf_lab.fleet import simulate_fleet
from cbf_lab.fleet.generators import swap
from cbf_lab.study.fleet import run_fleet_task
from tolerances import CROSS_PATH_ATOL, REFERENCE_ATOL

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

#: The chain rule against a finite difference of step 1e-6 s: the difference's own error.
FD_ATOL = 1e-6


@pytest.fixture(scope="module")
def head_on():
    fleet = swap(2, 0, "unicycle", radius=4.0, t_max=6.0)
    return fleet, simulate_fleet(fleet, mode="exact-reciprocal", resolve="none")


@pytest.fixture(scope="module")
def rows():
    return [run_fleet_task(("swap", seed, 2, mode, "single_integrator", 20.0, 5.0))
            for seed in (0, 1) for mode in ("exact-reciprocal", "disc")]


def test_the_pair_rate_is_the_chain_rule_through_both_robots(head_on) -> None:
    fleet, rec = head_on
    for k in (5, 15, 25):
        rate = fv.pair_rate(fleet, rec, k, 0, 1)
        if rate.h < 0.5:  # the record's clearance is exact below 0.5 m (a lower bound above)
            assert rate.h == pytest.approx(rec.pair_clearance[k], abs=REFERENCE_ATOL)
        assert abs(rate.rate_i + rate.rate_j - rate.finite_difference) < FD_ATOL
        swapped = fv.pair_rate(fleet, rec, k, 1, 0)
        assert swapped.rate_i == pytest.approx(rate.rate_j, abs=CROSS_PATH_ATOL)
    assert rate.rate_j < 0.0  # the other robot closes in: robot 0's dh/dt is negative


def test_the_pair_rate_refuses_a_bad_step_or_pair(head_on) -> None:
    fleet, rec = head_on
    with pytest.raises(ArgumentError, match="k"):
        fv.pair_rate(fleet, rec, len(rec.t) - 1, 0, 1)
    with pytest.raises(ArgumentError, match="two different robots"):
        fv.pair_rate(fleet, rec, 0, 1, 1)


def test_no_study_files_give_none(tmp_path) -> None:
    assert fv.load_study(tmp_path) is None


def test_a_partial_study_is_read_once_per_run(tmp_path, rows) -> None:
    lines = [json.dumps(r) for r in rows]
    (tmp_path / "a.jsonl").write_text("\n".join(lines + lines[:1]) + "\n{\"scene\": \"sw", encoding="utf-8")
    (tmp_path / "b.jsonl").write_text(lines[1] + "\n", encoding="utf-8")
    study = fv.load_study(tmp_path)
    assert study.meta["partial"] and study.meta["runs"] == len(rows) == len(study.rows)
    assert study.meta["modes"] == ["exact-reciprocal", "disc"] and study.meta["ns"] == [2]
    table = study.table()
    assert {(r["mode"], r["runs"]) for r in table} == {("exact-reciprocal", 2), ("disc", 2)}
    assert "of " + str(study.meta["runs_planned"]) + " runs" in study.markdown()


def test_the_finished_study_wins_over_partial_files(tmp_path, rows) -> None:
    (tmp_path / "runs.jsonl").write_text(json.dumps(rows[0]) + "\n", encoding="utf-8")
    meta = {"seeds": [0, 1], "ns": [2], "modes": ["exact-reciprocal", "disc"], "scenes": ["swap"],
            "dynamics": "single_integrator", "t_max": 20.0, "sensing_m": 5.0, "runs": 4, "runs_planned": 4}
    (tmp_path / "fleet.json").write_text(json.dumps({"meta": meta, "rows": rows}), encoding="utf-8")
    study = fv.load_study(tmp_path)
    assert not study.meta["partial"] and len(study.rows) == 4


@pytest.mark.parametrize("text, why", [("{not json", "not JSON"), ('{"meta": {}}', "rows"),
                                       ('{"meta": {}, "rows": [{"scene": "swap"}]}', "lacks")])
def test_a_broken_fleet_json_is_refused_naming_the_file(tmp_path, text, why) -> None:
    (tmp_path / "fleet.json").write_text(text, encoding="utf-8")
    with pytest.raises(RecordError, match=why) as err:
        fv.load_study(tmp_path)
    assert "fleet.json" in str(err.value)


def test_a_partial_run_without_a_grid_key_is_refused(tmp_path) -> None:
    (tmp_path / "runs.jsonl").write_text('{"scene": "swap", "seed": 0}\n', encoding="utf-8")
    with pytest.raises(RecordError, match="runs.jsonl"):
        fv.load_study(tmp_path)


def _labelled(fig: Figure) -> None:
    for ax in fig.axes:
        assert ax.get_title() and ax.get_xlabel() and ax.get_ylabel()


def test_the_figures_are_titled_and_labelled(tmp_path, rows, head_on) -> None:
    (tmp_path / "runs.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n", encoding="utf-8")
    fig = fv.fig_study(fv.load_study(tmp_path))
    assert len(fig.axes) == 4
    _labelled(fig)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["exact-reciprocal", "disc", "target: 1 ms"]
    _, rec = head_on
    fig = fv.fig_pair_clearance({"a": rec}, "head-on")
    _labelled(fig)
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == ["a", "collision level (0 m)"]
    fig = fv.fig_snapshots([rec, rec], [0.0, 1.0, 99.0])
    assert len(fig.axes) == 6
    _labelled(fig)
    assert fig.axes[2].get_title().endswith(f"t = {rec.t[-1]:.1f} s")  # a time after the end: the last state
    assert fig.axes[0].get_xlim() == fig.axes[5].get_xlim()
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "goal" in labels and "trail" in labels and not any("disc" in t for t in labels)
    disc = simulate_fleet(swap(2, 0, t_max=2.0), mode="disc")
    labels = [t.get_text() for t in fv.fig_snapshots([disc], [0.0]).legends[0].get_texts()]
    assert any("circumscribed disc" in t for t in labels)


def test_the_swap_view_and_panel(monkeypatch) -> None:
    view = fv.swap_view(2, "disc", 1, t_max=3.0)
    assert view.record.mode == "disc" and view.record.n == 2 and isinstance(view.figure, Figure)
    assert view.figure.get_suptitle().startswith("swap of 2 (disc, seed 1): ")
    for bad in (0, 65, 2.0, True):
        with pytest.raises(ArgumentError, match="n"):
            fv.swap_view(bad, "disc", 0)
    with pytest.raises(ArgumentError, match="seed"):
        fv.swap_view(2, "disc", -1)
    with pytest.raises(ArgumentError, match="mode"):
        fv.swap_view(2, "discs", 0)
    panel = fv.swap_panel(n=2, mode="disc", seed=0, t_max=3.0)
    assert panel.runs == 1 and panel.record.mode == "disc"
    panel.controls["mode"].value = "exact-reciprocal"
    assert panel.runs == 2 and panel.record.mode == "exact-reciprocal"
    assert panel.output.outputs[0]["data"]["image/png"]
    assert all(not getattr(c, "continuous_update", False) for c in panel.controls.values())
