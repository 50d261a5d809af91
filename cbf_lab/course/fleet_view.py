"""Notebook 11's helpers: the fleet study's stored files, pictures of fleet runs, and the swap panel.

- :func:`load_study`: the fleet study (:mod:`cbf_lab.study.fleet`) as stored in
  ``data/study/fleet/``: its ``fleet.json`` when the study has finished, else the runs of its
  partial JSON-lines files (a study still running, or cut off), so that a notebook reads
  whatever is there and a rerun after the full results land changes only numbers;
- :func:`fig_pair_clearance`, :func:`fig_snapshots`: a fleet run's smallest pair clearance over
  time, and its bodies at chosen times (:func:`cbf_lab.output.fleet_animation.draw_fleet`);
- :func:`swap_view` and :func:`swap_panel`: pick N, the mode and the seed of an antipodal swap,
  see the run (one :class:`cbf_lab.course.panel.Panel`).
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any, NamedTuple, Sequence

import ipywidgets as widgets
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch

from cbf_lab.errors import ArgumentError, RecordError
from cbf_lab.fleet import simulate_fleet
from cbf_lab.fleet.bodies import body_clearance, pad_bodies, place
from cbf_lab.fleet.generators import swap
from cbf_lab.fleet.pairwise import exact_terms
from cbf_lab.fleet.scene import Fleet
from cbf_lab.fleet.modes import MODES
from cbf_lab.fleet.record import FleetRecord
from cbf_lab.output.fleet_animation import draw_fleet
from cbf_lab.params import DATA_DIR
from cbf_lab.study.fleet import FLEET_NS, FLEET_SEEDS, SCENES, FleetStudy, fleet_tasks, read_partial
from cbf_lab.course.panel import Panel

__all__ = ["STUDY_DIR", "load_study", "PairRate", "pair_rate", "fig_study", "fig_pair_clearance", "fig_snapshots", "SwapView", "swap_view", "swap_panel",
           "PANEL_NS"]

#: Where the fleet study's files are shipped.
STUDY_DIR = DATA_DIR / "study" / "fleet"
#: The robot counts the panel offers (run live: the larger ones take seconds).
PANEL_NS = (2, 4, 8, 16)
_KEY = ("scene", "seed", "n", "mode", "dynamics", "t_max", "sensing")


def _partial_meta(rows: list[dict]) -> dict:
    def values(key: str) -> list:
        return sorted({r[key] for r in rows})

    planned = len(fleet_tasks(FLEET_SEEDS, FLEET_NS, MODES, SCENES))
    first = rows[0] if rows else {"dynamics": "single_integrator", "t_max": 60.0, "sensing": 5.0}
    return {"seeds": values("seed"), "ns": values("n"), "modes": [m for m in MODES if m in values("mode")],
            "scenes": [s for s in SCENES if s in values("scene")], "dynamics": first["dynamics"],
            "t_max": first["t_max"], "sensing_m": first["sensing"], "runs": len(rows), "runs_planned": planned,
            "partial": True}


def load_study(folder: str | Path | None = None) -> FleetStudy | None:
    """The fleet study stored in ``folder`` (default :data:`STUDY_DIR`), or None when nothing is there.

    Parameters
    ----------
    folder : path or None
        A folder with ``fleet.json`` (the finished study, :meth:`FleetStudy.save`) or ``*.jsonl``
        partial files (one run per line, :func:`cbf_lab.study.fleet.read_partial`).

    Returns
    -------
    FleetStudy or None
        From ``fleet.json`` if present (``meta["partial"]`` False); else from every partial
        file's runs, each run once (``meta["partial"]`` True, ``runs_planned`` the default
        grid's); None when the folder holds neither.

    Raises
    ------
    RecordError
        ``fleet.json`` is not JSON or lacks ``meta`` or ``rows``, or a run lacks a key of the grid.
    """
    folder = STUDY_DIR if folder is None else Path(folder)
    done = folder / "fleet.json"
    if done.is_file():
        try:
            doc = json.loads(done.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            raise RecordError(done.name, f"is not JSON ({error})") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("meta"), dict) or not isinstance(doc.get("rows"), list):
            raise RecordError(done.name, "needs a 'meta' object and a 'rows' list (FleetStudy.save writes them)")
        rows, meta = doc["rows"], dict(doc["meta"], partial=False)
    else:
        seen: dict[tuple, dict] = {}
        for path in sorted(folder.glob("*.jsonl")):
            for row in read_partial(path):
                missing = [k for k in _KEY if k not in row]
                if missing:
                    raise RecordError(path.name, f"a run has no {missing[0]!r}")
                seen.setdefault(tuple(row[k] for k in _KEY), row)
        if not seen:
            return None
        rows = list(seen.values())
        meta = _partial_meta(rows)
    for row in rows:
        if not isinstance(row, dict) or any(k not in row for k in _KEY):
            raise RecordError(done.name, f"a run lacks one of {', '.join(_KEY)}")
    return FleetStudy(rows, meta)


class PairRate(NamedTuple):
    """What :func:`pair_rate` returns (metres and m/s)."""

    h: float
    """The pair's exact barrier h_ij (the smallest of its exact rows: the bodies' distance)."""
    rate_i: float
    """dh/dx_i xdot_i: the part of dh/dt that robot i's own motion makes."""
    rate_j: float
    """dh/dx_j xdot_j: the part robot j's motion makes (to robot i, a moving obstacle's dh/dt)."""
    finite_difference: float
    """(h(x + eps xdot) - h(x)) / eps along both robots' recorded velocities, the exact clearance."""


def pair_rate(fleet: Fleet, record: FleetRecord, k: int, i: int, j: int, eps: float = 1e-6) -> PairRate:
    """How fast the exact barrier of robots i and j changes at step k, split between the two robots.

    Parameters
    ----------
    fleet : Fleet
        The scene of ``record``.
    record : FleetRecord
    k : int
        A step, 0 <= k < K - 1 (the velocity is the recorded pose change over the step).
    i, j : int
        Two different robots.
    eps : float
        Step of the finite difference along the velocities, s.

    Returns
    -------
    PairRate
        ``rate_i + rate_j`` is the chain rule through both robots' poses (the library's exact rows
        :func:`cbf_lab.fleet.pairwise.exact_terms`); ``finite_difference`` measures the same rate on
        the exact clearance (:func:`cbf_lab.fleet.bodies.body_clearance`).

    Raises
    ------
    ArgumentError
        ``k`` out of range or ``i == j``.
    """
    if not 0 <= k < len(record.t) - 1:
        raise ArgumentError("pair_rate()", "k", k, f"must be a step in 0..{len(record.t) - 2}")
    if i == j or not (0 <= i < record.n and 0 <= j < record.n):
        raise ArgumentError("pair_rate()", "(i, j)", (i, j), f"must be two different robots of {record.n}")
    bodies = [fleet.robots[i].body, fleet.robots[j].body]
    pad = pad_bodies(bodies, [b.points() for b in bodies])
    poses = record.poses[k][[i, j]]
    xdot = (record.poses[k + 1][[i, j]] - poses) / record.dt
    terms = exact_terms(place(pad.parts, poses), place(pad.points, poses), pad.point_valid, poses, np.array([0]),
                        np.array([1]), pad.parts_valid)
    r = int(np.argmin(terms.h))
    src, tgt = int(terms.src[r]), int(terms.tgt[r])
    rate = {src: float(terms.dp_src[r] @ xdot[src, :2] + terms.dth_src[r] * xdot[src, 2]),
            tgt: float(terms.dp_tgt[r] @ xdot[tgt, :2] + terms.dth_tgt[r] * xdot[tgt, 2])}

    def clearance(p: np.ndarray) -> float:
        placed = place(pad.parts, p)
        return float(body_clearance(placed[:1], placed[1:])[0])

    fd = (clearance(poses + eps * xdot) - clearance(poses)) / eps
    return PairRate(float(terms.h[r]), rate[0], rate[1], fd)


def _figure(width: float, height: float, ncols: int = 1) -> tuple[Figure, list]:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, [fig.add_subplot(1, ncols, k + 1) for k in range(ncols)]


def fig_study(study: FleetStudy, scene: str = "swap") -> Figure:
    """The study's rates, time to goal and step time against N, one line per mode.

    Parameters
    ----------
    study : FleetStudy
    scene : str
        ``"swap"`` (the default) or ``"doorway"``.

    Returns
    -------
    Figure
        Four panels: success and safety rate, mean time to goal (s), pooled median controller time
        per agent-step (ms, the 1 ms target dashed); one legend below them for every mode and the target.
    """
    table = [r for r in study.table() if r["scene"] == scene]
    fig = Figure(figsize=(12.0, 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    panels = [("success", "success rate", "fraction of robots"), ("safety", "safety rate", "fraction of robots"),
              ("time_to_goal_s", "time to goal", "mean over arrived robots (s)"),
              ("step_ms_median", "controller time", "median per agent-step (ms)")]
    for k, (key, title, ylabel) in enumerate(panels):
        ax = fig.add_subplot(1, 4, k + 1)
        for mode in MODES:
            rs = [r for r in table if r["mode"] == mode and r[key] is not None]
            if rs:
                ax.plot([r["n"] for r in rs], [r[key] for r in rs], "o-", ms=3, label=mode)
        if key == "step_ms_median":
            ax.axhline(1.0, color="0.5", lw=0.8, ls="--", label="target: 1 ms")
        if key in ("success", "safety"):
            ax.set_ylim(-0.03, 1.03)
        ax.set_xscale("log", base=2)
        ns = sorted({r["n"] for r in table})
        ax.set_xticks(ns, [str(n) for n in ns])
        ax.minorticks_off()
        ax.set_xlabel("N (robots)")
        ax.set_ylabel(ylabel)
        ax.set_title(f"{scene}: {title}", fontsize=9)
    handles: dict[str, Any] = {}
    for ax in fig.axes:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, handle)
    fig.legend(list(handles.values()), list(handles), fontsize=8, loc="outside lower center", ncols=len(handles))
    return fig


def fig_pair_clearance(records: dict[str, FleetRecord], title: str) -> Figure:
    """The smallest exact clearance over all robot pairs against time, one line per run.

    Parameters
    ----------
    records : dict of str to FleetRecord
        Label -> run (each with at least two robots).
    title : str

    Returns
    -------
    Figure
        Clearance (m) against t (s), the collision level 0 m dashed; a run's first collision marked.
    """
    fig, (ax,) = _figure(8.0, 3.6)
    for label, rec in records.items():
        line, = ax.plot(rec.t, rec.pair_clearance, lw=1.4, label=label)
        hit = [k for k in rec.first_collision if k >= 0]
        if hit:
            k = min(hit)
            ax.plot(rec.t[k], rec.pair_clearance[k], "x", color=line.get_color(), ms=9, mew=2,
                    label=f"{label}: first collision (t = {rec.t[k]:.1f} s)")
    ax.axhline(0.0, color="k", lw=0.8, ls="--", label="collision level (0 m)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("smallest pair clearance (m)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    return fig


def fig_snapshots(records: Sequence[FleetRecord], times: Sequence[float], titles: Sequence[str] | None = None,
                  size: float = 3.4) -> Figure:
    """A grid of fleet snapshots: one row per run, one column per time (the nearest recorded state).

    Parameters
    ----------
    records : sequence of FleetRecord
    times : sequence of float
        Seconds; a time after a run's end shows its last state.
    titles : sequence of str or None
        One per run (default: scene and mode).
    size : float
        Inches per panel.

    Returns
    -------
    Figure
        One extent for every panel (all runs' poses and goals). A run of the ``disc`` mode also
        shows each robot's circumscribed disc (dashed). Bodies (blue; red from a robot's first collision on), trails, goals (x) and obstacles (grey).
    """
    titles = list(titles) if titles is not None else [f"{r.scene} ({r.mode})" for r in records]
    pts = np.concatenate([np.concatenate((r.poses[..., :2].reshape(-1, 2), r.goals)) for r in records])
    lo, hi = pts.min(axis=0) - 1.5, pts.max(axis=0) + 1.5
    aspect = float((hi - lo)[1] / (hi - lo)[0])
    fig = Figure(figsize=(size * len(times), (size * aspect + 0.6) * len(records)), layout="constrained")
    FigureCanvasAgg(fig)
    for row, rec in enumerate(records):
        for col, t in enumerate(times):
            ax = fig.add_subplot(len(records), len(times), row * len(times) + col + 1)
            k = int(min(len(rec.t) - 1, np.searchsorted(rec.t, t - 1e-9)))
            draw_fleet(ax, rec, k, trail=len(rec.t))
            _draw_discs(ax, rec, k)
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_aspect("equal")
            ax.set_xlabel("x (m)", fontsize=8)
            ax.set_ylabel("y (m)", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.set_title(f"{titles[row]}, t = {rec.t[k]:.1f} s", fontsize=8)
    _legend(fig, any(r.mode == "disc" for r in records))
    return fig


def _draw_discs(ax, rec: FleetRecord, k: int) -> None:
    """Each robot's circumscribed disc at state k (dashed), for a run of the ``disc`` mode only."""
    if rec.mode != "disc":
        return
    for r in range(rec.n):
        radius = float(np.hypot(*rec.vertices[r, :rec.n_vertices[r]].T).max())
        ax.add_patch(Circle(rec.poses[k, r, :2], radius, fill=False, ls="--", lw=0.7, color="tab:purple"))


def _legend(fig: Figure, disc: bool = False) -> None:
    """One legend entry for every kind of mark :func:`draw_fleet` draws (proxies: it draws patches without labels)."""
    handles = [Patch(facecolor="tab:blue", edgecolor="k", alpha=0.8, label="robot body (L)"),
               Patch(facecolor="tab:red", edgecolor="k", alpha=0.8, label="robot after a collision"),
               Line2D([], [], color="tab:blue", lw=0.6, alpha=0.5, label="trail"),
               Line2D([], [], ls="none", marker="x", color="0.3", ms=4, label="goal"),
               Patch(facecolor="0.75", edgecolor="0.4", label="obstacle")]
    if disc:
        handles.append(Line2D([], [], ls="--", lw=0.7, color="tab:purple", label="circumscribed disc (the rows' body)"))
    fig.legend(handles=handles, fontsize=7, loc="outside lower center", ncols=len(handles))


class SwapView(NamedTuple):
    """What :func:`swap_view` returns: the run and its figure."""

    record: FleetRecord
    figure: Figure


def swap_view(n: int, mode: str, seed: int, t_max: float = 40.0) -> SwapView:
    """The antipodal swap of ``n`` L's (:func:`cbf_lab.fleet.generators.swap`) under ``mode``, drawn.

    Parameters
    ----------
    n : int
        Robots (1..64).
    mode : str
        One of :data:`cbf_lab.fleet.modes.MODES`.
    seed : int
        The swap's seed (headings and jitter), >= 0.
    t_max : float
        Horizon, s.

    Returns
    -------
    SwapView
        The record, and a figure: the last state with every trail (left), the smallest pair
        clearance over time (right); the title gives the success and safety counts.

    Raises
    ------
    ArgumentError
        ``n`` or ``seed`` out of range, or an unknown mode.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= 64:
        raise ArgumentError("swap_view()", "n", n, "must be an integer in 1..64")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ArgumentError("swap_view()", "seed", seed, "must be an integer >= 0")
    rec = simulate_fleet(swap(int(n), int(seed), t_max=t_max), mode=mode)
    fig, (ax_map, ax_c) = _figure(11.0, 4.8, 2)
    draw_fleet(ax_map, rec, len(rec.t) - 1, trail=len(rec.t))
    _draw_discs(ax_map, rec, len(rec.t) - 1)
    ax_map.set_aspect("equal")
    ax_map.set_xlabel("x (m)")
    ax_map.set_ylabel("y (m)")
    ax_map.set_title(f"last state, t = {rec.t[-1]:.1f} s", fontsize=9)

    if n > 1:
        ax_c.plot(rec.t, rec.pair_clearance, lw=1.2, label="smallest pair clearance")
    ax_c.axhline(0.0, color="k", lw=0.8, ls="--", label="collision level (0 m)")
    ax_c.set_xlabel("t (s)")
    ax_c.set_ylabel("clearance (m)")
    ax_c.set_title("the closest two robots", fontsize=9)
    ax_c.legend(fontsize=8)
    safe = int((~rec.collided).sum())
    _legend(fig, mode == "disc")
    fig.suptitle(f"swap of {n} ({mode}, seed {seed}): {int((rec.reached & ~rec.collided).sum())}/{n} succeeded, "
                 f"{safe}/{n} safe", fontsize=10)
    return SwapView(rec, fig)


class SwapPanel(Panel):
    """The panel of :func:`swap_panel`; ``record`` is the latest run."""

    @property
    def record(self) -> FleetRecord | None:
        return None if self.result is None else self.result.record


def swap_panel(n: int = 4, mode: str = MODES[0], seed: int = 0, t_max: float = 40.0) -> SwapPanel:
    """Pick N (:data:`PANEL_NS`), the mode and the seed of an antipodal swap; see the run (:func:`swap_view`)."""
    style, layout = {"description_width": "6em"}, widgets.Layout(width="30em")
    controls = {
        "n": widgets.Dropdown(options=list(PANEL_NS), value=n, description="robots N", style=style, layout=layout),
        "mode": widgets.Dropdown(options=list(MODES), value=mode, description="mode", style=style, layout=layout),
        "seed": widgets.IntSlider(value=seed, min=0, max=19, description="seed", continuous_update=False,
                                  style=style, layout=layout),
    }
    return SwapPanel(functools.partial(swap_view, t_max=t_max), controls)
