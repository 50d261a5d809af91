"""A parameter sweep: every (scenario, parameter set) of a grid, one flat row per run.

::

    from dataclasses import replace
    from cbf_lab import load_params, load_scenario
    from cbf_lab.study.sweep import sweep

    s1 = load_scenario("single_integrator")
    p = load_params("paper", "single_integrator")
    rows = sweep(scenarios=[s1], params=[replace(p, M=m) for m in (4, 8, 24)], n_jobs=2)
    # pandas.DataFrame(rows): one row per run, columns "params" = "paper (M=4)", ..., "param_M" = 4, ...

Each row is :meth:`cbf_lab.record.Record.summary_row` (scalars only: the verdict, extremes,
timing, the parameter label) with three columns in front, ``run`` (its index in the sweep),
``scenario_index`` and ``params_index`` (its place in the grid; None for ``runs=`` pairs), and
one ``param_<field>`` column for every parameter that any run of the sweep changed from its named
set (:attr:`cbf_lab.params.Params.changed`), filled in every row with that run's own value, so
that the rows group and plot without gaps.

The runs go through the study's runner (:func:`cbf_lab.study.runner.run_tasks`): serially with
``n_jobs=1``, on a local process pool (default: one process per core, at most one per run), or
on a Dask cluster given as a :class:`distributed.Client` or a scheduler address. The simulation
is deterministic and the rows are put back in the order of the grid, never in completion order,
so a sweep gives the same rows (the wall-clock step times aside) whichever way it ran.

Everything is checked here before the first run starts: the arguments, and every run with
:func:`cbf_lab.simulation.check_simulation` (a parameter set for the other robot, too many
steps, rows or bytes, a bad model), so a mistake is an error of this process naming the run,
never a failure inside a worker after the work began.
"""

from __future__ import annotations

import dataclasses
import io
import os
import pickle
import types
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from cbf_lab.dynamics import RobotModel
from cbf_lab.errors import ArgumentError, ModelError, ScenarioError, ScenarioWarning
from cbf_lab.params import Params, load_params
from cbf_lab.scenario import Scenario, load_scenario
from cbf_lab.simulation import check_simulation, simulate
from cbf_lab.study.runner import check_options, pool_start_method, run_tasks
from cbf_lab.tables import param_columns

__all__ = ["sweep"]

_SOURCE = "sweep()"


def _run(task: tuple) -> dict[str, Any]:
    """Worker entry point: simulate one run of the sweep and return its flat row."""
    index, scenario, params, options = task
    try:
        return simulate(scenario, params, **options).summary_row()
    except Exception as exc:  # the worker's traceback is lost across processes: name the run
        raise RuntimeError(f"sweep run {index} (scenario {scenario.name!r}, params {params.label!r}) failed: "
                           f"{type(exc).__name__}: {exc}") from exc


def _items(value: Any, name: str) -> list[Any]:
    """One value or a sequence of them, as a non-empty list."""
    if isinstance(value, (str, Path, Scenario, Params)):
        return [value]
    if not isinstance(value, Iterable) or isinstance(value, (bytes, bytearray, Mapping)):
        raise ArgumentError(_SOURCE, name, type(value).__name__, "give one or a list of them")
    items = list(value)
    if not items:
        raise ArgumentError(_SOURCE, name, "[]", "empty: give at least one")
    return items


def _scenario(item: Any, where: str) -> Scenario:
    if isinstance(item, Scenario):
        return item
    if isinstance(item, (str, Path)):
        return load_scenario(item)
    raise ArgumentError(_SOURCE, where, type(item).__name__,
                        "not a Scenario, nor a scenario name or .toml path (cbf_lab.load_scenario)")


def _params(item: Any, scenario: Scenario, where: str) -> Params:
    if isinstance(item, Params):
        return item
    if isinstance(item, (str, Path)):
        return load_params(item, scenario.dynamics)  # a named set, for this scenario's robot
    raise ArgumentError(_SOURCE, where, type(item).__name__,
                        "not a Params, nor a parameter set name or .toml path (cbf_lab.load_params)")


class _Pickler(pickle.Pickler):
    """A pickler that notes every class and function it writes by reference to ``__main__``."""

    def __init__(self, file: io.BytesIO) -> None:
        super().__init__(file, protocol=pickle.HIGHEST_PROTOCOL)
        self.main: list[str] = []

    def reducer_override(self, obj: Any) -> Any:
        if isinstance(obj, (type, types.FunctionType)) and getattr(obj, "__module__", None) == "__main__":
            self.main.append(obj.__qualname__)
        return NotImplemented


def _check_sendable(what: str, obj: Any, dask: bool) -> None:
    """Refuse, before any run, an argument that the workers cannot receive (see :func:`sweep`)."""
    fix = ("define it at the top level of an importable .py module (not inside a function, not a lambda), "
           "or run with n_jobs=1")
    try:
        if dask:
            try:
                import cloudpickle  # what Dask sends tasks with: it also sends classes of a notebook by value
            except ImportError:  # pragma: no cover - no dask extra: run_on_dask says so
                return
            cloudpickle.dumps(obj)
            return
        pickler = _Pickler(io.BytesIO())
        pickler.dump(obj)
    except Exception as exc:
        raise ArgumentError(_SOURCE, what, type(obj).__name__,
                            f"cannot be sent to the worker processes ({type(exc).__name__}: {exc}); {fix}") from None
    if pickler.main and pool_start_method() == "spawn":
        raise ArgumentError(_SOURCE, what, type(obj).__name__,
                            f"uses {', '.join(sorted(set(pickler.main)))} of __main__ (a notebook or a script), which "
                            "the pool's fresh 'spawn' processes cannot import; " + fix + ", or on a Dask cluster")


def sweep(
    scenarios: Scenario | str | Path | Sequence[Scenario | str | Path] | None = None,
    params: Params | str | Path | Sequence[Params | str | Path] | None = None,
    *,
    runs: Sequence[tuple[Scenario | str | Path, Params | str | Path]] | None = None,
    dynamics: RobotModel | None = None,
    solver: str | None = None,
    feasibility_tol: float = 1e-6,
    client: Any = None,
    n_jobs: int | None = None,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Simulate every scenario under every parameter set and return one flat row per run.

    Parameters
    ----------
    scenarios : Scenario, str, pathlib.Path or a sequence of them
        The scenarios (a name or ``.toml`` path is read with :func:`cbf_lab.load_scenario`).
    params : Params, str, pathlib.Path or a sequence of them
        The parameter sets; a name (``"paper"``) or path is loaded for each scenario's robot.
        The grid is every scenario with every set, scenario by scenario, sets in the given order.
    runs : sequence of (scenario, params) pairs, optional
        Instead of a grid, exactly these runs, in this order (``scenarios`` and ``params`` not given).
    dynamics : RobotModel or None
        A robot model of your own for every run (``simulate(..., dynamics=model)``,
        ``docs/own_model.md``). It must be picklable to run in worker processes: a class at the
        top level of an importable module. A local pool started with "spawn" (from a process
        with threads, such as a Jupyter kernel) cannot import a class defined in the notebook
        itself; ``n_jobs=1`` runs in this process and needs nothing, and Dask sends such a
        class by value (cloudpickle). Checked before any run.
    solver : str or None
        qpsolvers backend for every run (None: each set's ``solver``).
    feasibility_tol : float
        Largest accepted QP constraint violation (see :func:`cbf_lab.simulate`).
    client : distributed.Client or str, optional
        Run on this Dask cluster (a Client, or a scheduler address such as ``"tcp://host:8786"``).
    n_jobs : int, optional
        Local worker processes when no client is given: default one per core (at most one per
        run); 1 runs serially in this process.
    progress : bool
        Show a tqdm progress bar (tqdm is in the ``study`` extra; default False).

    Returns
    -------
    list of dict
        One row per run, in grid order: ``run``, ``scenario_index``, ``params_index``, the
        columns of :meth:`~cbf_lab.record.Record.summary_row`, then the ``param_<field>`` columns
        of every parameter changed in any run (see the module docstring);
        ``pandas.DataFrame(rows)`` takes them as they are.

    Raises
    ------
    ArgumentError
        Before any run: a bad argument (an empty or mistyped grid, both a grid and ``runs``,
        a bad ``n_jobs``, ``n_jobs`` with ``client``, ``progress`` without tqdm), a model or
        scenario the workers cannot receive, or a run that :func:`~cbf_lab.simulate` would
        refuse (naming the run, its scenario and its parameter label, with the reason).
    ModelError
        Before any run: ``dynamics`` does not meet the dynamics protocol (naming the run).
    ScenarioError
        A scenario or parameter file given by name that cannot be read.
    RuntimeError
        If a run fails while running (a state that becomes NaN), naming it.
    """
    if not isinstance(progress, bool):
        raise ArgumentError(_SOURCE, "progress", progress, "must be True or False")
    check_options(None, n_jobs, client, source=_SOURCE)
    if runs is not None:
        if scenarios is not None or params is not None:
            raise ArgumentError(_SOURCE, "runs", f"<{type(runs).__name__}>",
                                "give either runs=[(scenario, params), ...] or scenarios= and params=, not both")
        pairs_in = _items(runs, "runs")
        grid = []
        for i, pair in enumerate(pairs_in):
            if not (isinstance(pair, (tuple, list)) and len(pair) == 2):
                raise ArgumentError(_SOURCE, f"runs[{i}]", type(pair).__name__, "not a (scenario, params) pair")
            s = _scenario(pair[0], f"runs[{i}][0]")
            grid.append((None, None, s, _params(pair[1], s, f"runs[{i}][1]")))
    else:
        if scenarios is None or params is None:
            raise ArgumentError(_SOURCE, "scenarios" if scenarios is None else "params", None,
                                "missing: give scenarios= and params= (a grid), or runs=[(scenario, params), ...]")
        loaded = [_scenario(s, f"scenarios[{i}]") for i, s in enumerate(_items(scenarios, "scenarios"))]
        sets = _items(params, "params")
        grid = [(i, j, s, _params(p, s, f"params[{j}]")) for i, s in enumerate(loaded) for j, p in enumerate(sets)]
    options = {"solver": solver, "feasibility_tol": feasibility_tol, "dynamics": dynamics}
    used = []  # the parameters each run will have (its Record.params)
    for k, (_, _, s, p) in enumerate(grid):
        name = f"run {k}"
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ScenarioWarning)  # the run itself warns
                used.append(check_simulation(s, p, **options))
        except ScenarioError as exc:
            raise ArgumentError(_SOURCE, name, f"scenario {s.name!r} under {p.label!r}", str(exc)) from None
        except ModelError as exc:
            raise type(exc)(f"{_SOURCE}: {name} (scenario {s.name!r} under {p.label!r}): {exc}") from None
    tasks = [(k, s, p, options) for k, (_, _, s, p) in enumerate(grid)]
    workers = min((os.cpu_count() or 1) if n_jobs is None else n_jobs, len(tasks))
    if client is not None or workers > 1:
        if dynamics is not None:
            _check_sendable("dynamics", dynamics, client is not None)
        first = {}  # each scenario object once, under the first run that uses it
        for k, (_, _, s, _p) in enumerate(grid):
            first.setdefault(id(s), (k, s))
        for k, s in first.values():
            _check_sendable(f"run {k} scenario {s.name!r}", s, client is not None)
    make_bar = None
    if progress:
        try:
            from tqdm.auto import tqdm
        except ImportError:
            raise ArgumentError(_SOURCE, "progress", True, "needs tqdm: pip install 'cbf-lab[study]'") from None

        def make_bar() -> Any:
            return tqdm(total=len(tasks), desc="sweep", unit="run", smoothing=0.1)

    results: list[dict[str, Any] | None] = [None] * len(tasks)
    run_tasks(_run, tasks, results, client=client, n_jobs=workers if client is None else None, make_bar=make_bar,
              count=lambda row: 1)
    changed = [p.changed for p in used]
    fields = [f.name for f in dataclasses.fields(Params) if any(f.name in c for c in changed)]
    rows = []
    for k, ((i, j, _, _), p, row) in enumerate(zip(grid, used, results)):
        assert row is not None
        own = {key: v for key, v in row.items() if not key.startswith("param_")}
        rows.append({"run": k, "scenario_index": i, "params_index": j, **own, **param_columns(p, fields)})
    return rows
