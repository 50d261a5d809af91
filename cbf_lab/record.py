"""The trajectory record: everything a run produced, and everything a figure needs.

A :class:`Record` is what :func:`cbf_lab.simulation.simulate` returns. Figures and reports
read only the record, so they can be redrawn from a saved ``.npz`` without simulating
again. Arrays over time use K = number of recorded states (steps + 1):

====================  ===========================  =====================================
key                   shape                        meaning
====================  ===========================  =====================================
t                     (K,)                         time, s
state                 (K, n)                       robot state (x, y[, theta])
pose                  (K, 3)                       (x, y, theta) for either robot
control               (K-1, m)                     u applied over [t_k, t_k+1)
slack                 (K-1, k)                     CLF slacks delta
V_d, V_theta          (K-1,)                       CLF values (V_theta NaN if not used)
min_h                 (K-1, n_obs)                 smallest CBF value of each obstacle, m
clearance             (K, n_obs)                   exact robot-obstacle distance, m (< 0: overlap)
obstacle_position     (K, n_obs, 2)                obstacles' reference points, m
obstacle_velocity     (K, n_obs, 2)                their velocities, m/s
step_time             (K-1,)                       controller time per step (rows + QP), s
n_rows                (K-1,)                       CBF rows in the QP
max_violation         (K-1,)                       largest constraint violation of the QP solution
liveness              (K-1,)                       detector class per step: 0 moving, 1 deadlocked
backup                (K-1,)                       input per step: 0 the QP's, 1 a verified backup,
                                                   2 the committed backup (:mod:`cbf_lab.backup`)
====================  ===========================  =====================================

plus the geometry (robot polygon, obstacle outlines and collision points, in their own
frames), the goal, the parameters and the outcome.

As tables (:mod:`cbf_lab.tables`): :meth:`Record.summary_row` gives the run as one flat row of
scalars, :meth:`Record.steps_table` as one row per recorded state (column -> (K,) array), both
ready for ``pandas.DataFrame``; ``repr(record)`` is one line (scenario, dynamics, parameter
label, verdict, steps, smallest clearance).

Outcomes
--------
``outcome`` is the run's verdict, one of :data:`OUTCOMES`:

- ``"collided"``: the exact clearance went below ``-COLLISION_TOL`` (1e-6 m,
  :data:`cbf_lab.verdict.COLLISION_TOL`) at some recorded state, whatever the control loop did.
  It takes precedence over every other outcome: a collided run is never ``arrived``.
  ``outcome_step`` is the first recorded state in collision, and ``message`` names it, the
  obstacle, the deepest overlap and how the loop ended (e.g. "...; the loop then arrived at
  step 80 (t = 8.0 s)"). The loop's own ending is kept in ``loop_outcome`` / ``loop_step``.
- otherwise the loop's ending: ``"arrived"`` (the reference point reached the goal at
  ``outcome_step``), ``"timed_out"`` (at t_max while moving), ``"deadlocked"`` (timed out in a
  deadlock that began at ``outcome_step``, :class:`cbf_lab.liveness.detector.DeadlockDetector`),
  ``"infeasible"`` or ``"solver_failure"`` (the QP of that step; ``message`` is the solver's).
  Then ``loop_outcome == outcome`` and ``loop_step == outcome_step``.

The verdict is decided in one place, :func:`cbf_lab.verdict.collision`, from the clearance
array: a :class:`Record` is judged when it is built (``__post_init__``), so ``simulate()``,
``Record.load`` and ``dataclasses.replace`` all give records whose outcome agrees with their
clearance. A touch within the tolerance (clearance between -1e-6 m and 0) is not a collision.

A saved record stores the tolerance it was judged with (meta ``collision_tolerance``);
:meth:`Record.load` judges the arrays again and refuses a file holding that key whose stored
outcome disagrees with the verdict (a file changed after it was written). A file without the key
(written before the verdict existed) gets the recomputed verdict.

Reading a saved record
    :meth:`Record.load` checks the file before it allocates any array: the archive may hold
    each member once (a duplicated name is refused, not resolved in favour of one copy), only
    stored or deflated members (what :func:`numpy.savez` and :func:`numpy.savez_compressed`
    write), at most :data:`MAX_COMPRESSION_RATIO` uncompressed bytes per compressed byte, and
    at most :data:`MAX_RECORD_BYTES` uncompressed bytes in all. Each member's ``.npy`` header
    is read from the archive (a few hundred bytes) and the shape and dtype it declares must
    take exactly the member's uncompressed size; the declared shapes must then agree with one
    another and with the metadata (:meth:`Record.validate` on zero-memory stand-ins), and the
    run may not have more steps than its horizon. Only then are the arrays read. So a header
    declaring 1e9 rows, a zip bomb or a record whose arrays disagree is refused with a
    :class:`~cbf_lab.errors.RecordError` naming the file and the member, in milliseconds.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from cbf_lab.config import MAX_MEMORY_BYTES, MAX_SNAPSHOT_TIMES, MAX_STRING_CHARS, irregular_kind
from cbf_lab.errors import RecordError, ScenarioError, shown
from cbf_lab.files import atomic_write_npz
from cbf_lab.geometry.frames import body_to_world
from cbf_lab.params import Params
from cbf_lab.verdict import COLLISION_TOL, VERDICT_VERSION, Collision, collision, depth_text

#: At most this many bytes, uncompressed, in all the arrays of a record file together. A run
#: that passes :func:`cbf_lab.preflight.check_run` records less than a third of
#: :data:`~cbf_lab.config.MAX_MEMORY_BYTES` (its obstacle tracks take twice the record's
#: obstacle arrays), so this is about 1.3 GiB.
MAX_RECORD_BYTES = MAX_MEMORY_BYTES // 3
#: At most this many bytes of a member's content per byte stored in the archive. Deflate
#: itself reaches about 1032:1 at best, so a larger ratio is a forged size; what stops a
#: deflate bomb is that every member's declared size must agree with its array's declared
#: shape, the shapes with each other, and the total with :data:`MAX_RECORD_BYTES`.
MAX_COMPRESSION_RATIO = 1100
#: At most this many bytes in the record's ``meta`` member (JSON of a few kilobytes when saved).
MAX_META_BYTES = 16 * 2**20

#: Every outcome (see "Outcomes" in the module docstring): "collided" (exact clearance below
#: ``-COLLISION_TOL`` at some state; takes precedence), else how the loop ended: "arrived",
#: "timed_out" (while moving), "deadlocked" (timed out in a deadlock that began at
#: ``outcome_step``), "infeasible", "solver_failure".
OUTCOMES = ("arrived", "collided", "timed_out", "deadlocked", "infeasible", "solver_failure")
#: How a control loop can end (``loop_outcome``): every outcome but "collided".
LOOP_OUTCOMES = tuple(o for o in OUTCOMES if o != "collided")

_ARRAYS = (
    "t", "state", "pose", "control", "slack", "V_d", "V_theta", "min_h", "clearance",
    "obstacle_position", "obstacle_velocity", "step_time", "n_rows", "max_violation",
    "goal", "robot_vertices", "u_max", "collision_points", "collision_owner", "liveness", "backup",
)
#: Arrays a record saved before they existed may lack (liveness: loaded as empty; backup: as all
#: zeros, every step the QP's input, which is what every run before the backup existed did).
_OPTIONAL = ("liveness", "backup")
_META = {
    "scenario": str, "title": str, "dynamics": str, "params": dict, "solver": str, "obstacle_names": list,
    "control_names": list, "control_units": list, "outcome": str, "outcome_step": int, "message": str,
    "snapshot_times": list, "n_obstacles": int,
}
#: Meta keys of the verdict (written since VERDICT_VERSION 1; a file without them is older).
_META_VERDICT = {"loop_outcome": str, "loop_step": int, "collision_tolerance": float, "verdict_version": int}
#: Meta key of a run of a user's model (``simulate(..., dynamics=model)``): its description,
#: :func:`cbf_lab.dynamics.model_info`. Written only for such a run; the paper's robots' files lack it.
_META_MODEL = {"model": dict}
#: State sizes of the paper's robots, by their ``dynamics`` name.
PAPER_STATE_SIZES = {"single_integrator": 2, "unicycle": 3}
#: Arrays that must stay finite in a valid run, with the name a report uses for them
#: (V_theta is NaN by design when there is no heading CLF; step times are wall clock).
_FINITE = (("min_h", "h"), ("clearance", "exact clearance"), ("state", "state"), ("pose", "pose"),
           ("control", "control"), ("slack", "slack"), ("V_d", "V_d"), ("obstacle_position", "obstacle position"),
           ("obstacle_velocity", "obstacle velocity"), ("max_violation", "QP constraint violation"))


def _check_outcomes(outcome: object, loop_outcome: object, source: str) -> None:
    """Refuse an unknown outcome, or "collided" without a known loop outcome (RecordError naming ``source``)."""
    if outcome != "collided" and outcome not in LOOP_OUTCOMES:
        raise RecordError(source, f"outcome {outcome!r} is not one of {', '.join(OUTCOMES)}")
    if outcome == "collided" and loop_outcome not in LOOP_OUTCOMES:
        raise RecordError(source, f"outcome 'collided' with loop_outcome {loop_outcome!r}; "
                                  f"expected how the loop ended, one of {', '.join(LOOP_OUTCOMES)}")


def _params_from_dict(data: dict[str, Any], file: str) -> Params:
    """The :class:`Params` of a saved record (tuples come back from JSON as lists)."""
    known = {f.name: f for f in fields(Params)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise RecordError(file, f"meta.params has unknown key {unknown[0]!r}; not a record of this cbf_lab version")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    try:
        return Params(**values)
    except ScenarioError as exc:
        raise RecordError(file, f"meta.params.{exc.key} = {exc.value!r}: {exc.problem}") from None
    except TypeError as exc:  # a required field is missing
        raise RecordError(file, f"meta.params is incomplete ({exc})") from None


@dataclass(repr=False)
class Record:
    """One closed-loop run (see the module docstring for the arrays and the outcomes).

    ``params`` is the :class:`~cbf_lab.params.Params` the run used (a plain dict only on disk).

    The outcome is judged when the record is built (:func:`cbf_lab.verdict.collision` on
    ``clearance``): given a loop outcome ("arrived", ..., "solver_failure") and a clearance that
    goes below ``-COLLISION_TOL``, the record becomes ``outcome = "collided"`` with
    ``outcome_step`` the first recorded state in collision and the collision (and the given
    message, if any) in ``message``; the given ending is kept in ``loop_outcome`` /
    ``loop_step``. Built with ``outcome = "collided"``, it must name ``loop_outcome`` and agree
    with the clearance (else :class:`~cbf_lab.errors.RecordError`).

    Attributes
    ----------
    outcome : str
        The verdict, one of :data:`OUTCOMES`.
    outcome_step : int
        Its recorded state: the first in collision, the arrival, the start of the deadlock, the
        failing step, or the last step (timed out).
    message : str
        The collision in words (for "collided"), the solver's error message (infeasible, solver
        failure), or "".
    loop_outcome : str
        How the control loop ended, one of :data:`LOOP_OUTCOMES` (equal to ``outcome`` unless
        the run collided; "" when building a record: filled from ``outcome``).
    loop_step : int
        The step of ``loop_outcome`` (-1 when building a record: filled from ``outcome_step``).
    model : dict
        A run of a user's model (``simulate(..., dynamics=model)``): its name (= ``dynamics``),
        ``n``, ``m``, ``control_names``, ``control_units``, ``R`` and ``class``
        (:func:`cbf_lab.dynamics.model_info`); empty for the paper's two robots.
    """

    scenario: str
    title: str
    dynamics: str
    params: Params
    solver: str
    t: np.ndarray
    state: np.ndarray
    pose: np.ndarray
    control: np.ndarray
    slack: np.ndarray
    V_d: np.ndarray
    V_theta: np.ndarray
    min_h: np.ndarray
    clearance: np.ndarray
    obstacle_position: np.ndarray
    obstacle_velocity: np.ndarray
    step_time: np.ndarray
    n_rows: np.ndarray
    max_violation: np.ndarray
    goal: np.ndarray
    robot_vertices: np.ndarray
    u_max: np.ndarray
    collision_points: np.ndarray
    collision_owner: np.ndarray
    obstacle_names: list[str]
    obstacle_outlines: list[np.ndarray]
    control_names: list[str]
    control_units: list[str]
    outcome: str
    outcome_step: int
    message: str = ""
    snapshot_times: list[float] = field(default_factory=list)
    liveness: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int8))
    backup: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int8))
    loop_outcome: str = ""
    loop_step: int = -1
    model: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._judge("<Record>")

    def _judge(self, source: str) -> None:
        """Set the verdict from the clearance (:func:`cbf_lab.verdict.collision`); see the class docstring.

        Raises
        ------
        RecordError
            An unknown outcome, "collided" without a loop outcome, at another step than the
            first in collision, or with a clearance that never goes below ``-COLLISION_TOL``.
        """
        _check_outcomes(self.outcome, self.loop_outcome, source)
        if self.outcome != "collided":
            self.loop_outcome, self.loop_step = self.outcome, self.outcome_step
        c = self.clearance
        if not (isinstance(c, np.ndarray) and c.ndim == 2 and np.issubdtype(c.dtype, np.number)):
            return  # a malformed array: validate() names it
        hit = collision(self)
        if hit is None:
            if self.outcome == "collided":
                raise RecordError(source, f"outcome 'collided', but the exact clearance never goes below "
                                          f"-{COLLISION_TOL:g} m (smallest {float(np.min(c)) if c.size else math.inf:.3g} m)")
        elif self.outcome != "collided":
            t = self.t[self.loop_step] if isinstance(self.t, np.ndarray) and 0 <= self.loop_step < self.t.size else None
            when = f" (t = {float(t):.1f} s)" if t is not None else ""
            loop = f"loop outcome: {self.loop_outcome} at step {self.loop_step}{when}"
            self.message = f"{hit.message}; {loop}" + (f" ({self.message})" if self.message else "")
            self.outcome, self.outcome_step = "collided", hit.step
        elif self.outcome_step != hit.step:
            raise RecordError(source, f"outcome 'collided' at step {self.outcome_step}, but the first step in "
                                      f"collision is {hit.step} ({hit.message})")

    # ------------------------------------------------------------------ queries
    @property
    def arrived(self) -> bool:
        """True when the robot reached the goal within the arrival tolerance and never collided."""
        return self.outcome == "arrived"

    @property
    def collided(self) -> bool:
        """True when the exact clearance went below ``-COLLISION_TOL`` (``outcome == "collided"``)."""
        return self.outcome == "collided"

    @property
    def collision(self) -> Collision | None:
        """Where the run first collided and how deep (:func:`cbf_lab.verdict.collision`), or None."""
        return collision(self)

    @property
    def deadlocked(self) -> bool:
        """True when the run timed out in a deadlock (which began at ``outcome_step``)."""
        return self.outcome == "deadlocked"

    @property
    def arrival_time(self) -> float | None:
        """Time of arrival in s, or None."""
        return float(self.t[self.outcome_step]) if self.arrived else None

    @property
    def backup_steps(self) -> int:
        """Steps whose QP was infeasible and whose input came from a verified backup (:mod:`cbf_lab.backup`)."""
        return int(np.count_nonzero(self.backup))

    @property
    def steps(self) -> int:
        """Number of control steps taken."""
        return int(self.control.shape[0])

    def robot_outline(self, k: int) -> np.ndarray:
        """(V, 2) world-frame robot polygon at recorded state k."""
        return body_to_world(self.robot_vertices, self.pose[k, :2], self.pose[k, 2])

    def obstacle_outline(self, i: int, k: int) -> np.ndarray:
        """(K_i, 2) world-frame outline of obstacle i at recorded state k."""
        return self.obstacle_outlines[i] + self.obstacle_position[k, i]

    def index_at(self, time: float) -> int:
        """Index of the recorded state closest to ``time`` (s), clamped to the run."""
        return int(np.clip(np.argmin(np.abs(self.t - time)), 0, self.t.size - 1))

    def first_non_finite(self) -> str | None:
        """Where the run first holds a NaN or an infinity, in words; None for a valid run.

        Returns
        -------
        str or None
            E.g. ``"NaN in h at step 12 (obstacle B)"``, ``"inf in exact clearance at step 3"``.
            Rows are steps (for per-step arrays) or recorded states (for per-state arrays).
        """
        found: list[tuple[int, int, str]] = []
        for order, (key, label) in enumerate(_FINITE):
            arr = np.asarray(getattr(self, key), dtype=float)
            if arr.size == 0 or np.all(np.isfinite(arr)):
                continue
            flat = arr.reshape(arr.shape[0], -1)
            bad = ~np.isfinite(flat)
            k = int(np.argmax(bad.any(axis=1)))
            j = int(np.argmax(bad[k]))
            value = flat[k, j]
            what = "NaN" if np.isnan(value) else ("inf" if value > 0 else "-inf")
            where = f" (obstacle {self.obstacle_names[j]})" if key in ("min_h", "clearance") else ""
            found.append((k, order, f"{what} in {label} at step {k}{where}"))
        return min(found)[2] if found else None

    def summary(self) -> dict[str, Any]:
        """The numbers of report.json for this run (plain Python types; NaN stays NaN here)."""
        ms = self.step_time * 1e3
        bounds_ok = bool(np.all(np.abs(self.control) <= self.u_max + 1e-9)) if self.control.size else True
        hit = self.collision
        return {
            "arrived": self.arrived,
            "outcome": self.outcome,
            "outcome_step": self.outcome_step,
            "collided": self.collided,
            "collision": None if hit is None else {
                "step": hit.step, "t_s": hit.time, "obstacle": hit.obstacle_name, "depth_m": hit.depth,
                "deepest_step": hit.deepest_step, "deepest_obstacle": hit.deepest_name},
            "collision_tolerance_m": COLLISION_TOL,
            "loop_outcome": self.loop_outcome,
            "loop_step": self.loop_step,
            "arrival_time_s": self.arrival_time,
            "steps": self.steps,
            "min_h": [float(v) for v in np.min(self.min_h, axis=0)] if self.steps else [],
            "min_h_overall": float(np.min(self.min_h)) if self.min_h.size else None,
            "min_h_step": [int(v) for v in np.argmin(self.min_h, axis=0)] if self.steps else [],
            "min_clearance": [float(v) for v in np.min(self.clearance, axis=0)],
            "u_min": [float(v) for v in np.min(self.control, axis=0)] if self.steps else [],
            "u_max": [float(v) for v in np.max(self.control, axis=0)] if self.steps else [],
            "u_bound": [float(v) for v in self.u_max],
            "bounds_respected": bounds_ok,
            "max_qp_violation": float(np.max(self.max_violation, initial=0.0)),
            "backup_steps": self.backup_steps,
            "step_time_ms": {
                "mean": float(np.mean(ms)) if ms.size else None,
                "median": float(np.median(ms)) if ms.size else None,
                "p95": float(np.percentile(ms, 95)) if ms.size else None,
                "max": float(np.max(ms)) if ms.size else None,
            },
            "solver": self.solver,
            "params": self.params.name,
            "message": self.message,
            "non_finite": self.first_non_finite(),
        }

    def summary_row(self) -> dict[str, Any]:
        """The run as one flat row of scalars, for a DataFrame (:func:`cbf_lab.tables.summary_row`).

        Names, verdict, extremes, timing and the parameters changed from the named set
        (``param_M``, ...); ``pandas.DataFrame([r.summary_row() for r in records])``.
        """
        from cbf_lab.tables import summary_row

        return summary_row(self)

    def steps_table(self) -> dict[str, np.ndarray]:
        """The run as one row per recorded state: column name -> (K,) array (:func:`cbf_lab.tables.steps_table`).

        ``pandas.DataFrame(rec.steps_table())`` takes it as it is.
        """
        from cbf_lab.tables import steps_table

        return steps_table(self)

    def outcome_text(self) -> str:
        """One sentence on how the run ended, with its smallest exact clearance (what the notebooks print).

        A collided run says so first (the verdict, :attr:`collision`), then how its control loop ended.

        Returns
        -------
        str
            Seconds and metres, e.g. ``"arrived at t = 13.5 s; min clearance 0.470 m"`` or ``"COLLISION with
            rectangle at t = 5.1 s (step 51), loop outcome: QP infeasible at t = 5.8 s (step 58); min clearance
            -0.133 m"``. One ``"; "`` only, before the clearance (``inf`` without obstacles).
        """
        def loop(outcome: str, step: int) -> str:
            t_end = step * self.params.dt
            return {"arrived": f"arrived at t = {t_end:.1f} s",
                    "timed_out": f"timed out at t = {t_end:.1f} s, goal not reached",
                    "deadlocked": f"deadlocked from t = {t_end:.1f} s (step {step}), goal not reached",
                    "infeasible": f"QP infeasible at t = {t_end:.1f} s (step {step})",
                    }.get(outcome, f"QP solver failed at t = {t_end:.1f} s (step {step})")

        hit = self.collision
        head = (f"COLLISION with {hit.obstacle_name} at t = {hit.time:.1f} s (step {hit.step}), loop outcome: "
                f"{loop(self.loop_outcome, self.loop_step)}" if hit is not None
                else loop(self.outcome, self.outcome_step))
        gap = float(np.min(self.clearance)) if self.clearance.size else math.inf
        return f"{head}; min clearance {round(gap, 3) + 0.0:.3f} m"  # rounded, then + 0.0: a -1e-12 m touch prints 0.000

    def __repr__(self) -> str:
        """One line: scenario, dynamics, parameters, the verdict, steps and the smallest clearance.

        E.g. ``Record(scenario='unicycle', dynamics='unicycle', params='paper (M=4)',
        outcome='collided' (with rectangle at step 23, t = 2.3 s; loop: arrived at step 80),
        steps=80, min_clearance=-1.104 m)``. The arrays are left out (``steps_table()`` has them).
        """
        try:
            return f"Record({self._repr_fields()})"
        except Exception as exc:  # a malformed record (before validate) still has a repr
            return f"Record(scenario={self.scenario!r}, outcome={self.outcome!r}, <{type(exc).__name__} in repr>)"

    def _repr_fields(self) -> str:
        def at(k: int) -> str:
            return f"t = {float(self.t[k]):.1f} s" if 0 <= k < self.t.size else f"state {k}"

        hit = self.collision if self.collided else None
        if hit is not None:
            verdict = (f"with {hit.obstacle_name} at step {hit.step}, {at(hit.step)}; "
                       f"loop: {self.loop_outcome} at step {self.loop_step}")
        elif self.outcome == "deadlocked":
            verdict = f"from step {self.outcome_step}, {at(self.outcome_step)}"
        else:
            verdict = f"at step {self.outcome_step}, {at(self.outcome_step)}"
        c = np.asarray(self.clearance, dtype=float)
        smallest = "none (no obstacles)" if c.size == 0 else depth_text(float(np.min(c)) + 0.0)
        return (f"scenario={self.scenario!r}, dynamics={self.dynamics!r}, params={self.params.label!r}, "
                f"outcome={self.outcome!r} ({verdict}), steps={self.steps}, min_clearance={smallest}")

    # ------------------------------------------------------------------ checks
    def validate(self, source: str = "<Record>") -> None:
        """Check that the arrays agree with each other (lengths, widths, obstacle count).

        Parameters
        ----------
        source : str
            Named in the message (the file a record was loaded from).

        Raises
        ------
        RecordError
            Naming the array, its shape and the shape expected.
        """
        K, n_obs, m, N = self._check_shapes(source)
        self._check_geometry(source, n_obs, m, N)
        self._check_steps_and_outcome(source, K)
        self._check_texts(source)

    def _check_shapes(self, source: str) -> tuple[int, int, int, int]:
        """The arrays' shapes and dtypes against the run's length, state size and name lists.

        Returns
        -------
        tuple of int
            (K recorded states, obstacles, controls, N collision points).
        """
        K = int(np.shape(self.t)[0]) if np.ndim(self.t) == 1 else -1
        if K < 1:
            raise RecordError(source, f"array 't' has shape {np.shape(self.t)}; expected (K,) with K >= 1")
        n = self._state_size(source)
        n_obs, m = len(self.obstacle_names), len(self.control_names)
        k_clf = np.shape(self.slack)[1] if np.ndim(self.slack) == 2 else -1
        N = np.shape(self.collision_points)[0] if np.ndim(self.collision_points) == 2 else -1
        expected = {
            "state": (K, n), "pose": (K, 3), "control": (K - 1, m), "slack": (K - 1, k_clf), "V_d": (K - 1,),
            "V_theta": (K - 1,), "min_h": (K - 1, n_obs), "clearance": (K, n_obs),
            "obstacle_position": (K, n_obs, 2), "obstacle_velocity": (K, n_obs, 2), "step_time": (K - 1,),
            "n_rows": (K - 1,), "max_violation": (K - 1,), "goal": (2,), "u_max": (m,),
            "collision_points": (N, 2), "collision_owner": (N,),
        }
        for key, shape in expected.items():
            arr = getattr(self, key)
            if not isinstance(arr, np.ndarray) or arr.shape != shape or not np.issubdtype(arr.dtype, np.number):
                got = arr.shape if isinstance(arr, np.ndarray) else type(arr).__name__
                raise RecordError(source, f"array {key!r} has shape {got}; expected {shape} "
                                          f"for {K} recorded states, {n_obs} obstacles and {m} controls")
        return K, n_obs, m, N

    def _check_geometry(self, source: str, n_obs: int, m: int, N: int) -> None:
        """The robot's vertices, the obstacles' outlines, the control units and the collision points' owners."""
        if (self.robot_vertices.ndim != 2 or self.robot_vertices.shape[0] < 3 or self.robot_vertices.shape[1] != 2
                or not np.issubdtype(self.robot_vertices.dtype, np.number)):
            raise RecordError(source, f"array 'robot_vertices' has shape {self.robot_vertices.shape} "
                                      f"({self.robot_vertices.dtype}); expected (V >= 3, 2) numbers")
        if len(self.obstacle_outlines) != n_obs or any(o.ndim != 2 or o.shape[1] != 2 or
                                                       not np.issubdtype(o.dtype, np.number)
                                                       for o in self.obstacle_outlines):
            raise RecordError(source, f"{len(self.obstacle_outlines)} obstacle outlines for {n_obs} obstacle names "
                                      "(each (V, 2) numbers)")
        if len(self.control_units) != m:
            raise RecordError(source, f"{len(self.control_units)} control units for {m} control names")
        if N and (np.any(self.collision_owner < 0) or np.any(self.collision_owner >= max(n_obs, 1))):
            raise RecordError(source, f"array 'collision_owner' names obstacles outside 0..{n_obs - 1}")

    def _check_steps_and_outcome(self, source: str, K: int) -> None:
        """The liveness column, the outcomes and their steps, and the parameters' horizon."""
        if self.liveness.shape not in ((K - 1,), (0,)) or not np.issubdtype(self.liveness.dtype, np.number):
            raise RecordError(source, f"array 'liveness' has shape {self.liveness.shape} ({self.liveness.dtype}); "
                                      f"expected ({K - 1},) or (0,) numbers")
        b = self.backup
        if (not isinstance(b, np.ndarray) or b.shape not in ((K - 1,), (0,)) or not np.issubdtype(b.dtype, np.integer)
                or (b.size and (b.min() < 0 or b.max() > 2))):
            got = f"shape {b.shape} ({b.dtype})" if isinstance(b, np.ndarray) else type(b).__name__
            raise RecordError(source, f"array 'backup' has {got}; expected ({K - 1},) or (0,) integers in 0..2 "
                                      "(cbf_lab.backup.BACKUP_CODES)")
        if self.outcome not in OUTCOMES or self.loop_outcome not in LOOP_OUTCOMES:
            raise RecordError(source, f"outcome {self.outcome!r} (loop outcome {self.loop_outcome!r}) is not one "
                                      f"of {', '.join(OUTCOMES)}")
        for key in ("outcome_step", "loop_step"):
            if not 0 <= getattr(self, key) <= K - 1:
                raise RecordError(source, f"{key} {getattr(self, key)} is outside the run's steps 0..{K - 1}")
        if not isinstance(self.params, Params):
            raise RecordError(source, f"params is a {type(self.params).__name__}, not a cbf_lab.params.Params")
        if K - 1 > self.params.n_steps:
            raise RecordError(source, f"{K - 1} steps, more than the horizon of its parameters allows "
                                      f"(t_max / dt = {self.params.n_steps} steps)")

    def _check_texts(self, source: str) -> None:
        """The strings' lengths and the snapshot times (at most so many, finite numbers)."""
        texts = {"scenario": [self.scenario], "title": [self.title], "solver": [self.solver],
                 "obstacle_names": self.obstacle_names, "control_names": self.control_names,
                 "control_units": self.control_units}
        for key, values in texts.items():
            for value in values:
                if not isinstance(value, str) or len(value) > MAX_STRING_CHARS:
                    got = f"a string of {len(value)} characters" if isinstance(value, str) else type(value).__name__
                    raise RecordError(source, f"{key} holds {got}; expected strings of at most {MAX_STRING_CHARS} "
                                              "characters (MAX_STRING_CHARS in cbf_lab/config.py)")
        times = self.snapshot_times
        if (len(times) > MAX_SNAPSHOT_TIMES or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                        and np.isfinite(v) for v in times)):
            raise RecordError(source, f"snapshot_times {times if len(times) <= 20 else f'<{len(times)} entries>'} "
                                      f"is not a list of at most {MAX_SNAPSHOT_TIMES} finite numbers "
                                      "(MAX_SNAPSHOT_TIMES in cbf_lab/config.py)")

    def _state_size(self, source: str) -> int:
        """n of the record's dynamics: the paper's robots by name, a user's model from ``model``.

        Raises
        ------
        RecordError
            An unknown dynamics without a model description, or a description whose keys, types,
            name, m, control names or units do not agree with the record.
        """
        info = self.model
        if not isinstance(info, dict):
            raise RecordError(source, f"model is a {type(info).__name__}, not a dict")
        if not info:
            n = PAPER_STATE_SIZES.get(self.dynamics)
            if n is None:
                raise RecordError(source, f"dynamics {self.dynamics!r} is not single_integrator or unicycle, and the "
                                          f"record has no model description (meta 'model')")
            return n
        kinds = {"name": str, "n": int, "m": int, "control_names": list, "control_units": list, "R": (list, type(None)),
                 "class": str}
        if set(info) != set(kinds):
            raise RecordError(source, f"model has keys {sorted(info)}; expected {sorted(kinds)}")
        for key, kind in kinds.items():
            if not isinstance(info[key], kind) or isinstance(info[key], bool):
                raise RecordError(source, f"model {key!r} = {info[key]!r} has the wrong type")
        if info["name"] != self.dynamics or info["n"] < 1 or info["m"] != len(self.control_names):
            raise RecordError(source, f"model {info['name']!r} (n = {info['n']}, m = {info['m']}) does not match the "
                                      f"record's dynamics {self.dynamics!r} with {len(self.control_names)} controls")
        if info["control_names"] != list(self.control_names) or info["control_units"] != list(self.control_units):
            raise RecordError(source, "model control_names / control_units differ from the record's")
        if info["R"] is not None and (len(info["R"]) != info["m"] or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
                for v in info["R"])):
            raise RecordError(source, f"model R = {info['R']!r} is not {info['m']} positive numbers")
        return info["n"]

    # ------------------------------------------------------------------ files
    def write_npz(self, fh: BinaryIO) -> None:
        """Write the record as ``.npz`` content to an open binary file (what :meth:`save` writes)."""
        import json  # here, not at the top: a simulation that saves nothing never needs it

        meta = {
            "scenario": self.scenario, "title": self.title, "dynamics": self.dynamics,
            "params": self.params.to_dict(), "solver": self.solver, "obstacle_names": self.obstacle_names,
            "control_names": self.control_names, "control_units": self.control_units, "outcome": self.outcome,
            "outcome_step": self.outcome_step, "message": self.message, "snapshot_times": list(self.snapshot_times),
            "n_obstacles": len(self.obstacle_outlines), "loop_outcome": self.loop_outcome,
            "loop_step": self.loop_step, "collision_tolerance": COLLISION_TOL, "verdict_version": VERDICT_VERSION,
        }
        if self.model:  # a user's model only: the paper's robots' files stay as they were
            meta["model"] = self.model
        arrays = {key: getattr(self, key) for key in _ARRAYS}
        arrays.update({f"obstacle_outline_{i}": o for i, o in enumerate(self.obstacle_outlines)})
        np.savez_compressed(fh, meta=np.array(json.dumps(meta)), **arrays)

    def save(self, path: str | Path) -> Path:
        """Write the record to a ``.npz`` file, atomically (a temporary file renamed into place).

        Parameters
        ----------
        path : str or pathlib.Path
            Target file; ``.npz`` is appended when the name does not end in it (as numpy does).
            Missing parent folders are created.

        Returns
        -------
        pathlib.Path
            The path actually written: ``save("run1")`` returns ``Path("run1.npz")``.
        """
        return atomic_write_npz(path, self.write_npz)

    @staticmethod
    def _read(data: Any, file: str, members: dict[str, tuple[tuple[int, ...], np.dtype]]
              ) -> tuple[dict[str, Any], dict[str, np.ndarray], list[np.ndarray]]:
        """Meta, arrays and outlines of an open ``.npz``; the meta and the declared shapes are checked
        (``members``: :func:`_members`) before any array is read."""
        import json

        if "meta" not in data.files:
            raise RecordError(file, "no 'meta' entry: an .npz file not written by cbf_lab's Record.save")
        shape, dtype = members["meta.npy"]
        if shape != () or dtype.kind != "U" or dtype.itemsize > MAX_META_BYTES:
            raise RecordError(file, f"'meta' is a {dtype} array of shape {shape}; expected one string of at most "
                                    f"{MAX_META_BYTES} bytes (MAX_META_BYTES in cbf_lab/record.py)")
        try:
            meta = json.loads(str(data["meta"]))
        except json.JSONDecodeError as exc:
            raise RecordError(file, f"'meta' is not valid JSON ({exc})") from None
        except RecursionError:
            raise RecordError(file, "'meta' is JSON nested too deeply; not written by Record.save") from None
        if not isinstance(meta, dict):
            raise RecordError(file, "'meta' is not a JSON object")
        for key, kind in _META.items():
            if key not in meta:
                raise RecordError(file, f"meta has no {key!r}")
            if not isinstance(meta[key], kind) or (kind is int and isinstance(meta[key], bool)):
                raise RecordError(file, f"meta {key!r} = {shown(meta[key])} is not a {kind.__name__}")
        unknown = sorted(set(meta) - set(_META) - set(_META_VERDICT) - set(_META_MODEL))
        if unknown:
            raise RecordError(file, f"meta has unknown key {shown(unknown[0])}")
        n_obs = meta.pop("n_obstacles")
        names = [*_ARRAYS, *(f"obstacle_outline_{i}" for i in range(n_obs))]
        missing = [k for k in names if k not in data.files and k not in _OPTIONAL]
        if missing:
            raise RecordError(file, f"array {missing[0]!r} is missing")
        meta["params"] = _params_from_dict(meta["params"], file)

        def stand_in(key: str) -> np.ndarray:
            """A zero-memory array of the shape and dtype ``key`` declares (read-only, all zeros)."""
            shape, dtype = members[f"{key}.npy"]
            return np.broadcast_to(np.zeros((), dtype=dtype), shape)

        present = [key for key in _ARRAYS if key in data.files]  # a record saved before liveness has none
        outline_keys = [f"obstacle_outline_{i}" for i in range(n_obs)]
        # The declared shapes must make a consistent record before a byte of them is allocated.
        # The stand-ins' clearance is all zeros, so they are judged as not collided: they carry the
        # loop's own ending (the verdict of the real arrays is checked after they are read, in _judged).
        probe = {k: v for k, v in meta.items() if k not in ("collision_tolerance", "verdict_version")}
        _check_outcomes(probe["outcome"], probe.get("loop_outcome"), file)
        if probe["outcome"] == "collided":
            probe["outcome"], probe["outcome_step"] = probe["loop_outcome"], probe.get("loop_step", 0)
        try:
            Record(**probe, **{key: stand_in(key) for key in present},
                   obstacle_outlines=[stand_in(key) for key in outline_keys]).validate(file)
        except RecordError as exc:
            if exc.file == file:
                raise
            raise RecordError(file, exc.problem) from None
        arrays = {key: data[key] for key in present}
        if "backup" not in arrays:  # saved before the backup existed: every step was the QP's input
            arrays["backup"] = np.zeros(max(arrays["t"].shape[0] - 1, 0), dtype=np.int8)
        return meta, arrays, [data[key] for key in outline_keys]

    @classmethod
    def load(cls, path: str | Path) -> "Record":
        """Read a record written by :meth:`save`, and check it (see the module docstring).

        Raises
        ------
        RecordError
            The file is empty, not a regular file, truncated, not an ``.npz`` written by
            :meth:`save` (no or bad ``meta``, a missing array), crafted (a duplicated member, a
            header whose shape does not match the member's size, more than
            :data:`MAX_RECORD_BYTES` or a compression ratio over :data:`MAX_COMPRESSION_RATIO`),
            or its arrays do not agree in length; all but the last before any array is read.
        FileNotFoundError, OSError
            The file cannot be opened.
        """
        import zipfile  # here, not at the top: only reading a record needs them
        import zlib

        path = Path(path)
        file = str(path)
        kind = irregular_kind(os.stat(path).st_mode)  # before opening: opening a FIFO would block
        if kind is not None:
            raise RecordError(file, f"is {kind}, not a regular file; give a saved record (.npz)")
        with open(path, "rb") as fh:  # opened here, so that it is closed whatever np.load raises
            if os.fstat(fh.fileno()).st_size == 0:
                raise RecordError(file, "empty file; not a saved record")
            head = fh.read(6)
            fh.seek(0)
            if head == b"\x93NUMPY":
                raise RecordError(file, "a single .npy array, not a saved record (.npz)")
            if not head.startswith(b"PK"):
                raise RecordError(file, "not a saved record (neither a .npz archive nor a .npy array)")
            try:
                members = _members(fh, file)
                fh.seek(0)
                data = np.load(fh, allow_pickle=False)
            except (zipfile.BadZipFile, EOFError, zlib.error) as exc:
                raise RecordError(file, f"truncated or corrupt .npz ({exc})") from None
            except ValueError as exc:
                if isinstance(exc, RecordError):
                    raise
                raise RecordError(file, f"not a saved record ({exc})") from None
            with data:
                try:
                    meta, arrays, outlines = cls._read(data, file, members)
                except (zipfile.BadZipFile, EOFError, zlib.error, ValueError, OSError) as exc:
                    if isinstance(exc, RecordError):
                        raise
                    raise RecordError(file, f"truncated or corrupt .npz ({exc})") from None
        return cls._judged(meta, arrays, outlines, file)

    @classmethod
    def _judged(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray], outlines: list[np.ndarray],
                file: str) -> "Record":
        """The record of a file's meta and arrays, judged again; refused if a verdict it stores disagrees.

        A file holding ``collision_tolerance`` (written since :data:`cbf_lab.verdict.VERDICT_VERSION`
        1) must store the outcome and step that :func:`cbf_lab.verdict.collision` gives its
        clearance; an older file gets the recomputed verdict.
        """
        for key, kind in _META_VERDICT.items():
            value = meta.get(key)
            kinds = (int, float) if kind is float else (kind,)  # JSON writes 1e-06 as a float, 0.0 may come back as 0
            if key in meta and (isinstance(value, bool) or not isinstance(value, kinds)):
                raise RecordError(file, f"meta {key!r} = {value!r} is not a {kind.__name__}")
        tolerance = meta.pop("collision_tolerance", None)
        meta.pop("verdict_version", None)
        stored = (meta["outcome"], meta["outcome_step"])
        try:
            rec = cls(**meta, **arrays, obstacle_outlines=outlines)
        except RecordError as exc:
            raise RecordError(file, exc.problem) from None
        rec.validate(file)
        if tolerance is not None and (rec.outcome, rec.outcome_step) != stored:
            written = "" if tolerance == COLLISION_TOL else f" (the file was judged with a tolerance of {tolerance:g} m)"
            raise RecordError(file, f"stored outcome {stored[0]!r} at step {stored[1]} disagrees with the verdict of "
                                    f"its arrays, {rec.outcome!r} at step {rec.outcome_step}: {rec.message or 'no collision'}"
                                    f"{written}; the file was changed after it was written")
        return rec


def _members(fh: BinaryIO, file: str) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """The shape and dtype each member of an ``.npz`` declares, checked against the archive (see the
    module docstring); only the members' ``.npy`` headers are decompressed.

    Raises
    ------
    RecordError
        A duplicated or non-``.npy`` member, a compression method other than stored or deflated,
        a ratio over :data:`MAX_COMPRESSION_RATIO`, more than :data:`MAX_RECORD_BYTES` in all, an
        object (pickled) dtype, or a header whose shape and dtype do not take the member's size.
    zipfile.BadZipFile, EOFError, zlib.error, ValueError
        A damaged archive or header (the caller names the file).
    """
    import zipfile

    out: dict[str, tuple[tuple[int, ...], np.dtype]] = {}
    total = 0
    with zipfile.ZipFile(fh) as zf:
        infos = zf.infolist()
        for info in infos:
            name = info.filename
            if name in out:
                raise RecordError(file, f"member {shown(name)} appears twice in the archive: a saved record holds each "
                                        "array once (a crafted or damaged file); save the record again")
            out[name] = ((), np.dtype(float))  # filled in below
            if not name.endswith(".npy"):
                raise RecordError(file, f"member {shown(name)} is not an array (.npy); not a saved record")
            if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
                raise RecordError(file, f"member {name!r} uses compression method {info.compress_type}; a saved "
                                        "record has only stored or deflated members")
            if info.file_size > MAX_COMPRESSION_RATIO * max(info.compress_size, 1):
                raise RecordError(file, f"member {name!r} declares {info.file_size} bytes from {info.compress_size} "
                                        f"compressed, a ratio over {MAX_COMPRESSION_RATIO}:1 (MAX_COMPRESSION_RATIO in "
                                        "cbf_lab/record.py): a zip bomb or a forged size")
            total += info.file_size
            if total > MAX_RECORD_BYTES:
                raise RecordError(file, f"its arrays take at least {total} bytes uncompressed, over the limit of "
                                        f"{MAX_RECORD_BYTES} (MAX_RECORD_BYTES in cbf_lab/record.py): no run within "
                                        "the package's limits records that much (a zip bomb?)")
        for info in infos:
            with zf.open(info) as member:
                version = np.lib.format.read_magic(member)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(member)
                else:
                    shape, _, dtype = np.lib.format.read_array_header_2_0(member)
                header = member.tell()
            name = info.filename
            if dtype.hasobject:
                raise RecordError(file, f"member {name!r} holds Python objects ({dtype}); a saved record holds "
                                        "numbers and one string only")
            size = header + math.prod(shape) * dtype.itemsize
            if size != info.file_size:
                raise RecordError(file, f"member {name!r} declares an array of shape {shape} {dtype} "
                                        f"({size - header} bytes) but holds {info.file_size - header}: a crafted or "
                                        "damaged file")
            out[name] = (tuple(int(n) for n in shape), dtype)
    return out


#: The shape and dtype each member of an ``.npz`` declares, checked against the archive before any
#: array is read (public for the other saved records of the package: :mod:`cbf_lab.fleet.record`).
npz_members = _members
