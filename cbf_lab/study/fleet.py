"""The fleet study: seeds x N x mode on the antipodal swap (and the doorway), measured as GCBF+ reports it.

For each mode of :data:`cbf_lab.fleet.modes.MODES` (the disc baseline among them), each N and each
seed, one run of :func:`cbf_lab.fleet.simulate_fleet` on :func:`cbf_lab.fleet.generators.swap`
(radius max(7, 0.45 N) m, horizon 60 s, single integrators by default) and, for the doorway,
on :func:`cbf_lab.fleet.generators.doorway` (4 robots, a 1.8 m door). Per run it keeps one flat
row: the robots that stayed safe (the one verdict, exact clearance), that reached their goals,
both; the time to goal of those that arrived; the controller CPU time per agent-step
(per-run median, p95 and max, and a log-spaced histogram so that the study's pooled median and
p95 are those of every agent-step, to one bin, :data:`TIME_BINS`); QP failures and the smallest
pair clearance.

Runs go to the study runner (:func:`cbf_lab.study.runner.run_tasks`: a local process pool or
Dask). With ``partial`` every finished run is appended to a JSON-lines file as it comes, and a
run already in that file is not run again: the same command resumes an interrupted study. The
order of the tasks puts the default mode and the disc baseline first, all N, then the others.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from cbf_lab.errors import ArgumentError, RecordError
from cbf_lab.files import atomic_write, atomic_write_text
from cbf_lab.fleet import simulate_fleet
from cbf_lab.fleet.generators import doorway, swap, swap_radius
from cbf_lab.fleet.modes import DEFAULT_MODE, MODES
from cbf_lab.fleet.simulate import SENSING_RADIUS
from cbf_lab.study.runner import run_tasks

__all__ = ["FLEET_NS", "FLEET_SEEDS", "SCENES", "TIME_BINS", "run_fleet_task", "fleet_tasks", "fleet_study",
           "FleetStudy", "parse_seeds"]

FLEET_NS = (2, 4, 8, 16, 32)
FLEET_SEEDS = tuple(range(20))
SCENES = ("swap", "doorway")
#: Edges of the step-time histogram, s: 1 us to 1 s, 60 bins per decade (bins 3.9 % wide).
TIME_BINS = np.logspace(-6, 0, 361)
#: Task order: these modes first (all N), then the rest.
FIRST = (DEFAULT_MODE, "disc")


def run_fleet_task(task: tuple) -> dict[str, Any]:
    """One run of the study: ``task = (scene, seed, n, mode, dynamics, t_max, sensing)`` -> one flat row."""
    scene, seed, n, mode, dynamics, t_max, sensing = task
    fleet = swap(n, seed, dynamics, t_max=t_max) if scene == "swap" else doorway(n, seed, dynamics=dynamics, t_max=t_max)
    wall = time.perf_counter()
    rec = simulate_fleet(fleet, mode=mode, sensing=sensing)
    wall = time.perf_counter() - wall
    safe = ~rec.collided
    reached = rec.reached
    times = rec.agent_time.ravel()
    at = rec.arrival_time[reached]
    hist = np.histogram(np.clip(times, TIME_BINS[0], TIME_BINS[-1] * 0.999), TIME_BINS)[0]
    pair = rec.pair_clearance[~np.isnan(rec.pair_clearance)]
    obs = rec.clearance[:, :, rec.n:]
    return {
        "scene": scene, "seed": int(seed), "n": int(n), "mode": mode, "dynamics": dynamics, "t_max": float(t_max),
        "sensing": float(sensing), "steps": int(len(rec.t) - 1), "safe": int(safe.sum()), "reached": int(reached.sum()),
        "success": int((safe & reached).sum()), "collided_robots": int((~safe).sum()),
        "time_to_goal_mean": float(at.mean()) if len(at) else None,
        "time_to_goal_max": float(at.max()) if len(at) else None,
        "step_ms_median": float(np.median(times) * 1e3), "step_ms_p95": float(np.percentile(times, 95) * 1e3),
        "step_ms_max": float(times.max() * 1e3), "step_hist": [int(v) for v in np.flatnonzero(hist)],
        "step_hist_counts": [int(v) for v in hist[hist > 0]],
        "infeasible_agent_steps": int(np.count_nonzero(rec.infeasible)),
        "min_pair_clearance": float(pair.min()) if len(pair) else None,
        "min_obstacle_clearance": float(obs.min()) if obs.size else None,
        "mean_neighbours": float(rec.neighbours.mean()) if rec.neighbours.size else 0.0,
        "wall_s": wall,
    }


#: What identifies a run (and a task): its place in the grid.
_GRID = ("scene", "seed", "n", "mode", "dynamics", "t_max", "sensing")


def _key(row_or_task: Any) -> tuple:
    if isinstance(row_or_task, dict):
        return tuple(row_or_task[k] for k in _GRID)
    return tuple(row_or_task)


def parse_seeds(text: str, source: str = "study fleet", flag: str = "--seeds") -> tuple[int, ...]:
    """Seeds from ``"0-19"`` (a range, both ends in) or ``"1,5,9"``.

    Raises
    ------
    ArgumentError
    """
    try:
        if "-" in text and "," not in text:
            a, b = (int(v) for v in text.split("-", 1))
            seeds = tuple(range(a, b + 1))
        else:
            seeds = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise ArgumentError(source, flag, text, "give seeds as A-B (e.g. 0-19) or a comma list (e.g. 1,5,9)") from None
    if not seeds or min(seeds) < 0:
        raise ArgumentError(source, flag, text, "needs at least one seed, each >= 0")
    return seeds


def fleet_tasks(seeds: Sequence[int] = FLEET_SEEDS, ns: Sequence[int] = FLEET_NS, modes: Sequence[str] = MODES,
                scenes: Sequence[str] = SCENES, dynamics: str = "single_integrator", t_max: float = 60.0,
                sensing: float = SENSING_RADIUS, doorway_n: int = 4) -> list[tuple]:
    """The study's tasks in run order: modes of :data:`FIRST` first (every N), then the others."""
    for m in modes:
        if m not in MODES:
            raise ArgumentError("study fleet", "--modes", m, f"is not a fleet mode; use {', '.join(MODES)}")
    for s in scenes:
        if s not in SCENES:
            raise ArgumentError("study fleet", "--scenes", s, f"use {', '.join(SCENES)}")
    for n in ns:
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 256:
            raise ArgumentError("study fleet", "--ns", n, "each N must be an integer in 1..256")
    ordered = [m for m in FIRST if m in modes] + [m for m in modes if m not in FIRST]
    tasks = []
    for m in ordered:
        if "swap" in scenes:
            tasks += [("swap", s, n, m, dynamics, float(t_max), float(sensing)) for n in ns for s in seeds]
        if "doorway" in scenes:
            tasks += [("doorway", s, doorway_n, m, dynamics, float(t_max), float(sensing)) for s in seeds]
    return tasks


class _Sink:
    """A progress 'bar' that appends every newly finished result to the partial file (and prints a line now and then)."""

    def __init__(self, results: list, path: Path | None, offset: int, total: int, progress: bool) -> None:
        self.results, self.path, self.done, self.total, self.progress = results, path, set(), total, progress
        self.offset = offset
        self.t0 = time.time()

    def __call__(self) -> "_Sink":
        return self

    def update(self, n: int) -> None:
        for i, row in enumerate(self.results):
            if row is not None and i not in self.done:
                self.done.add(i)
                if self.path is not None:
                    with open(self.path, "a", encoding="utf-8") as fh:
                        fh.write(json.dumps(row) + "\n")
                if self.progress:
                    k = len(self.done) + self.offset
                    print(f"[{k}/{self.total} {time.time() - self.t0:.0f} s] {row['scene']} N={row['n']} "
                          f"{row['mode']} seed {row['seed']}: success {row['success']}/{row['n']}, "
                          f"collided {row['collided_robots']}", flush=True)

    def close(self) -> None:
        pass


def read_partial(path: Path) -> list[dict[str, Any]]:
    """The rows of a partial JSON-lines file (an unfinished last line is dropped)."""
    rows = []
    if path.exists():
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return rows


def fleet_study(seeds: Sequence[int] = FLEET_SEEDS, ns: Sequence[int] = FLEET_NS, modes: Sequence[str] = MODES, *,
                scenes: Sequence[str] = SCENES, dynamics: str = "single_integrator", t_max: float = 60.0,
                sensing: float = SENSING_RADIUS, n_jobs: int | None = None, client: Any = None,
                partial: str | Path | None = None, progress: bool = True) -> "FleetStudy":
    """Run the study (see the module docstring) and return its rows and tables.

    Parameters
    ----------
    seeds, ns, modes, scenes : sequences
        The grid.
    dynamics : str
        The robots' dynamics.
    t_max : float
        Horizon, s.
    sensing : float
        Sensing radius, metres.
    n_jobs, client :
        As for :func:`cbf_lab.study.runner.run_tasks`.
    partial : path or None
        JSON-lines file of finished runs: appended to, and runs already in it are skipped.
    progress : bool
        A line per finished run.
    """
    tasks = fleet_tasks(seeds, ns, modes, scenes, dynamics, t_max, sensing)
    wanted = {_key(t) for t in tasks}
    path = Path(partial) if partial is not None else None
    old = [r for r in read_partial(path) if _key(r) in wanted] if path is not None else []
    have = {_key(r) for r in old}
    todo = [t for t in tasks if _key(t) not in have]
    results: list = [None] * len(todo)
    wall = time.time()
    backend, workers = ("none", 0)
    if todo:
        sink = _Sink(results, path, len(old), len(tasks), progress)
        backend, workers = run_tasks(run_fleet_task, todo, results, client=client, n_jobs=n_jobs, make_bar=sink,
                                     count=lambda r: 1)
    rows = old + [r for r in results if r is not None]
    order = {_key(t): k for k, t in enumerate(tasks)}
    rows.sort(key=lambda r: order[_key(r)])
    meta = {"seeds": list(seeds), "ns": list(ns), "modes": list(modes), "scenes": list(scenes), "dynamics": dynamics,
            "t_max": t_max, "sensing_m": sensing, "swap_radius_m": {str(n): swap_radius(n) for n in ns},
            "backend": backend, "workers": workers, "wall_time_s": time.time() - wall, "runs": len(rows),
            "runs_planned": len(tasks)}
    return FleetStudy(rows, meta)


@dataclass
class FleetStudy:
    """The study's rows (one per run) and what is made of them."""

    rows: list[dict[str, Any]]
    meta: dict[str, Any]

    def table(self) -> list[dict[str, Any]]:
        """One row per (scene, mode, N): runs, robots, the rates pooled over robots, time to goal,
        pooled step-time median / p95 (histogram) and max, QP failures, smallest pair clearance."""
        groups: dict[tuple, list[dict]] = {}
        for r in self.rows:
            groups.setdefault((r["scene"], r["mode"], r["n"]), []).append(r)
        centres = np.sqrt(TIME_BINS[:-1] * TIME_BINS[1:])
        out = []
        modes = list(MODES)
        for (scene, mode, n), rs in sorted(groups.items(), key=lambda kv: (SCENES.index(kv[0][0]),
                                                                            modes.index(kv[0][1]), kv[0][2])):
            robots = sum(r["n"] for r in rs)
            hist = np.zeros(len(centres))
            for r in rs:
                np.add.at(hist, r["step_hist"], r["step_hist_counts"])
            cum = np.cumsum(hist) / hist.sum()
            ttg = [r["time_to_goal_mean"] for r in rs if r["time_to_goal_mean"] is not None]
            ttg_w = [r["time_to_goal_mean"] * r["reached"] for r in rs if r["time_to_goal_mean"] is not None]
            pair = [r["min_pair_clearance"] for r in rs if r["min_pair_clearance"] is not None]
            out.append({
                "scene": scene, "mode": mode, "n": n, "runs": len(rs), "robots": robots,
                "safety": sum(r["safe"] for r in rs) / robots, "arrival": sum(r["reached"] for r in rs) / robots,
                "success": sum(r["success"] for r in rs) / robots,
                "collided_robots": sum(r["collided_robots"] for r in rs),
                "runs_with_collision": sum(r["collided_robots"] > 0 for r in rs),
                "time_to_goal_s": (sum(ttg_w) / sum(r["reached"] for r in rs)) if ttg else None,
                "step_ms_median": float(centres[np.searchsorted(cum, 0.5)] * 1e3),
                "step_ms_p95": float(centres[np.searchsorted(cum, 0.95)] * 1e3),
                "step_ms_max": max(r["step_ms_max"] for r in rs),
                "infeasible_agent_steps": sum(r["infeasible_agent_steps"] for r in rs),
                "min_pair_clearance_m": min(pair) if pair else None,
            })
        return out

    def markdown(self) -> str:
        """The table as markdown, with the study's settings and the missing runs."""
        m = self.meta
        lines = [f"Fleet study: {m['runs']} of {m['runs_planned']} runs; {m['dynamics']} L's, horizon {m['t_max']:g} s, "
                 f"sensing radius {m['sensing_m']:g} m; swap radius max(7, 0.45 N) m; doorway: 4 robots, 1.8 m door; "
                 f"seeds {_seed_text(m['seeds'])}.", "",
                 "| scene | mode | N | runs | safety | arrival | success | collided robots | time to goal (s) | "
                 "step median (ms) | step p95 (ms) | step max (ms) | QP failures | min pair clearance (m) |",
                 "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in self.table():
            ttg = "-" if r["time_to_goal_s"] is None else f"{r['time_to_goal_s']:.1f}"
            mpc = "-" if r["min_pair_clearance_m"] is None else _clear(r["min_pair_clearance_m"])
            lines.append(f"| {r['scene']} | {r['mode']} | {r['n']} | {r['runs']} | {r['safety']:.3f} | "
                         f"{r['arrival']:.3f} | {r['success']:.3f} | {r['collided_robots']} | {ttg} | "
                         f"{r['step_ms_median']:.3f} | {r['step_ms_p95']:.3f} | {r['step_ms_max']:.1f} | "
                         f"{r['infeasible_agent_steps']} | {mpc} |")
        return "\n".join(lines) + "\n"

    def figure(self):
        """Each rate and the time to goal and step time against N, one line per mode (the swap)."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        table = [r for r in self.table() if r["scene"] == "swap"]
        fig = Figure(figsize=(13, 7))
        FigureCanvasAgg(fig)
        panels = [("safety", "safety rate"), ("arrival", "arrival rate"), ("success", "success rate"),
                  ("time_to_goal_s", "time to goal (s)"), ("step_ms_median", "step median (ms / agent)"),
                  ("step_ms_p95", "step p95 (ms / agent)")]
        for k, (key, label) in enumerate(panels):
            ax = fig.add_subplot(2, 3, k + 1)
            for mode in MODES:
                rs = [r for r in table if r["mode"] == mode and r[key] is not None]
                if rs:
                    ax.plot([r["n"] for r in rs], [r[key] for r in rs], "o-", label=mode, ms=3)
            ax.set_xscale("log", base=2)
            ax.set_xlabel("N robots")
            ax.set_title(label, fontsize=9)
            if key.startswith("step"):
                ax.axhline(1.0, color="0.5", lw=0.6, ls="--")
            if k == 0:
                ax.legend(fontsize=7)
        fig.tight_layout()
        return fig

    @classmethod
    def load(cls, folder: str | Path) -> "FleetStudy":
        """The study :meth:`save` wrote into ``folder``, read back from its ``fleet.json``.

        Parameters
        ----------
        folder : path
            A folder holding ``fleet.json`` (``python -m cbf_lab study fleet --out FOLDER``).

        Returns
        -------
        FleetStudy
            Its rows and meta as saved (:meth:`table` and :meth:`markdown` recompute the rest).

        Raises
        ------
        RecordError
            ``fleet.json`` is missing or not JSON, lacks a ``meta`` object or a ``rows`` list, or a run
            lacks a key of the grid (``scene``, ``seed``, ``n``, ``mode``, ``dynamics``, ``t_max``, ``sensing``).
        """
        path = Path(folder) / "fleet.json"
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise RecordError(path.name, f"not found in {Path(folder).name}/ (FleetStudy.save writes it)") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            raise RecordError(path.name, f"is not JSON ({error})") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("meta"), dict) or not isinstance(doc.get("rows"), list):
            raise RecordError(path.name, "needs a 'meta' object and a 'rows' list (FleetStudy.save writes them)")
        for k, row in enumerate(doc["rows"]):
            if not isinstance(row, dict) or any(key not in row for key in _GRID):
                raise RecordError(path.name, f"run {k} lacks one of {', '.join(_GRID)}")
        return cls(doc["rows"], doc["meta"])

    def save(self, out: str | Path) -> dict[str, Path]:
        """Write fleet.json (meta, table, rows), fleet.md and fleet.png into ``out``, each atomically."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        doc = {"meta": self.meta, "table": self.table(), "rows": self.rows}
        paths = {"json": atomic_write_text(out / "fleet.json", json.dumps(doc, indent=1) + "\n"),
                 "md": atomic_write_text(out / "fleet.md", self.markdown())}
        import io

        buf = io.BytesIO()
        self.figure().savefig(buf, format="png", dpi=90)
        data = buf.getvalue()
        paths["png"] = atomic_write(out / "fleet.png", lambda fh: fh.write(data))
        return paths


def _seed_text(seeds: list[int]) -> str:
    if seeds and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds))


def _clear(v: float) -> str:
    return f"{v:.1e}" if math.isfinite(v) and abs(v) < 5e-4 else f"{v:.3f}"
