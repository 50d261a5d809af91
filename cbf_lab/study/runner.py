"""Running the sampling study: every method on every scenario of a seed set, in parallel.

Over a seeded set of random scenarios (:mod:`cbf_lab.study.generator`, ``data/study/seeds.toml``)
every scenario is run under the paper's parameter set with several CBF methods
(:class:`cbf_lab.study.methods.Method`: sampled at M points or at a spacing, exact, exact with
the discrete-time guard), and each run is scored with the *exact* clearance between the
robot's polygon and the obstacles (:func:`cbf_lab.geometry.clearance.clearance`), not with
the CBF's own h. The runs come back as a :class:`cbf_lab.study.results.StudyResult`.

:func:`sampling_study` runs the (scenario, method) pairs in parallel on all local cores by
default (:class:`concurrent.futures.ProcessPoolExecutor`; "fork" when the calling process
has one thread, else "spawn", which needs the usual ``if __name__ == "__main__":`` guard
in a calling script), on a Dask cluster when given a :class:`distributed.Client` or a
scheduler address, or serially with ``n_jobs=1``. A task is one scenario with all its methods:
it rebuilds the scenario from its seed once, runs the methods in order, and simulates a method
whose parameters equal an earlier one's only once (``exact_guard`` on a robot that does not
turn). The simulation is deterministic, so the rows are bit-identical whichever way they ran
(:meth:`StudyResult.identity` leaves out only the wall-clock step times). Results are put back
in task order, never in completion order.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from cbf_lab.config import ESCAPES, MAX_STEPS
from cbf_lab.errors import ArgumentError, ScenarioError
from cbf_lab.params import MODELS, Params, load_params
from cbf_lab.scenario import Scenario
from cbf_lab.simulation import simulate
from cbf_lab.study.generator import SEED_SET, check_seed, load_seed_set, random_scenario
from cbf_lab.study.methods import DEFAULT_METHODS, NAMED_METHODS, Method, method_params
from cbf_lab.study.results import PENETRATION_TOL, RunResult, StudyResult
from cbf_lab.verdict import COLLISION_TOL

__all__ = ["DEFAULT_METHODS", "check_methods", "check_options", "check_runs", "pool_start_method", "run_on_dask",
           "run_one", "run_tasks", "sampling_study"]


@functools.lru_cache(maxsize=4)
def _scenario(seed: int, dynamics: str) -> Scenario:
    """:func:`random_scenario` of a seed, kept for the next few calls: a study runs every method on
    it in turn (a scenario is a pure function of its seed, and nothing changes it)."""
    return random_scenario(seed, dynamics)


def _run_params(scenario: Scenario, params: str | Params, dynamics: str, method: Method,
                t_max: float | None) -> Params:
    """The parameters of one run: the set (loaded if named), the method's values, the horizon."""
    p = method_params(scenario, params if isinstance(params, Params) else load_params(params, dynamics), method)
    return dataclasses.replace(p, t_max=float(t_max)) if t_max is not None else p


def run_one(seed: int, dynamics: str, method: Method | str, params: str | Params = "paper",
            t_max: float | None = None, escape: str = "none") -> RunResult:
    """Simulate one random scenario under one method and score it with the exact clearance.

    Parameters
    ----------
    seed : int
        Scenario seed (:func:`cbf_lab.study.generator.random_scenario`).
    dynamics : {"single_integrator", "unicycle"}
        Robot model.
    method : Method or str
        The method, or its label (:meth:`~cbf_lab.study.methods.Method.parse`).
    params : str or Params
        Parameter set name or .toml path (default the paper's), or the set itself (loaded
        for ``dynamics``; the study loads each set once and passes it).
    t_max : float, optional
        Horizon in seconds (default the parameter set's, 20 s).
    escape : str
        Deadlock escape (:mod:`cbf_lab.liveness`; default "none").

    Returns
    -------
    RunResult

    Raises
    ------
    TypeError
        If ``seed`` is not an integer.
    ValueError
        On a negative seed, unknown dynamics or method name.
    """
    method = Method.parse(method)
    scenario = _scenario(check_seed(seed), dynamics) if dynamics in MODELS else random_scenario(seed, dynamics)
    p = _run_params(scenario, params, dynamics, method, t_max)
    rec = simulate(scenario, p, escape=escape)
    clearance = rec.clearance
    k, i = np.unravel_index(int(np.argmin(clearance)), clearance.shape)
    n_obs = max(1, len(scenario.obstacles))
    return RunResult(
        seed=int(seed), dynamics=dynamics, method=method.label, outcome=rec.outcome, outcome_step=int(rec.outcome_step),
        steps=rec.steps, min_clearance=float(clearance[k, i]), min_clearance_step=int(k),
        min_clearance_obstacle=int(i), min_h=float(rec.min_h.min()) if rec.min_h.size else math.inf,
        points_per_obstacle=len(rec.collision_points) / n_obs,
        max_qp_violation=float(np.max(rec.max_violation, initial=0.0)), discrete_guard=float(p.discrete_guard),
        median_step_ms=float(np.median(rec.step_time)) * 1e3 if rec.step_time.size else math.nan,
        loop_outcome=rec.loop_outcome,
    )


def _same_run(p: Params) -> Params:
    """A run's parameters without their name (two methods with equal ones give the same run)."""
    return dataclasses.replace(p, name="")


def _run_task(task: tuple) -> list[RunResult]:
    """Worker entry point: every method of one scenario, ``run_one(seed, dynamics, m, ...)`` in order.

    A method whose parameters equal an earlier one's on this scenario (the sized guard is 0 for
    a robot that does not turn, so ``exact_guard`` is ``exact`` on single-integrator seeds) is
    not simulated again: its row is the earlier run's under its own label (the same numbers bit
    for bit, the step time included). A failing run is named in the error (the worker's
    traceback is lost across processes).
    """
    seed, dynamics, methods, params, t_max, escape = task
    out: list[RunResult] = []
    done: dict[Params, RunResult] = {}
    for label in methods:
        try:
            method = Method.parse(label)
            key = _same_run(_run_params(_scenario(seed, dynamics), params, dynamics, method, t_max))
            if key in done:
                out.append(dataclasses.replace(done[key], method=method.label))
                continue
            out.append(run_one(seed, dynamics, method, params, t_max, escape))
            done[key] = out[-1]
        except Exception as exc:
            raise RuntimeError(f"study run seed={seed} dynamics={dynamics} method={label} failed: "
                               f"{type(exc).__name__}: {exc}") from exc
    return out


def _normalise_seeds(seeds: Any) -> list[tuple[int, str]]:
    if seeds is None:
        return load_seed_set()
    if isinstance(seeds, (str, Path)):
        return load_seed_set(seeds)
    pairs = []
    for item in seeds:
        if not (isinstance(item, (tuple, list)) and len(item) == 2):
            raise TypeError(f"seeds must be (seed, dynamics) pairs, got {item!r}")
        seed, dyn = item
        if dyn not in MODELS:
            raise ValueError(f"unknown dynamics {dyn!r} for seed {seed!r}; use one of {', '.join(MODELS)}")
        pairs.append((check_seed(seed), dyn))
    if not pairs:
        raise ValueError("no seeds given")
    return pairs


def _seeds_label(seeds: Any, n: int) -> str:
    """How the seeds were given, for the report (a path relative to the repository if inside it)."""
    if seeds is None or isinstance(seeds, (str, Path)):
        path = Path(SEED_SET if seeds is None else seeds).resolve()
        try:
            return str(path.relative_to(SEED_SET.parents[2]))
        except ValueError:
            return path.name
    return f"{n} (seed, dynamics) pairs given"


def _progress_bar(total: int, progress: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc="sampling study", unit="run", disable=not progress, smoothing=0.1)


def sampling_study(
    seeds: Sequence[tuple[int, str]] | str | Path | None = None,
    methods: Sequence[Method | str] = DEFAULT_METHODS,
    client: Any = None,
    n_jobs: int | None = None,
    progress: bool = True,
    *,
    params: str = "paper",
    t_max: float | None = None,
    escape: str = "none",
    argument_names: Mapping[str, str] | None = None,
) -> StudyResult:
    """Run every method on every scenario of a seed set and collect the rows.

    Parameters
    ----------
    seeds : sequence of (int, str), str, pathlib.Path or None
        ``(seed, dynamics)`` pairs, or a seed-set file (see
        :func:`cbf_lab.study.generator.load_seed_set`); None: ``data/study/seeds.toml``.
    methods : sequence of Method or str
        Methods or their labels (:meth:`~cbf_lab.study.methods.Method.parse`); default
        :data:`~cbf_lab.study.methods.DEFAULT_METHODS`.
    client : distributed.Client or str, optional
        Run on this Dask cluster (a Client, or a scheduler address such as
        ``"tcp://host:8786"``, for which a Client is opened and closed here).
    n_jobs : int, optional
        Local worker processes when no client is given; default ``os.cpu_count()``;
        1 runs serially in this process.
    progress : bool
        Show a tqdm progress bar.
    params : str
        Parameter set (default ``"paper"``).
    t_max : float, optional
        Horizon in seconds (default the parameter set's).
    escape : str
        The deadlock escape every method runs with (:mod:`cbf_lab.liveness`; default "none").
    argument_names : mapping or None
        How a refusal names the arguments (``{"t_max": "--t-max", ..., "source": "study
        sampling"}`` from the CLI); default their own names and ``"sampling_study()"``.

    Every argument and every run (:func:`check_runs`) is checked here, before the first run
    starts, so a bad horizon or method is an :class:`~cbf_lab.errors.ArgumentError` of this
    process, never a failure inside a worker.

    Returns
    -------
    StudyResult
        Runs in task order (scenario by scenario, methods in the given order), identical
        bit for bit (timing aside) for any ``n_jobs`` or cluster.

    Raises
    ------
    TypeError, ValueError
        On a bad seed or dynamics.
    ArgumentError
        On a bad method, ``n_jobs``, ``t_max`` or escape, or a run they make impossible.
    RuntimeError
        If a run fails (names the seed and the method).
    """
    source = (argument_names or {}).get("source", "sampling_study()")
    pairs = _normalise_seeds(seeds)
    methods = check_methods(methods, source=source, names=argument_names)
    check_options(t_max, n_jobs, client, source=source, names=argument_names)
    if escape not in ESCAPES:
        raise ArgumentError(source, _name(argument_names, "escape"), escape,
                            f"unknown escape {escape!r}; use one of {', '.join(ESCAPES)}")
    # Every run checked here, before any starts (each set read once).
    sets = check_runs([(f"seed {seed} ({dyn})", random_scenario(seed, dyn)) for seed, dyn in pairs], methods,
                      params, t_max, source=source, names=argument_names)
    p0 = sets[pairs[0][1]]
    tasks = [(seed, dyn, tuple(methods), sets[dyn], t_max, escape) for seed, dyn in pairs]  # one per scenario
    results: list[list[RunResult] | None] = [None] * len(tasks)
    t0 = time.perf_counter()

    def make_bar():
        return _progress_bar(len(tasks) * len(methods), progress)

    backend, workers = run_tasks(_run_task, tasks, results, client=client, n_jobs=n_jobs, make_bar=make_bar)
    meta = {
        "study": "sampling",
        "escape": escape,
        "params": params,
        "t_max": float(t_max) if t_max is not None else p0.t_max,
        "dt": p0.dt,
        "seeds": _seeds_label(seeds, len(pairs)),
        "scenarios": len(pairs),
        "backend": backend,
        "workers": workers,
        "wall_time_s": round(time.perf_counter() - t0, 3),
        "penetration_tol_m": PENETRATION_TOL, "collision_tolerance_m": COLLISION_TOL,
    }
    return StudyResult([r for rows in results if rows is not None for r in rows], methods, meta)


def _name(names: Mapping[str, str] | None, argument: str) -> str:
    """How an argument is called in a refusal: its flag when the CLI passes ``names``, else itself."""
    return (names or {}).get(argument, argument)


def check_methods(methods: Sequence[Method | str], *, source: str = "sampling_study()",
                  names: Mapping[str, str] | None = None) -> list[str]:
    """The labels of the methods, in order.

    Raises
    ------
    ArgumentError
        For an unknown method, none, or one listed twice.
    """
    methods = list(methods)
    key = _name(names, "methods")
    if not methods:
        raise ArgumentError(source, key, ",".join(map(str, methods)),
                            f"no methods given; give e.g. M24,exact (known: {', '.join(NAMED_METHODS)})")
    labels = []
    for m in methods:
        try:
            labels.append(Method.parse(m).label)
        except ValueError as exc:
            raise ArgumentError(source, key, m if isinstance(m, str) else repr(m), str(exc)) from None
    twice = [m for i, m in enumerate(labels) if m in labels[:i]]
    if twice:
        raise ArgumentError(source, key, ",".join(labels), f"method {twice[0]!r} is listed twice; list each once")
    return labels


def check_options(t_max: float | None, n_jobs: int | None, client: Any = None, *, source: str = "sampling_study()",
                  names: Mapping[str, str] | None = None) -> None:
    """Refuse a horizon that is not a positive finite number, a worker count that is not a positive
    integer, and a worker count together with a cluster (whose workers run the study).

    Raises
    ------
    ArgumentError
        Naming the argument (or flag) and the value.
    """
    if t_max is not None:
        wanted = "the horizon must be a positive finite number of seconds"
        if isinstance(t_max, bool) or not isinstance(t_max, (int, float)):
            raise ArgumentError(source, _name(names, "t_max"), t_max, f"{wanted}; e.g. 20")
        if not (math.isfinite(t_max) and t_max > 0):
            got = " (got NaN)" if math.isnan(t_max) else (" (got an infinity)" if math.isinf(t_max) else "")
            raise ArgumentError(source, _name(names, "t_max"), t_max, f"{wanted}{got}; e.g. 20")
    if n_jobs is not None and (isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs < 1):
        raise ArgumentError(source, _name(names, "n_jobs"), n_jobs,
                            "the number of worker processes must be a positive integer (1 runs serially)")
    if n_jobs is not None and client is not None:
        raise ArgumentError(source, _name(names, "n_jobs"), n_jobs,
                            f"local worker processes, but {_name(names, 'client')} runs the study on a Dask "
                            "cluster (its workers); give one of the two")


def check_runs(scenarios: Sequence[tuple[str, Scenario]], methods: Sequence[str], params: str | Params,
               t_max: float | None, *, source: str = "sampling_study()",
               names: Mapping[str, str] | None = None) -> dict[str, Params]:
    """Check every run of a study in this process, before any starts (a worker's refusal would be
    an internal error after the work began).

    Each method's parameters on each robot model (the set with the method's values and the
    horizon ``t_max``) must be a valid :class:`~cbf_lab.params.Params` (at most
    :data:`~cbf_lab.config.MAX_STEPS` steps, at least one, ``M`` within its limit, ...), and
    every (scenario, method) run must pass :func:`cbf_lab.preflight.check_run` (rows per step,
    memory, obstacles within bounds, a goal free at the end of the horizon). A few milliseconds
    per scenario.

    Parameters
    ----------
    scenarios : sequence of (str, Scenario)
        Each scenario with its name in a refusal (e.g. ``"seed 3 (unicycle)"``).
    methods : sequence of str
        Method labels (:func:`check_methods`).
    params : str or Params
        Parameter set name or path (loaded for each robot model), or a set.
    t_max : float or None
        Horizon (checked by :func:`check_options`), None for the set's.
    source, names
        Named in a refusal: the caller, and the arguments' names (the CLI gives its flags).

    Returns
    -------
    dict
        The parameter set of each robot model in ``scenarios``.

    Raises
    ------
    ArgumentError
        For a horizon or a method the runs cannot take, naming the argument and the value.
    ScenarioError
        From the parameter set itself.
    """
    import warnings

    from cbf_lab.errors import ScenarioWarning
    from cbf_lab.preflight import check_run

    models = dict.fromkeys(s.dynamics for _, s in scenarios)
    sets = {dyn: params if isinstance(params, Params) else load_params(params, dyn) for dyn in models}
    per_method: dict[tuple[str, str], Params] = {}
    for dyn, base in sets.items():
        if t_max is not None:
            steps = float(t_max) / base.dt
            of = f"{steps:.3g} steps of dt = {base.dt:g} s (parameter set {base.name!r})"
            if round(steps) < 1:
                raise ArgumentError(source, _name(names, "t_max"), t_max,
                                    f"is {of}, less than one step; give at least {base.dt:g} s")
            if steps > MAX_STEPS:
                raise ArgumentError(source, _name(names, "t_max"), t_max,
                                    f"is {of}, over the limit of {MAX_STEPS} steps (MAX_STEPS in cbf_lab/config.py); "
                                    f"give at most {MAX_STEPS * base.dt:g} s")
            base = dataclasses.replace(base, t_max=float(t_max))
        for label in methods:
            try:
                per_method[dyn, label] = dataclasses.replace(base, **Method.parse(label).overrides())
            except ScenarioError as exc:
                raise ArgumentError(source, _name(names, "methods"), label,
                                    f"sets {exc.key} = {exc.value!r}, which {exc.problem}") from None
    for what, scenario in scenarios:
        for label in methods:
            p = per_method[scenario.dynamics, label]
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", ScenarioWarning)  # the run itself warns
                    check_run(scenario, p)
            except ScenarioError as exc:
                flag = _name(names, "methods") if exc.key in ("M", "spacing") else _name(names, "t_max")
                value = label if flag == _name(names, "methods") else t_max
                if value is None:  # the set's own horizon: the set is at fault, as the run would say
                    raise
                raise ArgumentError(source, flag, value, f"{what} under {label}: {exc}") from None
    return sets


def run_tasks(fn: Any, tasks: list[tuple], results: list, *, client: Any = None, n_jobs: int | None = None,
              make_bar: Any = None, count: Any = len) -> tuple[str, int]:
    """Run ``fn(task)`` for every task: serially, on a local process pool or on a Dask cluster.

    Parameters
    ----------
    fn : callable
        A module-level function (sent to the workers by reference).
    tasks : list of tuple
        Picklable arguments, one task each.
    results : list
        As long as ``tasks``; ``results[i]`` gets task i's result, whatever the completion order.
    client : distributed.Client or str, optional
        Run on this Dask cluster (:func:`run_on_dask`).
    n_jobs : int, optional
        Local worker processes when no client is given; default ``os.cpu_count()``, at most one
        per task; 1 runs serially in this process. Checked by :func:`check_options` beforehand.
    make_bar : callable or None
        Makes the progress bar (``update(n)``, ``close()``); None: none.
    count : callable
        The runs in one result, for the bar (default ``len``).

    Returns
    -------
    backend : str
        ``"serial"``, ``"process pool"`` or ``"dask"``.
    workers : int
        Processes used, or the cluster's threads.
    """
    make_bar = make_bar or _NoBar
    if client is not None:
        return run_on_dask(client, fn, tasks, results, make_bar, count)
    workers = max(1, min((os.cpu_count() or 1) if n_jobs is None else n_jobs, len(tasks)))
    if workers == 1:
        _run_serial(fn, tasks, results, make_bar, count)
        return "serial", 1
    _run_pool(fn, workers, tasks, results, make_bar, count)
    return "process pool", workers


def pool_start_method() -> str:
    """The start method a local pool would use now: "fork" or "spawn" (see :func:`_pool_context`)."""
    return _pool_context().get_start_method()


def _run_serial(fn: Any, tasks: list[tuple], results: list, make_bar: Any, count: Any) -> None:
    bar = make_bar()
    try:
        for i, task in enumerate(tasks):
            results[i] = fn(task)
            bar.update(count(results[i]))
    finally:
        bar.close()


def _pool_context():
    """The multiprocessing start method for the local pool.

    "fork" (fast, and needs no ``if __name__ == "__main__"`` guard in a calling script) when
    this process has a single thread; otherwise "spawn", since forking a process with threads
    (a Dask client, a progress-bar monitor) can deadlock and warns on Python >= 3.12.
    """
    import multiprocessing
    import threading

    if "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1:
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context("spawn")


def _run_pool(fn: Any, workers: int, tasks: list[tuple], results: list, make_bar: Any, count: Any) -> None:
    with ProcessPoolExecutor(max_workers=workers, mp_context=_pool_context()) as pool:
        futures = {pool.submit(fn, task): i for i, task in enumerate(tasks)}
        bar = make_bar()  # after the workers exist: the bar may start a monitor thread
        try:
            for fut in as_completed(futures):
                rows = results[futures[fut]] = fut.result()
                bar.update(count(rows))
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)  # do not run the rest after a failure
            raise
        finally:
            bar.close()


#: How long a Dask scheduler address may take to answer (connect and handshake), s.
SCHEDULER_TIMEOUT_S = 5.0


def _probe_scheduler(address: str, timeout: float = SCHEDULER_TIMEOUT_S) -> None:
    """Connect to a scheduler once, handshake included, within ``timeout`` s (distributed's own
    connect timeout does not bound the handshake: a silent server would hang forever)."""
    import asyncio
    from concurrent.futures import ThreadPoolExecutor

    from distributed.comm import connect

    async def probe() -> None:
        comm = await asyncio.wait_for(connect(address, timeout=timeout), timeout)
        await comm.close()

    with ThreadPoolExecutor(1) as pool:  # a fresh event loop, also when called from a notebook
        try:
            pool.submit(asyncio.run, probe()).result()
        except TimeoutError:
            raise OSError(f"{address}: the Dask scheduler did not answer within {timeout:g} s") from None
        except OSError as exc:  # refused, unreachable, or a name that does not resolve
            raise OSError(f"{address}: no Dask scheduler could be reached there ({exc}); start one, "
                          "or check the scheduler address") from None


class _NoBar:
    """A progress bar that shows nothing."""

    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def run_on_dask(client: Any, fn: Any, tasks: list[tuple], results: list, make_bar: Any = _NoBar,
                count: Any = len) -> tuple[str, int]:
    """Run ``fn(task)`` for every task on a Dask cluster; ``results[i]`` gets task i's result.

    Parameters
    ----------
    client : distributed.Client or str
        A Client, or a scheduler address (probed within :data:`SCHEDULER_TIMEOUT_S`, then a
        Client is opened and closed here).
    fn : callable
        A module-level function (sent to the workers by reference).
    tasks : list of tuple
    results : list
        As long as ``tasks``; filled in task order, whatever the completion order.
    make_bar : callable
        Makes the progress bar (``update(n)``, ``close()``); default none.
    count : callable
        The runs in one result, for the bar (default ``len``).

    Returns
    -------
    backend : str
        ``"dask"``.
    workers : int
        The cluster's threads.
    """
    try:
        from distributed import Client, as_completed as dask_completed
    except ImportError as exc:  # pragma: no cover - the dask extra is missing
        raise RuntimeError("running on a Dask cluster needs the dask extra: pip install 'cbf-lab[dask]'") from exc
    own = isinstance(client, str)
    if own:
        _probe_scheduler(client)
        client = Client(client, timeout=SCHEDULER_TIMEOUT_S)
    elif not isinstance(client, Client):
        raise TypeError(f"client must be a distributed.Client or a scheduler address, got {client!r}")
    try:
        futures = client.map(fn, tasks, pure=False)
        index = {fut.key: i for i, fut in enumerate(futures)}
        bar = make_bar()
        try:
            for fut in dask_completed(futures):
                rows = results[index[fut.key]] = fut.result()
                bar.update(count(rows))
        except BaseException:
            client.cancel(futures)
            raise
        finally:
            bar.close()
        workers = sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values())
    finally:
        if own:
            client.close()
    return "dask", workers
