"""The reproduction report: claims C1-C12 of the paper against what a run measured.

The paper's values come from ``data/reference/paper.toml`` (typed in from the paper, with
their sources); the measured values come only from the records of this run.

A verdict cannot claim more than the run shows: a record that holds a NaN or an infinity
makes every claim drawn from it "invalid run: NaN in h at step k", and the claims that the
robot reaches the goal while avoiding the obstacles (C1, C6) are "reproduced" only when the
run arrived without colliding: its outcome is the verdict of :func:`cbf_lab.verdict.collision`
(the exact clearance, not the sampled h, never below ``-COLLISION_TOL`` = 1e-6 m), which
takes precedence over the arrival.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from cbf_lab.files import atomic_write_text
from cbf_lab.params import DATA_DIR
from cbf_lab.record import Record

REFERENCE_FILE = DATA_DIR / "reference" / "paper.toml"


def paper_reference() -> dict[str, Any]:
    """The paper's numbers (``data/reference/paper.toml``)."""
    with REFERENCE_FILE.open("rb") as fh:
        return tomllib.load(fh)


def _fmt(v: float | None, unit: str = "", digits: int = 3) -> str:
    return "n/a" if v is None else f"{v:.{digits}g}{unit}"


def _md(text: str) -> str:
    """A table cell: pipes escaped so |v| does not split the column."""
    return str(text).replace("|", "\\|")


def _unless(invalid: str | None, verdict: str) -> str:
    """The verdict, or "invalid run: ..." when the record holds a NaN or an infinity."""
    return f"invalid run: {invalid}" if invalid else verdict


def _arrival_text(rec: Record, s: dict[str, Any]) -> str:
    """What the run did: arrival (or outcome) and the smallest exact clearance."""
    head = f"arrived at t = {s['arrival_time_s']:.1f} s" if s["arrived"] else f"{s['outcome']} (step {s['outcome_step']})"
    if s["collided"]:
        head += f", loop outcome {s['loop_outcome']} (step {s['loop_step']})"
    with np.errstate(invalid="ignore"):
        lowest = float(np.min(rec.clearance)) if rec.clearance.size else None
    return head + (f"; min exact clearance {lowest:.3f} m" if lowest is not None else "; no obstacles")


def _reach_verdict(rec: Record, s: dict[str, Any], invalid: str | None) -> str:
    """C1/C6: reached the goal *and* kept the whole body clear of every obstacle, with finite values.

    Parameters
    ----------
    rec : Record
    s : dict
        ``rec.summary()``.
    invalid : str or None
        ``rec.first_non_finite()``.

    Returns
    -------
    str
        "reproduced", "NOT reproduced: collided with ..." (the record's collision message),
        "NOT reproduced: <outcome> at step k" (not arrived), or "invalid run: ...".
    """
    if invalid:
        return f"invalid run: {invalid}"
    if s["collided"]:
        return f"NOT reproduced: {rec.message}"
    if not s["arrived"]:
        return f"NOT reproduced: {s['outcome'].replace('_', ' ')} at step {s['outcome_step']}"
    return "reproduced"


def _finite_json(value: Any) -> Any:
    """JSON-safe copy: NaN and infinities become None (the report states where they were)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_json(v) for v in value]
    return value


def claims(records: dict[str, Record], extra: dict[str, Any] | None = None) -> list[dict[str, str]]:
    """Rows (id, paper, measured, verdict) for the claims this run can check.

    Parameters
    ----------
    records : dict
        ``{"single_integrator": Record, "unicycle": Record}``.
    extra : dict or None
        Further measurements: ``"c11_points"`` (int), ``"c12"`` (dict with ``M``,
        ``min_clearance``, ``min_h``, ``outcome``; "collided" is the verdict that the body overlapped).

    Returns
    -------
    list of dict
    """
    ref = paper_reference()
    extra = extra or {}
    rows: list[dict[str, str]] = []
    for prefix, key in ((("C1", "C2", "C3", "C4", "C5"), "single_integrator"), (("C6", "C7", "C8", "C9", "C10"), "unicycle")):
        rec = records.get(key)
        if rec is not None:
            rows.extend(_scenario_claims(prefix, rec, ref[key]))
    if "c11_points" in extra:
        rows.append(_c11_claim(extra["c11_points"], ref["fig1"]["M"]))
    if "c12" in extra:
        rows.append(_c12_claim(extra["c12"]))
    return rows


def _scenario_claims(prefix: tuple[str, ...], rec: Record, r: dict[str, Any]) -> list[dict[str, str]]:
    """The five rows of one scenario's claims (arrival, h > 0, bounds, step time, snapshots).

    Parameters
    ----------
    prefix : tuple of str
        The five claim ids, e.g. ("C1", ..., "C5") for S1.
    rec : Record
        The scenario's run.
    r : dict
        The paper's numbers for this scenario (:func:`paper_reference`).

    Returns
    -------
    list of dict
    """
    rows: list[dict[str, str]] = []
    s = rec.summary()
    invalid = rec.first_non_finite()
    rows.append({"id": prefix[0], "paper": r["reaches_goal"], "measured": _arrival_text(rec, s),
                 "verdict": _reach_verdict(rec, s, invalid)})
    hs = ", ".join(f"{n} {v:.3f} m" for n, v in zip(rec.obstacle_names, s["min_h"]))
    cl = ", ".join(f"{v:.3f} m" for v in s["min_clearance"])
    positive = s["min_h_overall"] is not None and s["min_h_overall"] > 0
    rows.append({"id": prefix[1], "paper": "CBF value > 0 for every obstacle at all times",
                 "measured": f"min h: {hs}; exact clearance: {cl}",
                 "verdict": _unless(invalid, "reproduced" if positive else "NOT reproduced")})
    peaks = ", ".join(f"|{n}| <= {max(abs(lo), abs(hi)):.3f}" for n, lo, hi in zip(rec.control_names, s["u_min"], s["u_max"]))
    rows.append({"id": prefix[2], "paper": r["bounds"], "measured": peaks,
                 "verdict": _unless(invalid, "reproduced" if s["bounds_respected"] else "NOT reproduced")})
    st = s["step_time_ms"]
    rows.append({"id": prefix[3], "paper": f"mean {r['step_time_ms']} ms per step (qpOASES, i9-13900HX)",
                 "measured": f"mean {_fmt(st['mean'])} ms, median {_fmt(st['median'])} ms ({rec.solver}, this machine)",
                 "verdict": _unless(invalid, "faster here" if st["mean"] is not None and st["mean"] < r["step_time_ms"]
                                    else "slower here")})
    snaps = ", ".join(f"{t:.1f}" for t in rec.snapshot_times)
    last = r["snapshot_times"][-1]
    rows.append({"id": prefix[4], "paper": f"snapshots at t = {', '.join(str(t) for t in r['snapshot_times'])} s (last: at the goal)",
                 "measured": f"drawn at t = {snaps} s; arrival at {_fmt(s['arrival_time_s'], ' s')}",
                 "verdict": _unless(invalid, "drawn; arrival within 1 s of the last snapshot"
                                    if s["arrived"] and abs(s["arrival_time_s"] - last) <= 1.0
                                    else "drawn; arrival time differs from the last snapshot by more than 1 s")})
    return rows


def _c11_claim(points: int, M: int) -> dict[str, str]:
    """Claim C11: fig. 1 draws the obstacle as the paper's M collision points (``points`` drawn here)."""
    return {"id": "C11", "paper": f"obstacle as M = {M} collision points",
            "measured": f"fig1.png with {points} points on the boundary",
            "verdict": "reproduced" if points == M else "differs"}


def _c12_claim(runs: list[dict[str, Any]]) -> dict[str, str]:
    """Claim C12: sparse sampling lets the body pass through an obstacle (``extra["c12"]`` of :func:`claims`)."""
    broken = [f"{c.get('invalid') or 'NaN or inf in its minima'} at M = {c['M']}" for c in runs
              if c.get("invalid") or not (math.isfinite(c["min_h"]) and math.isfinite(c["min_clearance"]))]
    between = [c for c in runs if c["min_h"] >= 0 and c["outcome"] == "collided"]
    measured = "; ".join(f"M = {c['M']}: min h {c['min_h']:.3f} m, clearance {c['min_clearance']:.3f} m ({c['outcome']})"
                         for c in runs)
    return {"id": "C12", "paper": "sparse sampling can let the robot pass through a large obstacle",
            "measured": f"S1 rerun: {measured}",
            "verdict": (f"invalid run: {'; '.join(broken)}" if broken else
                        f"shown: at M = {', '.join(str(c['M']) for c in between)} every sampled h >= 0 "
                        "while the robot's body overlaps the obstacle" if between else
                        "not shown at these M")}


def write_report(out: Path, records: dict[str, Record], extra: dict[str, Any] | None = None) -> list[Path]:
    """Write ``report.md`` and ``report.json`` into ``out``, each atomically.

    ``report.json`` is strict JSON: a NaN or an infinity of a run is written as ``null``, and the
    run's ``non_finite`` entry and its claims' verdicts say where it was.

    Returns
    -------
    list of pathlib.Path
        The two paths written.
    """
    ref = paper_reference()
    rows = claims(records, extra)
    data = {
        "scenarios": {k: r.summary() for k, r in records.items()},
        "paper": {"step_time_ms": {k: ref[k]["step_time_ms"] for k in ("single_integrator", "unicycle")}},
        "claims": rows,
        "params": {k: r.params.to_dict() for k, r in records.items()},
    }
    if extra and "c12" in extra:
        data["c12"] = extra["c12"]
    lines = [
        "# Reproduction report",
        "",
        f"Parameter set: `{next(iter(records.values())).params.name}`. Measured values come from this run's records.",
        "",
        "| claim | paper | this run | verdict |",
        "|---|---|---|---|",
    ]
    lines += ["| " + " | ".join(_md(r[k]) for k in ("id", "paper", "measured", "verdict")) + " |" for r in rows]
    lines += ["", "Timing compares different hardware and solvers (the paper: qpOASES on an Intel i9-13900HX; "
              "here: the machine this ran on). Read it as an order of magnitude, not a benchmark.", ""]
    return [atomic_write_text(out / "report.json", json.dumps(_finite_json(data), indent=2, allow_nan=False) + "\n"),
            atomic_write_text(out / "report.md", "\n".join(lines))]
