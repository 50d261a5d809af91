"""Command line: ``python -m cbf_lab reproduce|simulate|study ...``.

- ``reproduce --out DIR [--params paper|authors]``: runs S1 and S2 and writes fig1.png ...
  fig5.png, single_integrator.npz, unicycle.npz, report.md and report.json.
- ``simulate FILE.toml --out DIR [--params ...] [--cbf ...] [--escape NAME] [--no-figures]``: any
  scenario; writes its record and figures.
- ``study sampling --out DIR [--escape NAME]``: the sampling study (study.md, study.json, study.png).
- ``study bakeoff --out DIR [--methods ...] [--escape A,B] [--sets ...]``: the liveness bake-off of
  every (CBF method, escape) pair (bakeoff.md, bakeoff.json, bakeoff.png).
  Both studies check every flag and every run (the horizon's steps, each method's rows and
  memory on each scenario) in this process before the first run starts, and run locally
  (``--n-jobs``) or on a Dask cluster (``--scheduler``).
- ``fleet FILE.toml --out DIR [--mode M] [--params ...] [--sensing R] [--resolve rhr|none]
  [--no-animation]``: a fleet scene (:mod:`cbf_lab.fleet`); writes NAME.npz (the FleetRecord),
  NAME.gif (the animation) and NAME_summary.json.
- ``study fleet --out DIR [--seeds 0-19] [--ns 2,4,8,16,32] [--modes ...]``: the fleet study on the
  antipodal swap (fleet.md, fleet.json, fleet.png; :mod:`cbf_lab.study.fleet`).
- ``course student|grade ...``: the course's student edition and grading (:mod:`cbf_lab.course.cli`).

Every input is checked before anything is written. ``reproduce`` writes into a staging folder
beside DIR and swaps it in as a whole, so DIR always holds a complete set of results (the old
one if the run fails or is interrupted); a second ``reproduce`` into the same DIR while one is
writing is refused at once (lock file ``DIR.lock`` beside DIR). ``simulate`` replaces each of
its files atomically, after all of them are written.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import signal
import sys
import threading
from pathlib import Path
from typing import NoReturn

import numpy as np

from cbf_lab.config import CBF_METHODS, ESCAPES
from cbf_lab.errors import ArgumentError, CbfLabError, ScenarioError
from cbf_lab.files import atomic_write, check_out_dir, check_targets, results_folder, safe_name, write_files
from cbf_lab.params import Params, load_params
from cbf_lab.record import Record
from cbf_lab.scenario import Scenario, load_scenario
from cbf_lab.simulation import simulate
from cbf_lab.verdict import COLLISION_TOL

#: Collision points per obstacle for the C12 check (S1 rerun at each).
C12_M = (4, 8, 16, 24)
#: The paper's two scenarios, in the order ``reproduce`` runs them, with their labels.
PAPER_SCENARIOS = (("single_integrator", "S1 single integrator"), ("unicycle", "S2 unicycle"))
FIGURES = tuple(f"fig{i}.png" for i in range(1, 6))
#: Everything ``reproduce`` writes; an existing --out folder may hold only these.
REPRODUCE_FILES = (*FIGURES, *(f"{key}.npz" for key, _ in PAPER_SCENARIOS), "report.md", "report.json")

#: How a refusal of ``study`` names the arguments of :func:`cbf_lab.study.runner.sampling_study`
#: and :func:`cbf_lab.study.bakeoff.bakeoff`: by the flags that set them.
STUDY_FLAGS = {"methods": "--methods", "t_max": "--t-max", "n_jobs": "--n-jobs", "client": "--scheduler",
               "escape": "--escape", "escapes": "--escape", "sets": "--sets", "seeds": "--seeds", "params": "--params"}

#: Exit statuses (also in ``--help``).
EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_INFEASIBLE = 3
EXIT_SOLVER_FAILURE = 4
EXIT_TIMED_OUT = 5
EXIT_UNSAFE = 6
EXIT_CODES = f"""\
exit status:
  0    done (simulate: the robot arrived with its whole body clear of every obstacle;
       reproduce, study: every result written; verdicts are in the report)
  1    an internal error (a bug: please report it with the traceback)
  {EXIT_BAD_INPUT}    bad input, a file-system error, or another run writing the same folder (one
       line "error: PATH: reason"); nothing was written and the old results are intact
  {EXIT_INFEASIBLE}    simulate: the QP of eq. (24) became infeasible (the record up to that step is written)
  {EXIT_SOLVER_FAILURE}    simulate: the QP backend failed on a feasible QP (the record is written)
  {EXIT_TIMED_OUT}    simulate: timed out at t_max without reaching the goal (a failure of the task:
       the record is written); fleet: a robot had not arrived at t_max
  {EXIT_UNSAFE}    simulate: the run collided (the robot's body overlapped an obstacle: exact clearance
       below -{COLLISION_TOL:g} m, outcome "collided") or holds a NaN or an infinity; takes precedence over 3-5;
       fleet: a robot collided with another robot or an obstacle (the same verdict)
  130  interrupted by Ctrl-C (SIGINT), 143 by SIGTERM; no partial results are left behind
"""


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that the same clean-up runs."""


#: The signals main()'s handlers have seen during this command. A handler's exception can be
#: lost: C code that checks for signals in a loop (a plotting or solver library) may clear the
#: error it gets back and go on. So the command also checks this list right before it commits
#: its results (:func:`_stop_if_signalled`), and a Ctrl-C or SIGTERM is never answered with a
#: complete new set of results and exit 0.
_signalled: list[int] = []


def _on_signal(signum: int, frame: object) -> NoReturn:
    _signalled.append(signum)
    raise _Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def _stop_if_signalled() -> None:
    """Raise the interruption of a signal seen earlier, whatever swallowed its exception."""
    if _signalled:
        raise _Terminated() if _signalled[0] == signal.SIGTERM else KeyboardInterrupt()


def _png(fig):
    """A writer of ``fig`` as PNG for :func:`cbf_lab.files.write_files`."""
    return lambda fh: fig.savefig(fh, format="png", dpi=120)


def _progress(label: str, rec: Record) -> None:
    s = rec.summary()
    status = f"arrived at t = {s['arrival_time_s']:.1f} s" if s["arrived"] else f"{s['outcome']} at step {s['outcome_step']}"

    def fmt(v: float | None, unit: str) -> str:
        return "n/a" if v is None else f"{v:.3f} {unit}"

    print(f"{label}: {status} ({s['steps']} steps), min h {fmt(s['min_h_overall'], 'm')}, "
          f"min clearance {fmt(min(s['min_clearance'], default=None), 'm')}, "
          f"median step {fmt(s['step_time_ms']['median'], 'ms')} [{rec.solver}]"
          + (f" -- COLLISION: {rec.message}" if rec.collided else ""), flush=True)


def check_solver(solver: str, source: str) -> str:
    """Refuse a QP backend that is not installed or not supported, before any run.

    Parameters
    ----------
    solver : str
        qpsolvers backend name.
    source : str
        Where the name came from: ``"--solver"`` or the parameter set.

    Returns
    -------
    str
        ``solver`` unchanged.

    Raises
    ------
    ScenarioError
        Naming the source, the key ``solver`` and the value, and listing the usable backends.
    """
    if solver == "daqp" and importlib.util.find_spec("daqp") is not None:
        # The controller calls daqp directly (cbf_lab.controller): usable without qpsolvers, whose
        # import loads scipy.sparse and every installed backend (about a third of a second).
        return solver
    from cbf_lab.controller import available_solvers

    usable = available_solvers()
    if solver not in usable:
        raise ScenarioError(source, "solver", solver, f"not a usable QP backend here; use one of {', '.join(usable)}")
    return solver


def _load(name: str, params_name: str, solver: str | None) -> tuple[Scenario, Params]:
    """A scenario (by name or path) and its parameter set, both checked, and the solver checked."""
    scenario = load_scenario(name)
    safe_name(scenario.name, scenario.source)
    params = load_params(params_name, scenario.dynamics)
    if solver is not None:
        check_solver(solver, "--solver")
    else:
        check_solver(params.solver, str(params_name) if str(params_name).endswith(".toml")
                     else f"parameter set {str(params_name)!r}")
    return scenario, params


def reproduce(out: Path, params_name: str = "paper", solver: str | None = None) -> dict[str, Record]:
    """Run S1 and S2 and write every figure, record and report into ``out``, as a whole.

    Both scenarios, both parameter tables and the solver are checked before anything is
    written; the results are written into a staging folder beside ``out`` and replace ``out``
    only when complete (see :func:`cbf_lab.files.results_folder`).

    Parameters
    ----------
    out : pathlib.Path
        Output folder (created if needed; if it exists it may hold only :data:`REPRODUCE_FILES`, as
        regular files: a user's file, or a folder or link with a result's name, is refused, never deleted).
    params_name : str
        Parameter set name or path (default ``"paper"``).
    solver : str or None
        qpsolvers backend (None: the parameter set's).

    Returns
    -------
    dict
        ``{"single_integrator": Record, "unicycle": Record}``.

    Raises
    ------
    CbfLabError
        Bad input, or ``out`` cannot be replaced, e.g. its lock file ``OUT.lock`` or a staging
        path beside it is a symbolic link or not a run's (nothing is written).
    OSError
        From the file system (``out`` is left as it was).
    """
    from cbf_lab.output.plotting import fig1_collision_points, fig_cbf_controls, fig_snapshots
    from cbf_lab.output.report import write_report

    plan = {key: _load(key, params_name, solver) for key, _ in PAPER_SCENARIOS}
    records: dict[str, Record] = {}
    with results_folder(out, REPRODUCE_FILES) as staging:
        for key, label in PAPER_SCENARIOS:
            scenario, params = plan[key]
            rec = simulate(scenario, params, solver=solver)
            rec.save(staging / f"{key}.npz")
            records[key] = rec
            _progress(label, rec)
        s1, p1 = plan["single_integrator"]
        rect = s1.obstacles[1].shape
        figures = (fig1_collision_points(rect, p1.M, p1.sampling), fig_snapshots(records["single_integrator"]),
                   fig_cbf_controls(records["single_integrator"]), fig_snapshots(records["unicycle"]),
                   fig_cbf_controls(records["unicycle"]))
        for name, fig in zip(FIGURES, figures):
            atomic_write(staging / name, _png(fig))
        # C12: S1 again with sparser sampling; exact clearance against the sampled h.
        c12 = []
        for M in C12_M:
            run = simulate(s1, dataclasses.replace(p1, M=M), solver=solver)
            c12.append({"M": M, "min_h": float(run.min_h.min()), "min_clearance": float(run.clearance.min()),
                        "outcome": run.outcome, "loop_outcome": run.loop_outcome, "invalid": run.first_non_finite()})
        write_report(staging, records, {"c11_points": len(rect.sample_boundary(p1.M, mode=p1.sampling)), "c12": c12})
        _stop_if_signalled()  # before the swap: a Ctrl-C whose exception was lost still keeps the old results
    print(f"wrote {', '.join(REPRODUCE_FILES)} to {out}")
    return records


def simulate_file(path: Path, out: Path, params_name: str = "paper", solver: str | None = None,
                  cbf: str | None = None, escape: str | None = None, figures: bool = True) -> Record:
    """Simulate any scenario file and write ``<name>.npz``, ``<name>_snapshots.png``, ``<name>_cbf_controls.png``.

    The scenario, the parameter set, the solver, ``out`` and the three target paths (each
    must be a regular file if it exists: a folder or a symbolic link there is refused) are
    checked first. The files are written as one unit (:func:`cbf_lab.files.write_files`):
    afterwards all three are new, or, on any failure, all three are the old ones (a file that
    did not exist before does not exist after); other files in ``out`` are never touched.
    ``figures=False`` (``--no-figures``) writes the record only and never imports matplotlib.
    """
    scenario, params = _load(str(path), params_name, solver)
    check_out_dir(out)
    name = scenario.name
    targets = [out / f"{name}.npz", *((out / f"{name}_snapshots.png", out / f"{name}_cbf_controls.png")
                                      if figures else ())]
    check_targets(targets)
    rec = simulate(scenario, params, solver=solver, cbf=cbf, escape=escape)
    out.mkdir(parents=True, exist_ok=True)
    writers = [rec.write_npz]
    if figures:
        from cbf_lab.output.plotting import fig_cbf_controls, fig_snapshots

        writers += [_png(fig_snapshots(rec)), _png(fig_cbf_controls(rec))]
    write_files(dict(zip(targets, writers)), before_commit=_stop_if_signalled)
    _progress(name, rec)
    return rec


def fleet_file(path: str, out: Path, mode: str | None = None, params_name: str = "paper", sensing: float | None = None,
               resolve: str = "rhr", animation: bool = True):
    """``fleet``: simulate a fleet scene and write NAME.npz, NAME.gif and NAME_summary.json as one unit.

    The scene, the flags, ``out`` and the targets are checked before the run; the files are
    written together (:func:`cbf_lab.files.write_files`): all new, or on any failure all old.
    Returns the :class:`~cbf_lab.fleet.record.FleetRecord`.
    """
    import json

    from cbf_lab.fleet import load_fleet, simulate_fleet
    from cbf_lab.fleet.modes import mode_of
    from cbf_lab.fleet.simulate import SENSING_RADIUS

    mode_of(mode, "fleet", "--mode")
    if sensing is not None and not (np.isfinite(sensing) and 0 < sensing <= 6.0):
        raise ArgumentError("fleet", "--sensing", sensing, "must be a radius in (0, 6] metres")
    fleet = load_fleet(path)
    check_out_dir(out)
    name = safe_name(fleet.name, str(path))
    targets = [out / f"{name}.npz", out / f"{name}_summary.json", *((out / f"{name}.gif",) if animation else ())]
    check_targets(targets)
    rec = simulate_fleet(fleet, params_name, mode, sensing=SENSING_RADIUS if sensing is None else sensing,
                         resolve=resolve)
    summary = rec.summary()
    text = json.dumps(summary, indent=2) + "\n"
    writers = [rec.write_npz, lambda fh: fh.write(text.encode())]
    if animation:
        from cbf_lab.output.fleet_animation import encode

        data = encode(rec, "gif")
        writers.append(lambda fh: fh.write(data))
    out.mkdir(parents=True, exist_ok=True)
    write_files(dict(zip(targets, writers)), before_commit=_stop_if_signalled)
    t_goal = summary["time_to_goal_max_s"]
    print(f"{name}: {rec.n} robots, mode {rec.mode}: safety {summary['safety_rate']:.3f}, arrival "
          f"{summary['arrival_rate']:.3f}, success {summary['success_rate']:.3f}; last arrival "
          f"{'-' if t_goal is None else f'{t_goal:.1f} s'}; median step {summary['agent_step_ms_median']:.3f} ms "
          f"per agent; wrote {', '.join(p.name for p in targets)} to {out}")
    return rec


def fleet_outcome(rec) -> tuple[int, str]:
    """Exit status and reason of a fleet run: 6 when a robot collided, 5 when one had not arrived, else 0."""
    if rec.collided.any():
        first = next(c for c in rec.collisions if c is not None)
        who = rec.names[int(np.flatnonzero(rec.collided)[0])]
        return EXIT_UNSAFE, f"robot {who!r} {first.message}"
    if not rec.reached.all():
        late = [rec.names[r] for r in np.flatnonzero(~rec.reached)]
        return EXIT_TIMED_OUT, (f"{len(late)} of {rec.n} robots had not arrived at t_max = {rec.t[-1]:.1f} s: "
                                f"{', '.join(late[:8])}{' ...' if len(late) > 8 else ''}")
    return EXIT_OK, ""


def run_outcome(rec: Record) -> tuple[int, str]:
    """Exit status and one-line reason for a simulated run (see :data:`EXIT_CODES`).

    Returns
    -------
    status : int
        0 arrived (and so clear: a collided run is never "arrived"), 3 infeasible, 4 solver
        failure, 5 timed out, 6 unsafe (outcome "collided", :func:`cbf_lab.verdict.collision`,
        or a NaN / inf in the record, whatever the outcome).
    reason : str
        Empty for status 0.
    """
    invalid = rec.first_non_finite()
    if invalid:
        return EXIT_UNSAFE, f"invalid run: {invalid}"
    if rec.collided:
        return EXIT_UNSAFE, rec.message
    if rec.outcome in ("infeasible", "solver_failure"):
        code = EXIT_INFEASIBLE if rec.outcome == "infeasible" else EXIT_SOLVER_FAILURE
        return code, f"{rec.outcome.replace('_', ' ')}: {rec.message}"
    if rec.outcome == "deadlocked":
        gap = float(np.linalg.norm(rec.pose[-1, :2] - rec.goal[:2]))
        return EXIT_TIMED_OUT, (f"deadlocked at step {rec.outcome_step} (t = {rec.t[rec.outcome_step]:.1f} s) until "
                                f"t_max = {rec.params.t_max:g} s; distance to the goal {gap:.3f} m")
    if rec.outcome == "timed_out":
        gap = float(np.linalg.norm(rec.pose[-1, :2] - rec.goal[:2]))
        return EXIT_TIMED_OUT, (f"timed out while moving: the goal was not reached within t_max = {rec.params.t_max:g} s "
                                f"({rec.steps} steps); distance to the goal {gap:.3f} m")
    return EXIT_OK, ""


def run_study(kind: str, out: Path, seeds: Path | None = None, methods: str | None = None,
              n_jobs: int | None = None, scheduler: str | None = None, t_max: float | None = None,
              params_name: str = "paper", progress: bool = True, escape: str | None = None,
              sets: str | None = None):
    """``study sampling``: the sampling study (study.md, .json, .png); ``study bakeoff``: the liveness
    bake-off of :mod:`cbf_lab.study.bakeoff` (bakeoff.md, .json, .png).

    Parameters
    ----------
    kind : {"sampling", "bakeoff"}
        Which study.
    out : pathlib.Path
        Output folder (created if needed; checked before the study runs).
    seeds : pathlib.Path or None
        Seed-set file (default ``data/study/seeds.toml``).
    methods : str or None
        Comma-separated method labels (default :data:`cbf_lab.study.methods.DEFAULT_METHODS`).
    n_jobs : int or None
        Local worker processes (default: all cores).
    scheduler : str or None
        Dask scheduler address; runs on that cluster instead of locally (either study).
    t_max : float or None
        Horizon in seconds (default the parameter set's).
    params_name : str
        Parameter set (default ``"paper"``).
    progress : bool
        Show a progress bar.
    escape : str or None
        Sampling: the one escape every method runs with (default "none"). Bake-off: comma-separated
        escapes to combine with every method (default all of :data:`cbf_lab.liveness.ESCAPES`).
    sets : str or None
        Bake-off only: comma-separated sets (default ``study,paper,deadlock``).

    Returns
    -------
    cbf_lab.study.results.StudyResult or cbf_lab.study.bakeoff.BakeoffResult
    """
    from cbf_lab.study.runner import DEFAULT_METHODS, sampling_study

    source = f"study {kind}"
    names = {**STUDY_FLAGS, "source": source}

    def split(flag: str, text: str | None) -> tuple[str, ...] | None:
        """The comma-separated names of a flag (None when it is absent); an empty one is refused."""
        if text is None:
            return None
        items = tuple(m.strip() for m in text.split(","))
        if items == ("",):
            return ()  # the study refuses "none given" with the list it accepts
        if not all(items):
            raise ArgumentError(source, flag, text, "holds an empty name between commas; separate the names "
                                                    "by single commas, e.g. M24,exact")
        return items

    if kind == "fleet":
        raise ArgumentError(source, "kind", kind, "the fleet study has its own flags; call run_fleet_study")
    if kind == "bakeoff":
        check_out_dir(out)
        return _run_bakeoff(out, split("--methods", methods), split("--escape", escape), split("--sets", sets), seeds,
                            n_jobs, t_max, params_name, scheduler, names)
    if kind != "sampling":  # argparse's choices already refuse it; kept for direct calls
        raise ValueError(f"unknown study {kind!r}; use 'sampling' or 'bakeoff'")
    if sets is not None:
        raise ArgumentError(source, "--sets", sets, "is for 'study bakeoff' only; leave it out")
    check_out_dir(out)
    names_given = split("--methods", methods)
    result = sampling_study(seeds, methods=DEFAULT_METHODS if names_given is None else names_given, client=scheduler,
                            n_jobs=n_jobs, progress=progress, params=params_name, t_max=t_max,
                            escape="none" if escape is None else escape, argument_names=names)
    paths = result.save(out)
    print(result.table_markdown())
    print(f"wrote {', '.join(p.name for p in paths.values())} to {out} "
          f"({result.meta['scenarios']} scenarios x {len(result.methods)} methods, "
          f"{result.meta['backend']}, {result.meta['wall_time_s']:.1f} s)")
    return result


def run_fleet_study(out: Path, seeds: str | None = None, ns: str | None = None, modes: str | None = None,
                    scenes: str | None = None, n_jobs: int | None = None, scheduler: str | None = None,
                    t_max: float | None = None, partial: Path | None = None, progress: bool = True):
    """``study fleet``: seeds x N x mode on the antipodal swap and the doorway (fleet.md, fleet.json, fleet.png).

    With ``--partial FILE`` every finished run is appended to FILE (JSON lines) as it comes and a
    run already there is skipped, so the same command resumes an interrupted study.
    """
    from cbf_lab.study.fleet import FLEET_NS, FLEET_SEEDS, SCENES, fleet_study, parse_seeds

    source = "study fleet"
    check_out_dir(out)

    def names(flag: str, text: str | None, default):
        if text is None:
            return tuple(default)
        items = tuple(v.strip() for v in text.split(","))
        if not all(items):
            raise ArgumentError(source, flag, text, "holds an empty name between commas")
        return items

    try:
        n_list = tuple(int(v) for v in names("--ns", ns, map(str, FLEET_NS)))
    except ValueError:
        raise ArgumentError(source, "--ns", ns, "give robot counts as a comma list, e.g. 2,4,8") from None
    seed_list = FLEET_SEEDS if seeds is None else parse_seeds(str(seeds), source)
    if t_max is not None and not (np.isfinite(t_max) and 0 < t_max <= 3600):
        raise ArgumentError(source, "--t-max", t_max, "must be a number of seconds in (0, 3600]")
    from cbf_lab.fleet.modes import MODES

    result = fleet_study(seed_list, n_list, names("--modes", modes, MODES), scenes=names("--scenes", scenes, SCENES),
                         t_max=60.0 if t_max is None else t_max, n_jobs=n_jobs, client=scheduler, partial=partial,
                         progress=progress)
    paths = result.save(out)
    print(result.markdown())
    print(f"wrote {', '.join(p.name for p in paths.values())} to {out} ({result.meta['runs']} runs, "
          f"{result.meta['backend']}, {result.meta['wall_time_s']:.1f} s)")
    return result


def _run_bakeoff(out: Path, methods, escapes, sets, seeds, n_jobs, t_max, params_name, scheduler, names):
    """``study bakeoff``: every (method, escape) pair on the chosen sets; writes bakeoff.md/.json/.png."""
    from cbf_lab.study.bakeoff import DEFAULT_ESCAPES, DEFAULT_METHODS, SETS, bakeoff

    result = bakeoff(DEFAULT_METHODS if methods is None else methods, DEFAULT_ESCAPES if escapes is None else escapes,
                     SETS if sets is None else sets, n_jobs, params=params_name, t_max=t_max, seeds=seeds,
                     client=scheduler, argument_names=names)
    paths = result.save(out)
    print(result.markdown())
    print(f"wrote {', '.join(p.name for p in paths.values())} to {out} ({len(result.runs)} runs, "
          f"{result.meta['backend']}, {result.meta['wall_time_s']:.1f} s)")
    return result


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line ``error: ...`` with exit status 2."""

    def error(self, message: str) -> NoReturn:
        print(f"error: {self.prog}: {message} (see --help)", file=sys.stderr)
        sys.exit(EXIT_BAD_INPUT)


def _nonempty(what: str):
    def check(text: str) -> str:
        if not text.strip():
            raise argparse.ArgumentTypeError(f"{what} is empty")
        return text
    check.__name__ = what
    return check


def _folder(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError("the output folder is empty; give a folder, e.g. --out results/")
    return Path(text)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m cbf_lab``."""
    fmt = argparse.RawDescriptionHelpFormatter
    parser = _Parser(prog="python -m cbf_lab", description=__doc__.splitlines()[0], epilog=EXIT_CODES,
                     formatter_class=fmt)
    sub = parser.add_subparsers(dest="command", required=True)
    rp = sub.add_parser("reproduce", help="run S1 and S2, write every figure and number of the paper",
                        epilog=EXIT_CODES, formatter_class=fmt,
                        description="Run S1 and S2 and write every figure and number of the paper into --out, "
                                    "as a whole: the folder is replaced only when every file is complete; a second "
                                    "run into the same folder while one is writing is refused (lock OUT.lock).")
    rp.add_argument("--out", type=_folder, default=Path("results"),
                    help="output folder (default: results/); replaced as a whole, so it may hold only results")
    rp.add_argument("--params", type=_nonempty("--params"), default="paper",
                    help="parameter set: paper (default), authors, or a .toml path")
    rp.add_argument("--solver", type=_nonempty("--solver"), default=None,
                    help="qpsolvers backend (default: the parameter set's)")
    sp = sub.add_parser("simulate", help="simulate one scenario file", epilog=EXIT_CODES, formatter_class=fmt,
                        description="Simulate one scenario file and write NAME.npz, NAME_snapshots.png and "
                                    "NAME_cbf_controls.png into --out (NAME: the scenario's name).")
    sp.add_argument("scenario", type=_nonempty("the scenario file"), help="scenario .toml file (or a shipped name)")
    sp.add_argument("--out", type=_folder, required=True, help="output folder")
    sp.add_argument("--params", type=_nonempty("--params"), default="paper",
                    help="parameter set: paper (default), authors, or a .toml path")
    sp.add_argument("--solver", type=_nonempty("--solver"), default=None, help="qpsolvers backend")
    sp.add_argument("--cbf", choices=CBF_METHODS, default=None,
                    help="CBF method (default: the scenario file's, else the parameter set's)")
    sp.add_argument("--escape", choices=ESCAPES, default=None,
                    help="deadlock escape (default: the parameter set's, 'none' in the shipped sets)")
    sp.add_argument("--no-figures", action="store_true", help="write the record only (no figures, no matplotlib)")
    st = sub.add_parser("study", help="run a study over the seeded random scenarios", epilog=EXIT_CODES,
                        formatter_class=fmt)
    st.add_argument("kind", choices=["sampling", "bakeoff", "fleet"],
                    help="sampling: sampled CBF at several M vs the exact CBF; "
                         "bakeoff: every (CBF method, deadlock escape) pair; "
                         "fleet: seeds x N x fleet mode on the antipodal swap and the doorway")
    st.add_argument("--out", type=_folder, required=True, help="output folder for study.md, study.json, study.png")
    st.add_argument("--seeds", type=Path, default=None,
                    help="seed-set file (default: data/study/seeds.toml); fleet: seeds as A-B or a list (default 0-19)")
    st.add_argument("--methods", default=None,
                    help="comma-separated methods, e.g. M8,M24,spacing0.1,exact (default: all of the study)")
    st.add_argument("--n-jobs", type=int, default=None, help="local worker processes (default: all cores)")
    st.add_argument("--scheduler", type=_nonempty("--scheduler"), default=None,
                    help="Dask scheduler address, e.g. tcp://host:8786 (one that does not answer is an error within 10 s)")
    st.add_argument("--t-max", type=float, default=None, help="horizon in seconds (default: the parameter set's)")
    st.add_argument("--params", type=_nonempty("--params"), default="paper",
                    help="parameter set: paper (default), authors, or a .toml path")
    st.add_argument("--no-progress", action="store_true", help="no progress bar")
    st.add_argument("--escape", default=None,
                    help=f"sampling: the escape every method uses (one of {', '.join(ESCAPES)}; default none); "
                         "bakeoff: comma-separated escapes (default: all)")
    st.add_argument("--sets", default=None, help="bakeoff: comma-separated sets of study,paper,deadlock (default: all)")
    st.add_argument("--ns", default=None, help="fleet: comma-separated robot counts (default 2,4,8,16,32)")
    st.add_argument("--modes", default=None, help="fleet: comma-separated fleet modes (default: all)")
    st.add_argument("--scenes", default=None, help="fleet: swap,doorway (default: both)")
    st.add_argument("--partial", type=Path, default=None,
                    help="fleet: JSON-lines file of finished runs, appended as they come; runs in it are skipped")
    fp = sub.add_parser("fleet", help="simulate a fleet scene of whole-body robots", epilog=EXIT_CODES,
                        formatter_class=fmt,
                        description="Simulate a fleet scene (cbf_lab.fleet) and write NAME.npz, NAME.gif and "
                                    "NAME_summary.json into --out (NAME: the scene's name).")
    fp.add_argument("scene", type=_nonempty("the scene file"), help="fleet scene .toml file (or a shipped name)")
    fp.add_argument("--out", type=_folder, required=True, help="output folder")
    fp.add_argument("--mode", type=_nonempty("--mode"), default=None,
                    help="fleet mode: exact-reciprocal (default), exact-noncooperative, sampled-reciprocal, "
                         "sampled-noncooperative, centralized, disc (cbf_lab.fleet.modes)")
    fp.add_argument("--params", type=_nonempty("--params"), default="paper",
                    help="parameter set of each robot's dynamics: paper (default), authors")
    fp.add_argument("--sensing", type=float, default=None, help="sensing radius in metres, at most 6 (default 5)")
    fp.add_argument("--resolve", choices=("rhr", "none"), default="rhr",
                    help="deadlock resolution: right-hand rule and stall escape (default), or none")
    fp.add_argument("--no-animation", action="store_true", help="write the record and the summary only")
    sub.add_parser("course", add_help=False, help="the course: student edition and grading (see course --help)")
    return parser


def _os_error_line(exc: OSError) -> str:
    """``PATH: reason`` for an OSError (``reason`` alone when it names no file)."""
    if exc.filename is None:
        return str(exc.strerror or exc)
    path = f"{exc.filename} -> {exc.filename2}" if exc.filename2 is not None else str(exc.filename)
    return f"{path}: {exc.strerror or exc}"


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status (see :data:`EXIT_CODES`)."""
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["course"]:  # the course's own parser; imported only here (the core never imports it)
        from cbf_lab.course.cli import main as course_main

        return course_main(argv[1:])
    args = build_parser().parse_args(argv)
    in_main_thread = threading.current_thread() is threading.main_thread()
    _signalled.clear()
    previous = {sig: signal.signal(sig, _on_signal) for sig in (signal.SIGINT, signal.SIGTERM)} if in_main_thread else {}
    try:
        if args.command == "reproduce":
            reproduce(args.out, args.params, args.solver)
        elif args.command == "simulate":
            status, reason = run_outcome(simulate_file(args.scenario, args.out, args.params, args.solver, args.cbf,
                                                       args.escape, not args.no_figures))
            if status:
                print(f"{args.scenario}: {reason}", file=sys.stderr)
            return status
        elif args.command == "fleet":
            status, reason = fleet_outcome(fleet_file(args.scene, args.out, args.mode, args.params, args.sensing,
                                                      args.resolve, not args.no_animation))
            if status:
                print(f"{args.scene}: {reason}", file=sys.stderr)
            return status
        elif args.command == "study" and args.kind == "fleet":
            run_fleet_study(args.out, args.seeds, args.ns, args.modes, args.scenes, args.n_jobs, args.scheduler,
                            args.t_max, args.partial, not args.no_progress)
        elif args.command == "study":
            for flag, value in (("--ns", args.ns), ("--modes", args.modes), ("--scenes", args.scenes),
                                ("--partial", args.partial)):
                if value is not None:
                    raise ArgumentError(f"study {args.kind}", flag, str(value), "is for 'study fleet' only; leave it out")
            run_study(args.kind, args.out, args.seeds, args.methods, args.n_jobs, args.scheduler, args.t_max,
                      args.params, not args.no_progress, args.escape, args.sets)
    except (CbfLabError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"error: {_os_error_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except MemoryError:
        print("error: out of memory; reduce the horizon t_max, the number of points M or the number of steps",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        term = isinstance(exc, _Terminated)
        print(f"error: interrupted by {'SIGTERM' if term else 'SIGINT (Ctrl-C)'}; no partial results were left behind",
              file=sys.stderr)
        return 143 if term else 130
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return EXIT_OK
