"""The liveness bake-off: every (CBF method, escape) pair on three scenario sets.

Sets
----
* ``study``: the 60 seeds of the sampling study (``data/study/seeds.toml``,
  :func:`cbf_lab.study.generator.random_scenario`);
* ``paper``: the paper's S1 and S2 (``data/scenarios/single_integrator.toml``, ``unicycle.toml``);
* ``deadlock``: the 20 seeded deadlock scenarios of :mod:`cbf_lab.study.deadlock_scenarios`.

A pair is a CBF method of the sampling study (``"M24"``, ``"exact_guard"``, ...; see
:func:`cbf_lab.study.runner.method_params`) and an escape (:data:`cbf_lab.liveness.ESCAPES`),
labelled ``"<method>+<escape>"``. Each run is scored with the exact clearance of the robot's
polygon to every obstacle over every recorded state (as the sampling study scores it).

Per pair and set the table counts arrived / collided / deadlocked / timed out while moving /
infeasible (solver failures with them), each run once by its record's verdict: "collided" (exact
clearance below ``-COLLISION_TOL`` = 1e-6 m at some state, :func:`cbf_lab.verdict.collision`) is
unsafe and takes precedence over how the loop ended (kept in ``loop_outcome``). The runs below
-1 mm exact clearance are a depth count beside it, not a verdict. The table gives the median
time to goal and path length over the arrived runs, and the step time: the median of the
runs' median step times, the median of their 99th percentiles and the largest step of all.
Step times are wall-clock on a shared machine; everything else is deterministic.

Every run uses the backup of :mod:`cbf_lab.backup` (``backup="brake_turn"``, the bake-off's
default; the shipped parameter sets keep "none"): a step whose QP is infeasible applies a backup
input whose rollout the exact clearance verifies, and the run ends "infeasible" only when none
is verified. "backup steps" counts those steps (their sum over the pair's runs); a run that
never meets an infeasible QP is the same with or without it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing
import os
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cbf_lab.config import BACKUPS
from cbf_lab.errors import ArgumentError
from cbf_lab.files import write_files
from cbf_lab.liveness import ESCAPES
from cbf_lab.params import load_params
from cbf_lab.scenario import load_scenario
from cbf_lab.simulation import simulate
from cbf_lab.study.deadlock_scenarios import deadlock_scenario, deadlock_seeds
from cbf_lab.study.generator import load_seed_set, random_scenario
from cbf_lab.study.results import PENETRATION_TOL, REPLAY_ATOL, identities_agree  # the study's depth statistic
from cbf_lab.study.runner import check_methods, check_options, check_runs, method_params, run_on_dask
from cbf_lab.verdict import COLLISION_TOL, row_outcome

__all__ = ["SETS", "DEFAULT_METHODS", "DEFAULT_ESCAPES", "PENETRATION_TOL", "BakeoffRun", "BakeoffResult",
           "bakeoff", "run_pair", "pair_label"]

SETS = ("study", "paper", "deadlock")
DEFAULT_METHODS = ("M24", "exact_guard")
DEFAULT_ESCAPES = tuple(ESCAPES)
_PAPER = (("single_integrator", "single_integrator"), ("unicycle", "unicycle"))


def pair_label(method: str, escape: str) -> str:
    """``"<method>+<escape>"``, the pair's name in tables and files."""
    return f"{method}+{escape}"


@dataclass(frozen=True)
class BakeoffRun:
    """One run of the bake-off.

    Attributes
    ----------
    set : str
        ``"study"``, ``"paper"`` or ``"deadlock"``.
    seed : int
        Scenario seed (for ``"paper"``: 1 for S1, 2 for S2).
    dynamics, method, escape : str
    outcome : str
        The record's verdict ("collided" takes precedence over how the loop ended).
    outcome_step : int
        Its step (for "collided": the first recorded state in collision).
    min_clearance : float
        Smallest exact clearance over the run, m.
    arrival_time : float or None
        s, for an arrived run.
    path_length : float
        Length of the reference point's path, m.
    median_step_ms, p99_step_ms, max_step_ms : float
        Controller time per step (rows, escape, QP, backup, detector), ms.
    backup_steps : int
        Steps whose QP was infeasible and whose input was a verified backup (``Record.backup``).
    loop_outcome : str
        How the control loop ended (``Record.loop_outcome``): ``outcome`` unless the run collided.
        A run read from a file written before the verdict is judged again from ``min_clearance``
        (:meth:`BakeoffResult.from_json`); its ``outcome_step`` is then the loop's.
    """

    set: str
    seed: int
    dynamics: str
    method: str
    escape: str
    outcome: str
    outcome_step: int
    min_clearance: float
    arrival_time: float | None
    path_length: float
    median_step_ms: float
    p99_step_ms: float
    max_step_ms: float
    loop_outcome: str = ""
    backup_steps: int = 0

    @property
    def pair(self) -> str:
        return pair_label(self.method, self.escape)

    def identity(self) -> tuple:
        """Everything but the wall-clock step times (equal bit for bit between two runs)."""
        d = dataclasses.asdict(self)
        return tuple(v for k, v in d.items() if not k.endswith("_ms"))

    def agrees_with(self, other: BakeoffRun, atol: float = REPLAY_ATOL) -> bool:
        """The same run to within ``atol`` in every float (a replay on another CPU;
        :func:`cbf_lab.study.results.identities_agree`)."""
        return identities_agree(self.identity(), other.identity(), atol)


def _scenario(set_name: str, seed: int, dynamics: str):
    if set_name == "study":
        return random_scenario(seed, dynamics)
    if set_name == "deadlock":
        return deadlock_scenario(seed, dynamics)
    if set_name == "paper":
        return load_scenario(dynamics)
    raise ValueError(f"unknown bake-off set {set_name!r}; use one of {', '.join(SETS)}")


def run_pair(set_name: str, seed: int, dynamics: str, method: str, escape: str, params: str = "paper",
             t_max: float | None = None, backup: str = "brake_turn") -> BakeoffRun:
    """Simulate one scenario of a set under one (CBF method, escape) pair and score it.

    Raises
    ------
    ValueError
        For an unknown set, method or escape.
    """
    if escape not in ESCAPES:
        raise ValueError(f"unknown escape {escape!r}; use one of {', '.join(ESCAPES)}")
    scenario = _scenario(set_name, seed, dynamics)
    p = method_params(scenario, load_params(params, dynamics), method)
    if t_max is not None:
        p = dataclasses.replace(p, t_max=float(t_max))
    if backup != p.backup:
        p = dataclasses.replace(p, backup=backup)  # validates the name
    rec = simulate(scenario, p, escape=escape)
    ms = rec.step_time * 1e3
    path = float(np.sum(np.hypot(*np.diff(rec.state[:, :2], axis=0).T)))
    return BakeoffRun(
        set=set_name, seed=int(seed), dynamics=dynamics, method=method, escape=escape, outcome=rec.outcome,
        outcome_step=int(rec.outcome_step), min_clearance=float(rec.clearance.min()),
        arrival_time=rec.arrival_time, path_length=path,
        median_step_ms=float(np.median(ms)) if ms.size else math.nan,
        p99_step_ms=float(np.percentile(ms, 99)) if ms.size else math.nan,
        max_step_ms=float(ms.max()) if ms.size else math.nan, loop_outcome=rec.loop_outcome,
        backup_steps=rec.backup_steps,
    )


#: The failure table lists a pair's failed runs one by one up to this many (beyond: only those no pair solves).
LIST_FAILURES = 10


def _task(task: tuple) -> BakeoffRun:
    try:
        return run_pair(*task)
    except Exception as exc:  # name the run across the process boundary
        raise RuntimeError(f"bake-off run set={task[0]} seed={task[1]} dynamics={task[2]} method={task[3]} "
                           f"escape={task[4]} failed: {type(exc).__name__}: {exc}") from exc


def _median(values: Sequence[float]) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.median(v)) if v else None


def _aggregate(runs: Sequence[BakeoffRun]) -> dict[str, Any]:
    arrived = [r for r in runs if r.outcome == "arrived"]
    return {
        "runs": len(runs),
        "arrived": len(arrived),
        "collided": sum(r.outcome == "collided" for r in runs),
        "deadlocked": sum(r.outcome == "deadlocked" for r in runs),
        "timed_out_moving": sum(r.outcome == "timed_out" for r in runs),
        "infeasible": sum(r.outcome in ("infeasible", "solver_failure") for r in runs),
        "below_1mm": sum(r.min_clearance < -PENETRATION_TOL for r in runs),
        "worst_clearance": min((r.min_clearance for r in runs), default=math.nan),
        "time_to_goal_s": _median([r.arrival_time for r in arrived]),
        "path_length_m": _median([r.path_length for r in arrived]),
        "median_step_ms": _median([r.median_step_ms for r in runs]),
        "p99_step_ms": _median([r.p99_step_ms for r in runs]),
        "max_step_ms": max((r.max_step_ms for r in runs), default=math.nan),
        "backup_steps": sum(r.backup_steps for r in runs),
        "runs_with_backup": sum(r.backup_steps > 0 for r in runs),
    }


def _cell(v: Any, fmt: str) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


@dataclass
class BakeoffResult:
    """The runs of a bake-off and their tables (see the module docstring)."""

    runs: list[BakeoffRun]
    pairs: list[str]
    meta: dict[str, Any]

    def of(self, pair: str, set_name: str, dynamics: str | None = None) -> list[BakeoffRun]:
        return [r for r in self.runs if r.pair == pair and r.set == set_name
                and (dynamics is None or r.dynamics == dynamics)]

    def identity(self) -> list[tuple]:
        return [r.identity() for r in self.runs]

    def table(self, set_name: str, dynamics: str | None = None) -> list[dict[str, Any]]:
        """One row per pair for one set (only its runs of one robot model, if ``dynamics`` is given)."""
        return [{"pair": p, **_aggregate(self.of(p, set_name, dynamics))} for p in self.pairs
                if self.of(p, set_name, dynamics)]

    def failures(self, set_name: str) -> list[dict[str, Any]]:
        """Per pair, its runs of one set that did not arrive, and which other pairs arrive on them.

        Returns
        -------
        list of dict
            One per pair with failures: ``pair``, ``failed`` (list of (seed, dynamics, outcome)),
            ``solved`` (how many of them some other pair arrives on), and ``by`` ((seed, dynamics)
            -> the pairs that arrive there).
        """
        arrived: dict[tuple, list[str]] = {}
        for r in self.runs:
            if r.set == set_name and r.outcome == "arrived":
                arrived.setdefault((r.seed, r.dynamics), []).append(r.pair)
        out = []
        for p in self.pairs:
            failed = [(r.seed, r.dynamics, r.outcome) for r in self.of(p, set_name) if r.outcome != "arrived"]
            if failed:
                by = {(seed, dyn): arrived.get((seed, dyn), []) for seed, dyn, _ in failed}
                out.append({"pair": p, "failed": failed, "solved": sum(bool(v) for v in by.values()), "by": by})
        return out

    def failures_markdown(self, set_name: str) -> str:
        """The runs each pair fails, and whether any pair arrives on them (which makes them solvable)."""
        lines = ["| pair | failed | of them, another pair arrives | failed runs: seed robot outcome (pairs that arrive) |",
                 "|---|---|---|---|"]
        short = {"unicycle": "U", "single_integrator": "SI"}
        for f in self.failures(set_name):
            if len(f["failed"]) > LIST_FAILURES:
                unsolved = [f"{seed} {short.get(dyn, dyn)}" for seed, dyn, _ in f["failed"] if not f["by"][(seed, dyn)]]
                runs = f"(more than {LIST_FAILURES}; no pair arrives on: {', '.join(unsolved) or 'none of them'})"
            else:
                runs = "; ".join(f"{seed} {short.get(dyn, dyn)} {outcome} ({', '.join(f['by'][(seed, dyn)]) or 'none'})"
                                 for seed, dyn, outcome in f["failed"])
            lines.append(f"| {f['pair']} | {len(f['failed'])} | {f['solved']} | {runs} |")
        return "\n".join(lines)

    def table_markdown(self, set_name: str, dynamics: str | None = None) -> str:
        head = ("| pair | runs | arrived | collided | deadlocked | timed out moving | infeasible | backup steps (runs) "
                "| below -1 mm | worst clearance (m) | time to goal (s) | path (m) | median step (ms) | p99 step (ms) "
                "| max step (ms) |")
        lines = [head, "|" + "---|" * 15]
        for row in self.table(set_name, dynamics):
            lines.append(
                f"| {row['pair']} | {row['runs']} | {row['arrived']} | {row['collided']} | {row['deadlocked']} "
                f"| {row['timed_out_moving']} "
                f"| {row['infeasible']} | {row['backup_steps']} ({row['runs_with_backup']}) "
                f"| {row['below_1mm']} | {_cell(row['worst_clearance'], '.4f')} "
                f"| {_cell(row['time_to_goal_s'], '.1f')} | {_cell(row['path_length_m'], '.1f')} "
                f"| {_cell(row['median_step_ms'], '.3f')} | {_cell(row['p99_step_ms'], '.3f')} "
                f"| {_cell(row['max_step_ms'], '.1f')} |")
        return "\n".join(lines)

    def paper_markdown(self) -> str:
        """Outcome of S1 and S2 under every pair."""
        lines = ["| pair | S1 (single integrator) | S2 (unicycle) |", "|---|---|---|"]
        for p in self.pairs:
            cells = []
            for dyn in ("single_integrator", "unicycle"):
                rr = self.of(p, "paper", dyn)
                cells.append(", ".join(f"{r.outcome}" + (f" at {r.arrival_time:.1f} s" if r.arrival_time is not None
                                                         else f" (step {r.outcome_step})") for r in rr) or "n/a")
            if any(c != "n/a" for c in cells):
                lines.append(f"| {p} | {cells[0]} | {cells[1]} |")
        return "\n".join(lines)

    def markdown(self) -> str:
        m = self.meta
        parts = [
            "# Liveness bake-off: CBF methods x deadlock escapes",
            "",
            f"Parameter set `{m['params']}`, horizon {m['t_max']} s, dt {m['dt']} s; {m['backend']} with "
            f"{m['workers']} worker(s), {m['wall_time_s']:.0f} s wall. Outcomes: arrived; collided (exact clearance "
            f"below -{COLLISION_TOL:g} m at some state: unsafe, whatever the loop did); deadlocked (timed out in a "
            "deadlock the detector confirmed: CLF slack active, stalled, -grad V in the cone of the active CBF rows); "
            f"timed out while moving; infeasible (QP without solution and no verified backup rollout). Backup "
            f"{m.get('backup', 'none')!r}: backup steps = steps whose QP was infeasible and whose input was a verified "
            "backup policy (cbf_lab.backup), summed over the runs (runs with any in brackets). Time to goal and path "
            "length: median over the arrived runs. Step time: median of the runs' medians, median of their p99, largest "
            "step of all (wall clock on a shared 2-core machine).",
        ]
        def count(s: str) -> int:
            return len({(r.seed, r.dynamics) for r in self.runs if r.set == s})

        titles = {"study": f"The {count('study')} study seeds",
                  "deadlock": f"The {count('deadlock')} deadlock scenarios (pocket, gap, parked)",
                  "paper": "The paper's S1 and S2"}
        for s in SETS:
            if any(r.set == s for r in self.runs):
                parts += ["", f"## {titles[s]}", "", self.table_markdown(s)]
                if s == "paper":
                    continue
                for dyn, label in (("unicycle", "Unicycle runs"), ("single_integrator", "Single-integrator runs")):
                    if any(r.set == s and r.dynamics == dyn for r in self.runs):
                        n = len({r.seed for r in self.runs if r.set == s and r.dynamics == dyn})
                        parts += ["", f"### {label} ({n})",
                                  "", self.table_markdown(s, dyn)]
                if self.failures(s):
                    parts += ["", "### Runs that do not arrive, and whether any pair arrives on them", "",
                              self.failures_markdown(s)]
        if any(r.set == "paper" for r in self.runs):
            parts += ["", "### S1 and S2 per pair", "", self.paper_markdown()]
        return "\n".join(parts) + "\n"

    def to_json(self) -> dict[str, Any]:
        return {"meta": self.meta, "pairs": self.pairs, "runs": [dataclasses.asdict(r) for r in self.runs]}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> BakeoffResult:
        """Inverse of :meth:`to_json`; a run written before the verdict (no ``loop_outcome``) is judged
        again from its ``min_clearance`` (:func:`cbf_lab.verdict.row_outcome`). A run written before the
        p99 column (``p95_step_ms``) reads with ``p99_step_ms`` NaN, one before the backup with 0 backup steps."""
        def run(r: dict[str, Any]) -> BakeoffRun:
            if "p99_step_ms" not in r:  # written before the p99 column: its p95 is not a p99
                r = {k: v for k, v in r.items() if k != "p95_step_ms"} | {"p99_step_ms": math.nan}
            if "loop_outcome" in r:
                return BakeoffRun(**r)
            outcome = row_outcome(r["outcome"], r["min_clearance"])
            arrival = r["arrival_time"] if outcome == "arrived" else None  # "s, for an arrived run"
            return BakeoffRun(**{**r, "outcome": outcome, "arrival_time": arrival, "loop_outcome": r["outcome"]})

        return cls([run(r) for r in data["runs"]], list(data["pairs"]), dict(data["meta"]))

    @classmethod
    def load(cls, path: str | Path) -> BakeoffResult:
        """Read ``bakeoff.json`` (a file, or the folder holding it)."""
        path = Path(path)
        if path.is_dir():
            path = path / "bakeoff.json"
        return cls.from_json(json.loads(path.read_text()))

    def figure(self):
        """Stacked outcome bars per pair, one panel per set (matplotlib Figure, no pyplot state)."""
        from matplotlib.figure import Figure

        sets = [s for s in SETS if s != "paper" and any(r.set == s for r in self.runs)]
        fig = Figure(figsize=(11.0, 4.2 * max(1, len(sets))))
        axes = [fig.add_subplot(len(sets), 1, i + 1) for i in range(len(sets))] or [fig.add_subplot(1, 1, 1)]
        keys = (("arrived", "C2"), ("collided", "C6"), ("deadlocked", "C3"), ("timed_out_moving", "C1"),
                ("infeasible", "C7"))
        for ax, s in zip(axes, sets):
            rows = self.table(s)
            x = np.arange(len(rows))
            bottom = np.zeros(len(rows))
            for key, colour in keys:
                v = np.array([r[key] for r in rows], dtype=float)
                ax.bar(x, v, bottom=bottom, color=colour, label=key.replace("_", " "))
                bottom += v
            for xi, r in zip(x, rows):
                if r["below_1mm"]:
                    ax.annotate(f"{r['below_1mm']} < -1 mm", (xi, bottom[xi]), ha="center", va="bottom", fontsize=7)
            ax.set_xticks(x, [r["pair"] for r in rows], rotation=20, ha="right", fontsize=8)
            ax.set_ylabel("runs")
            ax.set_title(f"{s} set ({rows[0]['runs'] if rows else 0} runs per pair)", fontsize=10)
            ax.grid(True, axis="y", alpha=0.3)
            ax.legend(fontsize=8, ncol=4, loc="upper left")
        fig.suptitle("Liveness bake-off: outcome of every (CBF method, escape) pair")
        fig.tight_layout()
        return fig

    def save(self, out: str | Path) -> dict[str, Path]:
        """Write ``bakeoff.md``, ``bakeoff.json`` and ``bakeoff.png`` into ``out`` as one unit
        (:func:`cbf_lab.files.write_files`: all three new, or on any failure all three old)."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"md": out / "bakeoff.md", "json": out / "bakeoff.json", "png": out / "bakeoff.png"}
        write_files({
            paths["md"]: lambda f: f.write(self.markdown().encode()),
            paths["json"]: lambda f: f.write((json.dumps(self.to_json(), indent=1) + "\n").encode()),
            paths["png"]: lambda f: self.figure().savefig(f, dpi=110, format="png"),
        })
        return paths


def _tasks(sets: Sequence[str], methods: Sequence[str], escapes: Sequence[str], params: str,
           t_max: float | None, seeds: Any, n_deadlock: int, backup: str = "brake_turn") -> list[tuple]:
    tasks = []
    for s in sets:
        if s == "study":
            scen = load_seed_set() if seeds is None else load_seed_set(seeds)
        elif s == "deadlock":
            scen = deadlock_seeds(n_deadlock)
        elif s == "paper":
            scen = [(1, "single_integrator"), (2, "unicycle")]
        else:
            raise ValueError(f"unknown bake-off set {s!r}; use one of {', '.join(SETS)}")
        tasks += [(s, seed, dyn, m, e, params, t_max, backup) for seed, dyn in scen for m in methods for e in escapes]
    return tasks


def bakeoff(methods: Sequence[str] = DEFAULT_METHODS, escapes: Sequence[str] = DEFAULT_ESCAPES,
            sets: Sequence[str] = SETS, n_jobs: int | None = None, *, params: str = "paper",
            t_max: float | None = None, seeds: str | Path | None = None,
            n_deadlock: int = 20, client: Any = None, backup: str = "brake_turn",
            argument_names: Mapping[str, str] | None = None) -> BakeoffResult:
    """Run every (method, escape) pair on every scenario of the chosen sets.

    Parameters
    ----------
    methods : sequence of str
        CBF methods of the sampling study (default ``("M24", "exact_guard")``).
    escapes : sequence of str
        Escapes (default all of :data:`cbf_lab.liveness.ESCAPES`).
    sets : sequence of str
        Any of :data:`SETS`.
    n_jobs : int, optional
        Worker processes (default all cores; 1: serial in this process).
    params : str
        Parameter set.
    t_max : float, optional
        Horizon, s (default the parameter set's).
    seeds : str or pathlib.Path, optional
        Seed-set file of the study set (default ``data/study/seeds.toml``); only with that set.
    n_deadlock : int
        Deadlock scenarios (seeds 0..n-1).
    client : distributed.Client or str, optional
        Run on this Dask cluster (a Client or a scheduler address), as
        :func:`cbf_lab.study.runner.sampling_study` does, instead of local processes.
    backup : {"brake_turn", "none"}
        ``Params.backup`` of every run (:mod:`cbf_lab.backup`); default "brake_turn": a step
        whose QP is infeasible applies a verified backup input instead of ending the run.
    argument_names : mapping or None
        How a refusal names the arguments (the CLI gives its flags and ``"source"``).

    Every argument and every run (:func:`cbf_lab.study.runner.check_runs`) is checked here,
    before the first run starts.

    Returns
    -------
    BakeoffResult
        Runs in task order, identical (step times aside) for any ``n_jobs`` or cluster.

    Raises
    ------
    ArgumentError
        For an unknown method, escape or set, none given, one listed twice, seeds without the
        study set, a bad ``n_jobs`` or ``t_max``, or a run they make impossible.
    """
    names = argument_names or {}
    source = names.get("source", "bakeoff()")
    methods = check_methods(methods, source=source, names=names)
    for what, items, known in (("escapes", escapes, ESCAPES), ("sets", sets, SETS)):
        items = list(items)
        key = names.get(what, what)
        if not items:
            raise ArgumentError(source, key, "", f"no {what} given; use some of {', '.join(known)}")
        twice = [i for n, i in enumerate(items) if i in items[:n]]
        if twice:
            raise ArgumentError(source, key, ",".join(map(str, items)), f"{twice[0]!r} is listed twice; list each once")
        bad = [i for i in items if i not in known]
        if bad:
            raise ArgumentError(source, key, bad[0], f"unknown {what[:-1]} {bad[0]!r}; use one of {', '.join(known)}")
    if seeds is not None and "study" not in sets:
        raise ArgumentError(source, names.get("seeds", "seeds"), str(seeds),
                            "is the seed set of the 'study' set, which is not among the sets; add it or leave this out")
    check_options(t_max, n_jobs, client, source=source, names=names)
    scenarios = []
    for s in sets:
        if s == "study":
            scenarios += [(f"study set seed {seed} ({dyn})", random_scenario(seed, dyn))
                          for seed, dyn in (load_seed_set() if seeds is None else load_seed_set(seeds))]
        elif s == "deadlock":
            scenarios += [(f"deadlock set seed {seed} ({dyn})", deadlock_scenario(seed, dyn))
                          for seed, dyn in deadlock_seeds(n_deadlock)]
        else:
            scenarios += [(f"paper set {dyn}", load_scenario(dyn)) for _, dyn in _PAPER]
    param_sets = check_runs(scenarios, methods, params, t_max, source=source, names=names)  # before any run
    if backup not in BACKUPS:
        raise ArgumentError(source, names.get("backup", "backup"), str(backup),
                            f"unknown backup {backup!r}; use one of {', '.join(BACKUPS)}")
    tasks = _tasks(sets, methods, escapes, params, t_max, seeds, n_deadlock, backup)
    t0 = time.perf_counter()
    if client is not None:
        results: list[BakeoffRun | None] = [None] * len(tasks)
        backend, workers = run_on_dask(client, _task, tasks, results, count=lambda run: 1)
        runs = [r for r in results if r is not None]
    else:
        workers = min(n_jobs or os.cpu_count() or 1, len(tasks))
        backend = "serial" if workers == 1 else "process pool"
        if workers == 1:
            runs = [_task(t) for t in tasks]
        else:
            method = "fork" if threading.active_count() == 1 and "fork" in multiprocessing.get_all_start_methods() \
                else "spawn"
            with multiprocessing.get_context(method).Pool(workers) as pool:
                runs = pool.map(_task, tasks, chunksize=4)
    p0 = param_sets.get("single_integrator") or next(iter(param_sets.values()))
    meta = {"study": "bakeoff", "params": params, "t_max": float(t_max) if t_max is not None else p0.t_max,
            "dt": p0.dt, "sets": list(sets), "backend": backend, "backup": backup,
            "workers": workers, "wall_time_s": round(time.perf_counter() - t0, 3),
            "penetration_tol_m": PENETRATION_TOL, "collision_tolerance_m": COLLISION_TOL}
    pairs = [pair_label(m, e) for m in methods for e in escapes]
    return BakeoffResult(runs, pairs, meta)
