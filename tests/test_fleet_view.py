"""Notebook 11's helpers (cbf_lab.course.fleet_view): the snapshots and the swap panel, headless."""

from __future__ import annotations

import pytest
from matplotlib.figure import Figure

from cbf_lab.course import fleet_view as fv
from cbf_lab.errors import ArgumentError
from cbf_lab.fleet import simulate_fleet
from cbf_lab.fleet.generators import swap


@pytest.fixture(scope="module")
def head_on():
    return simulate_fleet(swap(2, 0, "unicycle", radius=4.0, t_max=6.0), mode="exact-reciprocal", resolve="none")


def _labelled(fig: Figure) -> None:
    for ax in fig.axes:
        assert ax.get_title() and ax.get_xlabel() and ax.get_ylabel()


def test_the_snapshots_are_titled_and_labelled(head_on) -> None:
    rec = head_on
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
    assert panel.runs == 1 and panel.result.record.mode == "disc"
    panel.controls["mode"].value = "exact-reciprocal"
    assert panel.runs == 2 and panel.result.record.mode == "exact-reciprocal"
    assert panel.output.outputs[0]["data"]["image/png"]
    assert all(not getattr(c, "continuous_update", False) for c in panel.controls.values())
