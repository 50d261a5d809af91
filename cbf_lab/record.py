"""The trajectory record: everything a run produced, and everything a figure needs.

A :class:`Record` is what :func:`cbf_lab.simulate.simulate` returns. Figures and reports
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
====================  ===========================  =====================================

plus the geometry (robot polygon, obstacle outlines and collision points, in their own
frames), the goal, the parameters and the outcome.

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
from cbf_lab.files import atomic_write
from cbf_lab.geometry.frames import body_to_world
from cbf_lab.params import Params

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

#: "timed_out" is timed out while moving; "deadlocked" timed out in a deadlock that began at
#: ``outcome_step`` (:class:`cbf_lab.liveness.detector.DeadlockDetector`).
OUTCOMES = ("arrived", "timed_out", "deadlocked", "infeasible", "solver_failure")

_ARRAYS = (
    "t", "state", "pose", "control", "slack", "V_d", "V_theta", "min_h", "clearance",
    "obstacle_position", "obstacle_velocity", "step_time", "n_rows", "max_violation",
    "goal", "robot_vertices", "u_max", "collision_points", "collision_owner", "liveness",
)
#: Arrays a record saved before they existed may lack (loaded as empty).
_OPTIONAL = ("liveness",)
_META = {
    "scenario": str, "title": str, "dynamics": str, "params": dict, "solver": str, "obstacle_names": list,
    "control_names": list, "control_units": list, "outcome": str, "outcome_step": int, "message": str,
    "snapshot_times": list, "n_obstacles": int,
}
#: Arrays that must stay finite in a valid run, with the name a report uses for them
#: (V_theta is NaN by design when there is no heading CLF; step times are wall clock).
_FINITE = (("min_h", "h"), ("clearance", "exact clearance"), ("state", "state"), ("pose", "pose"),
           ("control", "control"), ("slack", "slack"), ("V_d", "V_d"), ("obstacle_position", "obstacle position"),
           ("obstacle_velocity", "obstacle velocity"), ("max_violation", "QP constraint violation"))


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


@dataclass
class Record:
    """One closed-loop run (see the module docstring for the arrays).

    ``params`` is the :class:`~cbf_lab.params.Params` the run used (a plain dict only on disk).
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

    # ------------------------------------------------------------------ queries
    @property
    def arrived(self) -> bool:
        """True when the robot reached the goal within the arrival tolerance."""
        return self.outcome == "arrived"

    @property
    def deadlocked(self) -> bool:
        """True when the run timed out in a deadlock (which began at ``outcome_step``)."""
        return self.outcome == "deadlocked"

    @property
    def arrival_time(self) -> float | None:
        """Time of arrival in s, or None."""
        return float(self.t[self.outcome_step]) if self.arrived else None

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
        return {
            "arrived": self.arrived,
            "outcome": self.outcome,
            "outcome_step": self.outcome_step,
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
        K = int(np.shape(self.t)[0]) if np.ndim(self.t) == 1 else -1
        if K < 1:
            raise RecordError(source, f"array 't' has shape {np.shape(self.t)}; expected (K,) with K >= 1")
        n = {"single_integrator": 2, "unicycle": 3}.get(self.dynamics)
        if n is None:
            raise RecordError(source, f"dynamics {self.dynamics!r} is not single_integrator or unicycle")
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
        if self.liveness.shape not in ((K - 1,), (0,)) or not np.issubdtype(self.liveness.dtype, np.number):
            raise RecordError(source, f"array 'liveness' has shape {self.liveness.shape} ({self.liveness.dtype}); "
                                      f"expected ({K - 1},) or (0,) numbers")
        if self.outcome not in OUTCOMES:
            raise RecordError(source, f"outcome {self.outcome!r} is not one of {', '.join(OUTCOMES)}")
        if not 0 <= self.outcome_step <= K - 1:
            raise RecordError(source, f"outcome_step {self.outcome_step} is outside the run's steps 0..{K - 1}")
        if not isinstance(self.params, Params):
            raise RecordError(source, f"params is a {type(self.params).__name__}, not a cbf_lab.params.Params")
        if K - 1 > self.params.n_steps:
            raise RecordError(source, f"{K - 1} steps, more than the horizon of its parameters allows "
                                      f"(t_max / dt = {self.params.n_steps} steps)")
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

    # ------------------------------------------------------------------ files
    def write_npz(self, fh: BinaryIO) -> None:
        """Write the record as ``.npz`` content to an open binary file (what :meth:`save` writes)."""
        import json  # here, not at the top: a simulation that saves nothing never needs it

        meta = {
            "scenario": self.scenario, "title": self.title, "dynamics": self.dynamics,
            "params": self.params.to_dict(), "solver": self.solver, "obstacle_names": self.obstacle_names,
            "control_names": self.control_names, "control_units": self.control_units, "outcome": self.outcome,
            "outcome_step": self.outcome_step, "message": self.message, "snapshot_times": list(self.snapshot_times),
            "n_obstacles": len(self.obstacle_outlines),
        }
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
        path = Path(path)
        if not path.name.endswith(".npz"):
            path = path.with_name(path.name + ".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        return atomic_write(path, self.write_npz)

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
        unknown = sorted(set(meta) - set(_META))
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
        Record(**meta, **{key: stand_in(key) for key in present},
               obstacle_outlines=[stand_in(key) for key in outline_keys]).validate(file)
        arrays = {key: data[key] for key in present}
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
        rec = cls(**meta, **arrays, obstacle_outlines=outlines)
        rec.validate(file)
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
