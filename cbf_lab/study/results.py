"""What the sampling study reports: one :class:`RunResult` per run, and :class:`StudyResult`.

:class:`StudyResult` holds the runs of a study (:func:`cbf_lab.study.runner.sampling_study`)
and gives the aggregate table (:meth:`~StudyResult.table`, Markdown), the figure (worst
exact clearance against M), and the files ``study.md``, ``study.json`` and ``study.png``
(:meth:`~StudyResult.save`, written atomically; :meth:`~StudyResult.load` reads them back).
The verdict of a run is its record's outcome (:func:`cbf_lab.verdict.collision`): "collided"
when its exact clearance went below ``-COLLISION_TOL`` (1e-6 m) at some state, counted as unsafe
whatever the loop did (the loop's ending is kept in ``loop_outcome``). ``penetrating`` (exact
clearance below ``-PENETRATION_TOL`` = 1 mm) is a *depth* statistic beside it, not a verdict.
"""

from __future__ import annotations

import dataclasses
import json
import math
import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cbf_lab.files import write_files
from cbf_lab.params import MODELS
from cbf_lab.study.methods import Method
from cbf_lab.verdict import COLLISION_TOL, row_outcome

__all__ = ["PENETRATION_TOL", "REPLAY_ATOL", "RunResult", "StudyResult", "identities_agree"]

#: Depth statistic, metres: the tables count the runs whose exact clearance goes below minus this
#: ("penetrating", deeper than 1 mm). Not the verdict: a run collided below ``-COLLISION_TOL``.
PENETRATION_TOL = 1e-3

_TIMING_FIELDS = ("median_step_ms",)

#: A run replayed on another machine agrees with a stored one when every label, count and step
#: is equal and every float (metres, m/s, a QP residual) is within this. A closed loop carries
#: the last-bit differences of another CPU's BLAS kernel forward (CONVENTIONS.md, "Numbers across
#: machines"); on one machine a replay is equal bit for bit (:meth:`RunResult.identity`).
REPLAY_ATOL = 1e-9


def identities_agree(a: Sequence[Any], b: Sequence[Any], atol: float = REPLAY_ATOL) -> bool:
    """True when two run identities (tuples of labels, ints and floats) mean the same run.

    Parameters
    ----------
    a, b : sequence
        :meth:`RunResult.identity` or :meth:`cbf_lab.study.bakeoff.BakeoffRun.identity` of two runs.
    atol : float
        Largest difference of two finite floats, in their own units (default :data:`REPLAY_ATOL`).

    Returns
    -------
    bool
        Strings, ints, bools and None equal; floats both NaN, or equal infinities, or within ``atol``.
    """
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        if isinstance(x, float) and isinstance(y, float) and not (isinstance(x, bool) or isinstance(y, bool)):
            if math.isnan(x) or math.isnan(y):
                if not (math.isnan(x) and math.isnan(y)):
                    return False
            elif math.isinf(x) or math.isinf(y):
                if x != y:
                    return False
            elif abs(x - y) > atol:
                return False
        elif type(x) is not type(y) or x != y:
            return False
    return True


@dataclass(frozen=True)
class RunResult:
    """One (scenario, method) run of the study.

    Attributes
    ----------
    seed : int
        Scenario seed.
    dynamics : str
        "single_integrator" or "unicycle".
    method : str
        Method label (:attr:`cbf_lab.study.methods.Method.label`).
    outcome : str
        The record's verdict: "collided" (exact clearance below ``-COLLISION_TOL``; takes
        precedence), "arrived", "timed_out" (stalled while moving), "deadlocked", "infeasible" or
        "solver_failure".
    outcome_step : int
        Step of the outcome (for "collided": the first recorded state in collision).
    steps : int
        Control steps taken.
    min_clearance : float
        Smallest exact clearance over the run and the obstacles, metres (< 0: overlap).
    min_clearance_step : int
        Recorded state at which it occurs.
    min_clearance_obstacle : int
        Obstacle index at which it occurs.
    min_h : float
        Smallest CBF value h the controller saw, metres (inf with no step).
    points_per_obstacle : float
        Mean number of collision points per obstacle (the exact method: obstacle vertices,
        1 per circle).
    max_qp_violation : float
        Largest constraint violation of a QP solution over the run.
    discrete_guard : float
        The discrete-time guard of the exact CBF in this run, metres (0 otherwise).
    median_step_ms : float
        Median controller time per step (rows + QP), milliseconds (wall clock: not part
        of the identity of a run).
    loop_outcome : str
        How the control loop ended (``Record.loop_outcome``): ``outcome`` unless the run collided.
    """

    seed: int
    dynamics: str
    method: str
    outcome: str
    outcome_step: int
    steps: int
    min_clearance: float
    min_clearance_step: int
    min_clearance_obstacle: int
    min_h: float
    points_per_obstacle: float
    max_qp_violation: float
    discrete_guard: float
    median_step_ms: float
    loop_outcome: str = ""

    @property
    def collided(self) -> bool:
        """The verdict: the run's exact clearance went below ``-COLLISION_TOL`` (outcome "collided")."""
        return self.outcome == "collided"

    @property
    def penetrates(self) -> bool:
        """Depth statistic: the exact clearance went below ``-PENETRATION_TOL`` (1 mm; implies ``collided``)."""
        return self.min_clearance < -PENETRATION_TOL

    def identity(self) -> tuple:
        """Every field but the wall-clock timing (equal for equal simulations, bit for bit)."""
        return tuple(getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in _TIMING_FIELDS)

    def agrees_with(self, other: RunResult, atol: float = REPLAY_ATOL) -> bool:
        """The same run to within ``atol`` in every float (a replay on another CPU; :func:`identities_agree`)."""
        return identities_agree(self.identity(), other.identity(), atol)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-ready; non-finite floats become None)."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunResult:
        """Inverse of :meth:`to_dict`.

        A row written before the verdict (no ``loop_outcome``) is judged again from its smallest
        clearance (:func:`cbf_lab.verdict.row_outcome`): its outcome becomes "collided" when the
        clearance says so, the stored one goes to ``loop_outcome`` (``outcome_step`` stays the
        loop's: such a row does not hold the first step in collision).
        """
        values = dict(data)
        for key in ("min_h", "min_clearance", "median_step_ms"):
            if values.get(key) is None:
                values[key] = math.inf if key == "min_h" else math.nan
        if "loop_outcome" not in values:
            values["loop_outcome"] = values["outcome"]
            values["outcome"] = row_outcome(values["outcome"], values["min_clearance"])
        return cls(**values)


def _median(values: Iterable[float]) -> float:
    v = [x for x in values if math.isfinite(x)]
    return statistics.median(v) if v else math.nan


def _fmt_m(x: float) -> str:
    """A length in metres for the tables: 4 decimals, or 2 significant digits below 0.1 mm."""
    if not math.isfinite(x):
        return str(x)
    return f"{x:.4f}" if x == 0 or abs(x) >= 1e-4 else f"{x:.1e}"


def _aggregate(runs: Sequence[RunResult]) -> dict[str, Any]:
    worst = min(runs, key=lambda r: r.min_clearance)
    return {
        "runs": len(runs),
        "arrived": sum(r.outcome == "arrived" for r in runs),
        "collided": sum(r.collided for r in runs),
        "stalled": sum(r.outcome == "timed_out" for r in runs),
        "infeasible": sum(r.outcome == "infeasible" for r in runs),
        "solver_failure": sum(r.outcome == "solver_failure" for r in runs),
        "deadlocked": sum(r.outcome == "deadlocked" for r in runs),
        "penetrating": sum(r.penetrates for r in runs),
        "worst_clearance": worst.min_clearance,
        "worst_seed": worst.seed,
        "worst_dynamics": worst.dynamics,
        "points_per_obstacle": statistics.fmean(r.points_per_obstacle for r in runs),
        "median_step_ms": _median(r.median_step_ms for r in runs),
    }


@dataclass
class StudyResult:
    """The runs of a study and what is reported about them.

    Attributes
    ----------
    runs : list of RunResult
        One per (scenario, method), in task order: scenarios in the order given, each with
        every method in the order given.
    methods : list of str
        The methods' labels (:attr:`cbf_lab.study.methods.Method.label`), in table order.
    meta : dict
        How the study was run (parameter set, horizon, seeds, backend, wall time, ...).
    """

    runs: list[RunResult]
    methods: list[str]
    meta: dict[str, Any] = field(default_factory=dict)

    def identity(self) -> list[tuple]:
        """The runs without their wall-clock timing: equal for every way of running."""
        return [r.identity() for r in self.runs]

    def of(self, method: Method | str, dynamics: str | None = None) -> list[RunResult]:
        """The runs of one method (a Method or its label), optionally of one robot model."""
        label = Method.parse(method).label
        return [r for r in self.runs if r.method == label and (dynamics is None or r.dynamics == dynamics)]

    def table(self, by_dynamics: bool = False) -> list[dict[str, Any]]:
        """The aggregate table: one row per method (and per robot model if ``by_dynamics``).

        Columns: ``method``, ``dynamics`` ("all" unless ``by_dynamics``), ``runs``,
        ``arrived``, ``collided`` (the verdict: exact clearance < -1e-6 m at some state; these runs
        are in no other outcome column), ``stalled`` (timed out while moving), ``infeasible``,
        ``solver_failure``, ``deadlocked``, ``penetrating`` (a depth: exact clearance < -1e-3 m),
        ``worst_clearance`` (m),
        ``worst_seed``, ``worst_dynamics``, ``points_per_obstacle`` (mean) and
        ``median_step_ms`` (median over the runs of each run's median controller time).

        Returns
        -------
        list of dict
        """
        out = []
        groups = MODELS if by_dynamics else (None,)
        for method in self.methods:
            for dyn in groups:
                runs = self.of(method, dyn)
                if runs:
                    out.append({"method": method, "dynamics": dyn or "all", **_aggregate(runs)})
        return out

    # ------------------------------------------------------------------ output
    def table_markdown(self, by_dynamics: bool = False) -> str:
        """The aggregate table (see :meth:`table`) as a Markdown table."""
        head = ("| method | runs | arrived | collided | stalled (timed out) | infeasible | solver failure | deadlocked "
                "| of them, deeper than 1 mm | worst clearance (m) | worst run | points / obstacle | median step (ms) |")
        lines = [head, "|" + "---|" * 13]
        lines += [f"| {t['method']}{'' if t['dynamics'] == 'all' else ' / ' + t['dynamics']} | {t['runs']} "
                  f"| {t['arrived']} | {t['collided']} | {t['stalled']} | {t['infeasible']} | {t['solver_failure']} "
                  f"| {t['deadlocked']} "
                  f"| {t['penetrating']} | {_fmt_m(t['worst_clearance'])} | seed {t['worst_seed']} "
                  f"({t['worst_dynamics']}) | {t['points_per_obstacle']:.1f} | {t['median_step_ms']:.3f} |"
                  for t in self.table(by_dynamics)]
        return "\n".join(lines)

    def markdown(self) -> str:
        """The report: the table over all runs, then per robot model, then the collided runs."""
        n_scen = len({(r.seed, r.dynamics) for r in self.runs})
        meta = self.meta
        lines = [
            "# Sampling study: what the collision points miss",
            "",
            f"{n_scen} random scenarios (`cbf_lab.study.generator`, seeds from `{meta.get('seeds', '?')}`), "
            f"parameter set `{meta.get('params', 'paper')}`, horizon {meta.get('t_max', '?')} s, "
            f"dt {meta.get('dt', '?')} s. Clearance is the exact distance between the robot's polygon "
            "and each obstacle (negative: overlap depth), over every recorded state of a run. A run *collided* "
            f"when it went below -{COLLISION_TOL:g} m at some state (the verdict; it takes precedence over how the "
            "loop ended, which the list of collided runs shows); deeper than 1 mm is a depth count among them.",
            "",
            self.table_markdown(),
            "",
            "## Per robot model",
            "",
            self.table_markdown(by_dynamics=True),
            "",
        ]
        bad = sorted((r for r in self.runs if r.collided), key=lambda r: (self.methods.index(r.method), r.min_clearance))
        lines += ["## Collided runs", ""]
        if bad:
            lines += ["| method | seed | dynamics | first step in collision | loop outcome | min clearance (m) "
                      "| at step | obstacle |", "|" + "---|" * 8]
            lines += [f"| {r.method} | {r.seed} | {r.dynamics} | {r.outcome_step} | {r.loop_outcome} "
                      f"| {_fmt_m(r.min_clearance)} | {r.min_clearance_step} | {r.min_clearance_obstacle} |" for r in bad]
        else:
            lines.append("None.")
        guards = {}
        for r in self.runs:
            if r.discrete_guard > 0:
                guards.setdefault((r.method, r.dynamics), []).append(r.discrete_guard)
        if guards:
            lines += ["", "Discrete-time guard of the exact CBF (`discrete_guard`, metres): " + "; ".join(
                f"{m} / {d}: {min(g):.4f}" + (f" to {max(g):.4f}" if max(g) > min(g) else "")
                for (m, d), g in guards.items()) + " (0 elsewhere)."]
        lines += ["", f"Stalled = timed out at the horizon without arriving. Step times are wall clock "
                  f"({meta.get('backend', '?')}, {meta.get('workers', '?')} worker(s)), "
                  "so they vary from run to run and are left out of the bit-identity check.", ""]
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict: ``meta``, ``methods``, ``table``, ``table_by_dynamics``, ``runs``."""
        def clean(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
            return [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in t.items()}
                    for t in rows]

        return {
            "meta": self.meta,
            "methods": list(self.methods),
            "table": clean(self.table()),
            "table_by_dynamics": clean(self.table(by_dynamics=True)),
            "runs": [r.to_dict() for r in self.runs],
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> StudyResult:
        """Inverse of :meth:`to_json`."""
        return cls([RunResult.from_dict(r) for r in data["runs"]], list(data["methods"]), dict(data.get("meta", {})))

    @classmethod
    def load(cls, path: str | Path) -> StudyResult:
        """Read a ``study.json`` written by :meth:`save` (a file, or the folder holding it)."""
        path = Path(path)
        if path.is_dir():
            path = path / "study.json"
        return cls.from_json(json.loads(path.read_text()))

    def figure(self):
        """Worst exact clearance against M (matplotlib Figure; no pyplot state is touched).

        Sampled methods with a fixed M are drawn against M (all runs, and each robot model);
        a spacing method is a marker at its mean number of points per obstacle; each exact
        method is a horizontal line, and a second panel zooms in on the exact methods (mm).

        Returns
        -------
        matplotlib.figure.Figure
        """
        from matplotlib.figure import Figure

        fig = Figure(figsize=(10.0, 4.8))
        grid = fig.add_gridspec(1, 2, width_ratios=(3, 1))
        ax = fig.add_subplot(grid[0, 0])
        methods = {m: Method.parse(m) for m in self.methods}
        self._draw_sampled(ax, methods)
        exact = [m for m, meth in methods.items() if meth.cbf == "exact"]
        for j, m in enumerate(exact):
            agg = _aggregate(self.of(m))
            ax.axhline(agg["worst_clearance"], color=f"C{4 + j}", lw=2,
                       label=f"{m} (whole-body CBF): worst {_fmt_m(agg['worst_clearance'])} m")
        if exact:  # the exact lines sit on the 0 line at this scale: zoom in on them, in mm
            self._draw_exact_zoom(fig.add_subplot(grid[0, 1]), exact)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.axhline(-PENETRATION_TOL, color="k", lw=0.8, ls=":", label="-1e-3 m")
        n_scen = len({(r.seed, r.dynamics) for r in self.runs})
        ax.set_xlabel("collision points per obstacle M")
        ax.set_ylabel("worst exact clearance (m)")
        fig.suptitle(f"Sampling gap: worst robot-obstacle clearance over {n_scen} random scenarios")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
        fig.tight_layout()
        return fig

    def _draw_sampled(self, ax, methods: dict[str, Method]) -> None:
        """Worst clearance of the fixed-M methods against M (all runs, each robot model), spacing methods as markers."""
        fixed = sorted((meth.M, m) for m, meth in methods.items() if meth.M is not None)
        colours = {"all": "C0", "single_integrator": "C1", "unicycle": "C2"}
        if fixed:
            xs = [M for M, _ in fixed]
            ax.plot(xs, [_aggregate(self.of(m))["worst_clearance"] for _, m in fixed], "o-", color=colours["all"],
                    lw=2, label="sampled, all runs")
            for dyn in MODELS:
                ys = [_aggregate(self.of(m, dyn))["worst_clearance"] if self.of(m, dyn) else math.nan for _, m in fixed]
                ax.plot(xs, ys, "s--", color=colours[dyn], lw=1, ms=4, label=f"sampled, {dyn.replace('_', ' ')}")
            ax.set_xscale("log", base=2)
            ax.set_xticks(xs, [str(x) for x in xs])
        for m, meth in methods.items():
            if meth.spacing is not None:
                agg = _aggregate(self.of(m))
                ax.plot([agg["points_per_obstacle"]], [agg["worst_clearance"]], "D", color="C3", ms=8,
                        label=f"sampled at {meth.spacing:g} m spacing (mean M = {agg['points_per_obstacle']:.0f})")

    def _draw_exact_zoom(self, zoom, exact: list[str]) -> None:
        """Bars of the exact methods' worst clearance, in millimetres."""
        worst_mm = [1e3 * _aggregate(self.of(m))["worst_clearance"] for m in exact]
        zoom.bar(range(len(exact)), worst_mm, color=[f"C{4 + j}" for j in range(len(exact))])
        for j, w in enumerate(worst_mm):
            zoom.annotate(f"{w:.2g} mm", (j, w), ha="center", va="top" if w < 0 else "bottom", fontsize=8,
                          xytext=(0, -3 if w < 0 else 3), textcoords="offset points")
        zoom.axhline(0.0, color="k", lw=0.8)
        zoom.axhline(-1e3 * PENETRATION_TOL, color="k", lw=0.8, ls=":")
        zoom.set_xticks(range(len(exact)), exact, fontsize=8)
        zoom.set_ylim(min(-2.0, *worst_mm) * 1.3, max(2.0, *worst_mm) * 1.3)
        zoom.set_ylabel("worst exact clearance (mm)")
        zoom.set_title("exact methods, zoomed", fontsize=10)
        zoom.grid(True, axis="y", alpha=0.3)

    def save(self, out: str | Path) -> dict[str, Path]:
        """Write ``study.md``, ``study.json`` and ``study.png`` into the folder ``out``.

        Atomically (:func:`cbf_lab.files.write_files`): all three are written to temporary files
        first, then renamed into place, so an interrupted save leaves the old files.

        Returns
        -------
        dict
            ``{"md": path, "json": path, "png": path}``.
        """
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"md": out / "study.md", "json": out / "study.json", "png": out / "study.png"}
        write_files({
            paths["md"]: lambda f: f.write(self.markdown().encode()),
            paths["json"]: lambda f: f.write((json.dumps(self.to_json(), indent=1) + "\n").encode()),
            paths["png"]: lambda f: self.figure().savefig(f, dpi=120, format="png"),
        })
        return paths
