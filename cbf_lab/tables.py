"""Results as tables: a run as one flat row, or as one row per recorded state.

Both are plain Python and numpy, ready for a DataFrame without cbf_lab depending on pandas::

    import pandas as pd
    pd.DataFrame([rec.summary_row() for rec in records])    # one row per run
    pd.DataFrame(rec.steps_table())                          # one row per recorded state
    pd.DataFrame(sweep(scenarios=[s1], params=[...]))        # cbf_lab.study.sweep

:func:`summary_row` (``Record.summary_row()``) holds scalars only (str, int, float, bool or
None): the run's names, its verdict, its extremes and its timing, and the parameter values that
differ from the named set (:attr:`cbf_lab.params.Params.changed`) as ``param_<field>`` columns
(a pair such as ``u_max`` as ``param_u_max_0``, ``param_u_max_1``). A quantity a run does not
have is NaN when it is a float (no arrival time, no step taken) and None otherwise (no collision
step, no obstacle). :meth:`cbf_lab.record.Record.summary` (nested, what ``report.json`` holds)
is unchanged.

:func:`steps_table` (``Record.steps_table()``) is a dict of equal-length 1-D arrays, one entry
per column, K = ``len(record.t)`` rows: row k is recorded state k at t_k, with the step taken
from it (the control held over [t_k, t_k+1), its slacks, CLF values, CBF values, rows, time and
liveness). The last state starts no step, so its per-step columns are NaN ("" for liveness).

:func:`format_table` prints columns as aligned plain text with rounded floats (what the notebooks print).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from cbf_lab.errors import ArgumentError
from cbf_lab.params import Params

if TYPE_CHECKING:
    from cbf_lab.record import Record

__all__ = ["format_table", "param_columns", "steps_table", "summary_row"]

#: Columns of :func:`steps_table` before the named ones (controls, obstacles), which may not reuse them.
_FIXED = ("step", "t", "x", "y", "theta", "V_d", "V_theta", "n_rows", "max_violation", "step_ms", "liveness")
#: Names of the CLF slacks: delta_d, then delta_theta when the heading CLF is in the QP.
_SLACKS = ("delta_d", "delta_theta")


def param_columns(params: Params, fields: list[str] | None = None) -> dict[str, Any]:
    """Parameter values as flat ``param_<field>`` columns.

    Parameters
    ----------
    params : Params
    fields : list of str or None
        The fields to give; None: those that differ from the named set (:attr:`Params.changed`).

    Returns
    -------
    dict
        ``{"param_M": 4, ...}`` in the order of ``fields``; a tuple value (``u_max``, ``R``) gives
        one column per entry, ``param_u_max_0``, ``param_u_max_1``.
    """
    values = params.changed if fields is None else {k: getattr(params, k) for k in fields}
    out: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, tuple):
            out.update({f"param_{key}_{i}": v for i, v in enumerate(value)})
        else:
            out[f"param_{key}"] = value
    return out


def _unique(names: list[str]) -> list[str]:
    """Names made unique in order: a repeated name gets ``_<index>`` (its position in the list)."""
    return [n if names.count(n) == 1 else f"{n}_{i}" for i, n in enumerate(names)]


def _argmin(values: np.ndarray) -> tuple[int, ...] | None:
    """Index of the smallest value, NaN ignored; None when there is none (empty or all NaN)."""
    if values.size == 0 or np.all(np.isnan(values)):
        return None
    return tuple(int(v) for v in np.unravel_index(int(np.argmin(np.where(np.isnan(values), np.inf, values))),
                                                  values.shape))


def summary_row(record: Record) -> dict[str, Any]:
    """One flat row of scalars for a run (see the module docstring).

    Parameters
    ----------
    record : Record

    Returns
    -------
    dict
        Keys, in order: ``scenario``, ``title``, ``dynamics``, ``params`` (the label,
        :attr:`Params.label`), ``params_name``; the verdict ``outcome``, ``outcome_step``,
        ``collided``, ``arrived``, ``loop_outcome``, ``loop_step``, ``arrival_time_s``, ``steps``,
        ``t_end_s``; ``min_h`` (m, its ``min_h_step`` and ``min_h_obstacle``),
        ``min_clearance`` (m, ``min_clearance_step`` = recorded state, ``min_clearance_obstacle``);
        the first collision ``collision_step``, ``collision_t_s``, ``collision_obstacle``,
        ``collision_depth_m`` (deepest overlap, m, > 0), ``collision_deepest_step``,
        ``collision_deepest_obstacle``; ``u_min_<control>``, ``u_max_<control>`` for each
        control (its unit is ``record.control_units``), ``bounds_respected``,
        ``max_qp_violation``, ``n_rows_max``, ``deadlocked_steps``, ``backup_steps`` (steps whose
        QP was infeasible and whose input was a verified backup, :mod:`cbf_lab.backup`); the controller time per
        step ``step_ms_mean``, ``step_ms_median``, ``step_ms_p95``, ``step_ms_max`` (ms, wall
        clock); ``solver``, ``cbf``, ``escape``, ``n_obstacles``, ``message``, ``non_finite``;
        then ``param_<field>`` for each changed parameter (:func:`param_columns`).
    """
    p = record.params
    hit = record.collision
    n = record.steps
    names = list(record.obstacle_names)
    h = _argmin(np.asarray(record.min_h, dtype=float))
    c = _argmin(np.asarray(record.clearance, dtype=float))
    ms = np.asarray(record.step_time, dtype=float) * 1e3
    row: dict[str, Any] = {
        "scenario": record.scenario, "title": record.title, "dynamics": record.dynamics,
        "params": p.label, "params_name": p.name,
        "outcome": record.outcome, "outcome_step": int(record.outcome_step), "collided": record.collided,
        "arrived": record.arrived, "loop_outcome": record.loop_outcome, "loop_step": int(record.loop_step),
        "arrival_time_s": math.nan if record.arrival_time is None else record.arrival_time,
        "steps": n, "t_end_s": float(record.t[-1]),
        "min_h": math.nan if h is None else float(record.min_h[h]),
        "min_h_step": None if h is None else h[0],
        "min_h_obstacle": None if h is None else names[h[1]],
        "min_clearance": math.nan if c is None else float(record.clearance[c]),
        "min_clearance_step": None if c is None else c[0],
        "min_clearance_obstacle": None if c is None else names[c[1]],
        "collision_step": None if hit is None else hit.step,
        "collision_t_s": math.nan if hit is None else hit.time,
        "collision_obstacle": None if hit is None else hit.obstacle_name,
        "collision_depth_m": math.nan if hit is None else hit.depth,
        "collision_deepest_step": None if hit is None else hit.deepest_step,
        "collision_deepest_obstacle": None if hit is None else hit.deepest_name,
    }
    u = np.asarray(record.control, dtype=float)
    lo = np.min(u, axis=0) if n else np.full(u.shape[1], math.nan)
    hi = np.max(u, axis=0) if n else np.full(u.shape[1], math.nan)
    for j, name in enumerate(_unique(list(record.control_names))):
        row[f"u_min_{name}"] = float(lo[j])
        row[f"u_max_{name}"] = float(hi[j])
    row.update({
        "bounds_respected": bool(np.all(np.abs(u) <= record.u_max + 1e-9)),
        "max_qp_violation": float(np.max(record.max_violation, initial=0.0)),
        "n_rows_max": int(np.max(record.n_rows, initial=0)),
        "deadlocked_steps": int(np.count_nonzero(record.liveness == 1)),
        "backup_steps": record.backup_steps,
        "step_ms_mean": float(np.mean(ms)) if ms.size else math.nan,
        "step_ms_median": float(np.median(ms)) if ms.size else math.nan,
        "step_ms_p95": float(np.percentile(ms, 95)) if ms.size else math.nan,
        "step_ms_max": float(np.max(ms)) if ms.size else math.nan,
        "solver": record.solver, "cbf": p.cbf, "escape": p.escape, "n_obstacles": len(names),
        "message": record.message, "non_finite": record.first_non_finite(),
    })
    row.update(param_columns(p))
    return row


def _per_step(values: np.ndarray, K: int) -> np.ndarray:
    """A per-step array (K-1,) as a float column of K rows, NaN at the last state."""
    out = np.full(K, np.nan)
    out[: values.shape[0]] = values
    return out


def steps_table(record: Record) -> dict[str, np.ndarray]:
    """One row per recorded state: a dict of equal-length 1-D arrays, column name -> (K,) array.

    Parameters
    ----------
    record : Record

    Returns
    -------
    dict of str to numpy.ndarray
        In order: ``step`` (int, k), ``t`` (s), the pose ``x``, ``y`` (m), ``theta`` (rad);
        ``state_0`` ... ``state_<n-1>`` for a user's model (its state is not the pose); one
        column per control, named by ``record.control_names`` (in ``record.control_units``);
        the slacks ``delta_d`` (and ``delta_theta``); ``V_d``, ``V_theta``;
        ``min_h_<obstacle>`` (smallest CBF value of the step, m) and ``clearance_<obstacle>``
        (exact clearance of the state, m) for each obstacle, and its reference point
        ``obs_<obstacle>_x``, ``obs_<obstacle>_y`` (m); ``n_rows``, ``max_violation``,
        ``step_ms`` (controller time, ms) and ``liveness`` ("moving", "deadlocked", ...).
        Per-step columns are floats, NaN in the last row ("" for ``liveness``, and for every
        row of a record saved without liveness). A control or obstacle name that would repeat
        a column gets a ``u_`` or ``obs_`` prefix; a repeated obstacle name gets ``_<index>``.
    """
    from cbf_lab.liveness.detector import STATUSES

    K = int(record.t.shape[0])
    table: dict[str, np.ndarray] = {
        "step": np.arange(K), "t": record.t.astype(float),
        "x": record.pose[:, 0].astype(float), "y": record.pose[:, 1].astype(float),
        "theta": record.pose[:, 2].astype(float),
    }
    if record.model:  # a user's model: its state is not (a part of) the pose
        table.update({f"state_{i}": record.state[:, i].astype(float) for i in range(record.state.shape[1])})
    taken = set(_FIXED) | set(table)
    for j, name in enumerate(_unique(list(record.control_names))):
        key = f"u_{name}" if name in taken or name.startswith(("min_h_", "clearance_", "obs_", "delta_")) else name
        table[key] = _per_step(record.control[:, j], K)
        taken.add(key)
    for i in range(record.slack.shape[1]):
        table[_SLACKS[i] if i < len(_SLACKS) else f"delta_{i}"] = _per_step(record.slack[:, i], K)
    table["V_d"] = _per_step(record.V_d, K)
    table["V_theta"] = _per_step(record.V_theta, K)
    names = _unique(list(record.obstacle_names))
    for i, name in enumerate(names):
        table[f"min_h_{name}"] = _per_step(record.min_h[:, i], K)
    for i, name in enumerate(names):
        table[f"clearance_{name}"] = record.clearance[:, i].astype(float)
    for i, name in enumerate(names):
        table[f"obs_{name}_x"] = record.obstacle_position[:, i, 0].astype(float)
        table[f"obs_{name}_y"] = record.obstacle_position[:, i, 1].astype(float)
    table["n_rows"] = _per_step(record.n_rows, K)
    table["max_violation"] = _per_step(record.max_violation, K)
    table["step_ms"] = _per_step(record.step_time * 1e3, K)
    live = np.full(K, "", dtype=f"<U{max(map(len, STATUSES))}")
    if record.liveness.size:
        codes = record.liveness.astype(int)
        known = (codes >= 0) & (codes < len(STATUSES))
        live[: codes.shape[0]] = np.where(known, np.asarray(STATUSES)[np.where(known, codes, 0)], "?")
    table["liveness"] = live
    return table


def format_table(columns: Mapping[str, Sequence[Any]], decimals: int = 3) -> str:
    """A plain-text table with every float rounded: the same text on every machine (for notebooks, logs).

    Parameters
    ----------
    columns : mapping of str to sequence
        Column name -> values, all of the same length K. Floats (and numpy floats) are
        printed with ``decimals`` decimals (negative zero printed as 0); anything else
        with ``str``.
    decimals : int
        Decimals of the floats.

    Returns
    -------
    str
        K + 2 lines: header, rule, rows; columns right-aligned.

    Raises
    ------
    ArgumentError
        If the columns do not all have the same length.
    """

    def cell(v: Any) -> str:
        if isinstance(v, (float, np.floating)):
            r = round(float(v), decimals)
            return f"{0.0 if r == 0 else r:.{decimals}f}"
        return str(v)

    names = list(columns)
    rows = [[cell(v) for v in columns[n]] for n in names]
    lengths = {len(r) for r in rows}
    if len(lengths) > 1:
        raise ArgumentError("format_table()", "columns", {n: len(r) for n, r in zip(names, rows)},
                            "must all have the same length")
    widths = [max(len(n), *(len(c) for c in r)) if r else len(n) for n, r in zip(names, rows)]
    lines = ["  ".join(n.rjust(w) for n, w in zip(names, widths))]
    lines.append("  ".join("-" * w for w in widths))
    for i in range(len(rows[0]) if rows else 0):
        lines.append("  ".join(r[i].rjust(w) for r, w in zip(rows, widths)))
    return "\n".join(lines)
