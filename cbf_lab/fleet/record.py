"""The record of a fleet run, its verdict, its summary and its ``.npz`` file.

:class:`FleetRecord` holds what :func:`cbf_lab.fleet.simulate_fleet` produced (every pose, input and
controller time) and the exact clearance of every robot pair and robot-obstacle pair at every
recorded state (:mod:`cbf_lab.fleet.clearances`). Its verdict is the one of the single-robot
record: :func:`cbf_lab.verdict.collision` on each robot's row of that clearance (other robots and
obstacles alike), so a robot *collided* when its exact clearance to anything goes below
``-COLLISION_TOL``.

Per robot: ``outcome`` is "collided" (the verdict), else "arrived" (its reference point within its
arrival tolerance at the last state), else "timed_out"; ``arrival_time`` is the time from which
it stayed within the tolerance to the end. The rates are those of GCBF+: safety (never collided),
arrival (reached, whatever the safety) and success (both).

Files: :meth:`FleetRecord.save` writes one ``.npz`` atomically (a JSON ``meta`` string and plain
arrays, no pickles); :meth:`FleetRecord.load` checks the archive as :meth:`cbf_lab.record.Record.load`
does (:func:`cbf_lab.record.npz_members`: duplicated or non-array members, sizes, zip bombs, object
dtypes, all before an array is read), then the arrays' shapes against one another, and refuses a
file whose stored outcomes disagree with the verdict of its own arrays (a file changed after it
was written).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from cbf_lab.config import irregular_kind
from cbf_lab.errors import RecordError
from cbf_lab.files import atomic_write_npz
from cbf_lab.params import Params
from cbf_lab.record import MAX_META_BYTES, npz_members
from cbf_lab.verdict import COLLISION_TOL, VERDICT_VERSION, Collision, collision

__all__ = ["FleetRecord", "FLEET_RECORD_VERSION", "OUTCOMES"]

FLEET_RECORD_VERSION = 1
OUTCOMES = ("arrived", "collided", "timed_out")

#: Array members and their number of dimensions.
_ARRAYS = {"t": 1, "poses": 3, "controls": 3, "vertices": 3, "n_vertices": 1, "goals": 2, "arrival_tolerance": 1,
           "obstacle_position": 3, "obstacle_outline": 3, "n_outline": 1, "clearance": 3, "pair_clearance": 1,
           "agent_time": 2, "infeasible": 2, "neighbours": 2}
_META = {"scene": str, "title": str, "mode": str, "sensing": float, "resolve": str, "dt": float, "names": list,
         "dynamics": list, "obstacle_names": list, "params": dict, "outcome": list, "first_collision": list,
         "collision_tolerance": float, "verdict_version": int, "fleet_record_version": int}


def _padded(items: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    n = max((len(v) for v in items), default=1)
    out = np.zeros((len(items), n, 2))
    for k, v in enumerate(items):
        out[k, :len(v)] = v
        out[k, len(v):] = v[-1] if len(v) else 0.0
    return out, np.array([len(v) for v in items], dtype=np.int64)


@dataclass(repr=False)
class FleetRecord:
    """A fleet run (see the module docstring). Shapes: K recorded states, N robots, n_obs obstacles.

    Attributes
    ----------
    scene, title, mode, resolve : str
    sensing, dt : float
        Sensing radius (m) and time step (s).
    names, dynamics : list of str
        (N,) each robot's name and dynamics.
    obstacle_names : list of str
    params : dict
        dynamics -> :class:`~cbf_lab.params.Params`.
    t : numpy.ndarray
        (K,) times, s, the start included.
    poses : numpy.ndarray
        (K, N, 3) x, y (m), heading (rad; a single integrator keeps its start heading).
    controls : numpy.ndarray
        (K - 1, N, 2) inputs held over each step.
    vertices : numpy.ndarray
        (N, V, 2) each body's polygon in its own frame (``n_vertices`` (N,) of them real, the rest repeat the last).
    goals : numpy.ndarray
        (N, 2) metres.
    arrival_tolerance : numpy.ndarray
        (N,) metres.
    obstacle_position : numpy.ndarray
        (K, n_obs, 2) obstacle reference points, metres.
    obstacle_outline : numpy.ndarray
        (n_obs, M, 2) outlines in the obstacles' frames (``n_outline`` real points each), metres.
    clearance : numpy.ndarray
        (K, N, N + n_obs) metres: robot r's exact clearance to robot q (column q; NaN for q = r;
        exact below 0.5 m, a lower bound above, :mod:`cbf_lab.fleet.clearances`) and to obstacle o
        (column N + o, exact).
    pair_clearance : numpy.ndarray
        (K,) the smallest exact clearance over all robot pairs (NaN for one robot), metres.
    agent_time : numpy.ndarray
        (K - 1, N) controller CPU time per agent-step, s.
    infeasible : numpy.ndarray
        (K - 1, N) int8, nonzero where the robot's QP had no solution: 1 it braked, 2 it applied a
        verified backup input (:meth:`cbf_lab.fleet.agent.Agent.fallback`).
    neighbours : numpy.ndarray
        (K - 1, N) int16, neighbours within the sensing radius.
    """

    scene: str
    title: str
    mode: str
    sensing: float
    resolve: str
    dt: float
    names: list[str]
    dynamics: list[str]
    obstacle_names: list[str]
    params: dict[str, Params]
    t: np.ndarray
    poses: np.ndarray
    controls: np.ndarray
    vertices: np.ndarray
    n_vertices: np.ndarray
    goals: np.ndarray
    arrival_tolerance: np.ndarray
    obstacle_position: np.ndarray
    obstacle_outline: np.ndarray
    n_outline: np.ndarray
    clearance: np.ndarray
    pair_clearance: np.ndarray
    agent_time: np.ndarray
    infeasible: np.ndarray
    neighbours: np.ndarray
    outcome: list[str] = field(init=False)
    collisions: list[Collision | None] = field(init=False)
    reached: np.ndarray = field(init=False)
    arrival_time: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.validate("<FleetRecord>")
        self._judge()

    # ------------------------------------------------------------------ building
    @classmethod
    def from_run(cls, fleet: Any, mode: str, sets: dict[str, Params], sensing: float, resolve: str, dt: float,
                 poses: np.ndarray, controls: np.ndarray, agent_time: np.ndarray, infeasible: np.ndarray,
                 neighbours: np.ndarray, obstacle_position: np.ndarray, tolerance: np.ndarray) -> "FleetRecord":
        """The record of a finished loop: the clearances computed, the verdict given."""
        from cbf_lab.fleet.clearances import obstacle_clearance, robot_clearance

        bodies = [r.body for r in fleet.robots]
        shapes = [o.shape for o in fleet.obstacles]
        C, pair_min = robot_clearance(bodies, poses)
        O = obstacle_clearance(bodies, shapes, poses, obstacle_position)
        vertices, n_vertices = _padded([b.vertices for b in bodies])
        outline, n_outline = _padded([o.shape.outline() for o in fleet.obstacles])
        if not shapes:
            outline, n_outline = np.zeros((0, 1, 2)), np.zeros(0, dtype=np.int64)
        K = poses.shape[0]
        return cls(fleet.name, fleet.title or fleet.name, mode, float(sensing), resolve, float(dt),
                   [r.name for r in fleet.robots], [r.dynamics for r in fleet.robots],
                   [o.name for o in fleet.obstacles], dict(sets), np.arange(K) * dt, poses, controls, vertices,
                   n_vertices, np.array([r.goal for r in fleet.robots]), np.asarray(tolerance, dtype=float),
                   obstacle_position, outline, n_outline, np.concatenate((C, O), axis=2), pair_min, agent_time,
                   infeasible.astype(np.int8), neighbours.astype(np.int16))

    # ------------------------------------------------------------------ checks and verdict
    def validate(self, source: str) -> None:
        """Check that the arrays agree in shape and that poses and times are finite.

        Raises
        ------
        RecordError
        """
        K, N = self.poses.shape[:2] if self.poses.ndim == 3 else (-1, -1)
        n_obs = len(self.obstacle_names)
        want = {"t": (K,), "poses": (K, N, 3), "controls": (K - 1, N, 2), "n_vertices": (N,), "goals": (N, 2),
                "arrival_tolerance": (N,), "obstacle_position": (K, n_obs, 2), "n_outline": (n_obs,),
                "clearance": (K, N, N + n_obs), "pair_clearance": (K,), "agent_time": (K - 1, N),
                "infeasible": (K - 1, N), "neighbours": (K - 1, N)}
        if K < 1 or N < 1:
            raise RecordError(source, f"poses has shape {self.poses.shape}; expected (K >= 1, N >= 1, 3)")
        for key, shape in want.items():
            if getattr(self, key).shape != shape:
                raise RecordError(source, f"{key} has shape {getattr(self, key).shape}; the record's "
                                          f"{K} states, {N} robots and {n_obs} obstacles need {shape}")
        if self.vertices.ndim != 3 or self.vertices.shape[0] != N or self.vertices.shape[2] != 2:
            raise RecordError(source, f"vertices has shape {self.vertices.shape}; expected ({N}, V, 2)")
        if self.obstacle_outline.ndim != 3 or self.obstacle_outline.shape[0] != n_obs:
            raise RecordError(source, f"obstacle_outline has shape {self.obstacle_outline.shape}; expected ({n_obs}, M, 2)")
        for key in ("names", "dynamics"):
            if len(getattr(self, key)) != N:
                raise RecordError(source, f"{key} has {len(getattr(self, key))} entries for {N} robots")
        for key in ("t", "poses", "controls", "goals", "arrival_tolerance", "obstacle_position", "vertices"):
            if not np.isfinite(getattr(self, key)).all():
                raise RecordError(source, f"{key} holds a NaN or an infinity")
        if not (np.all(self.n_vertices >= 3) and np.all(self.n_vertices <= self.vertices.shape[1])):
            raise RecordError(source, "n_vertices does not fit vertices")

    def _judge(self) -> None:
        """The verdict of every robot from its clearance row, and its arrival."""
        names = [*self.names, *self.obstacle_names]
        self.collisions = [collision(self.clearance[:, r, :], self.t, names) for r in range(len(self.names))]
        gaps = np.hypot(*(self.poses[-1, :, :2] - self.goals).T)
        self.reached = gaps <= self.arrival_tolerance
        self.outcome = ["collided" if c is not None else "arrived" if a else "timed_out"
                        for c, a in zip(self.collisions, self.reached)]
        inside = np.hypot(self.poses[..., 0] - self.goals[:, 0], self.poses[..., 1] - self.goals[:, 1]) \
            <= self.arrival_tolerance                                          # (K, N)
        # the first state from which the robot stays inside to the end
        outside_after = np.flip(np.cumsum(np.flip(~inside, axis=0), axis=0), axis=0)  # states outside at or after k
        stays = outside_after == 0
        first = np.argmax(stays, axis=0)
        self.arrival_time = np.where(self.reached, self.t[first], np.nan)

    @property
    def first_collision(self) -> list[int]:
        """(N,) the first recorded state at which each robot collided, -1 for none."""
        return [-1 if c is None else c.step for c in self.collisions]

    @property
    def collided(self) -> np.ndarray:
        """(N,) bool."""
        return np.array([c is not None for c in self.collisions])

    @property
    def n(self) -> int:
        return len(self.names)

    def rates(self) -> dict[str, float]:
        """GCBF+'s rates: safety (never collided), arrival (reached at the end) and success (both), in [0, 1]."""
        safe = ~self.collided
        return {"safety": float(safe.mean()), "arrival": float(self.reached.mean()),
                "success": float((safe & self.reached).mean())}

    def summary(self) -> dict[str, Any]:
        """A JSON-able summary: the rates, time to goal, step times, QP failures, smallest clearances."""
        times = self.agent_time.ravel()
        at = self.arrival_time[~np.isnan(self.arrival_time)]
        pair = self.pair_clearance[~np.isnan(self.pair_clearance)]
        obs = self.clearance[:, :, self.n:]
        return {
            "scene": self.scene, "mode": self.mode, "robots": self.n, "sensing_m": self.sensing,
            "resolve": self.resolve, "steps": int(len(self.t) - 1), "t_end_s": float(self.t[-1]),
            **{f"{k}_rate": v for k, v in self.rates().items()},
            "collided": [self.names[r] for r in np.flatnonzero(self.collided)],
            "collisions": [c.message for c in self.collisions if c is not None],
            "time_to_goal_mean_s": float(at.mean()) if len(at) else None,
            "time_to_goal_max_s": float(at.max()) if len(at) else None,
            "agent_step_ms_median": float(np.median(times) * 1e3) if len(times) else None,
            "agent_step_ms_p95": float(np.percentile(times, 95) * 1e3) if len(times) else None,
            "agent_step_ms_max": float(times.max() * 1e3) if len(times) else None,
            "infeasible_agent_steps": int(np.count_nonzero(self.infeasible)),
            "backup_agent_steps": int(np.count_nonzero(self.infeasible == 2)),
            "min_pair_clearance_m": float(pair.min()) if len(pair) else None,
            "min_obstacle_clearance_m": float(obs.min()) if obs.size else None,
            "mean_neighbours": float(self.neighbours.mean()) if self.neighbours.size else 0.0,
        }

    def __repr__(self) -> str:
        r = self.rates()
        return (f"FleetRecord({self.scene!r}, mode={self.mode!r}, {self.n} robots, {len(self.t) - 1} steps, "
                f"safety {r['safety']:.3f}, arrival {r['arrival']:.3f})")

    # ------------------------------------------------------------------ files
    def write_npz(self, fh: BinaryIO) -> None:
        """Write the record as ``.npz`` content to an open binary file (what :meth:`save` writes)."""
        meta = {"scene": self.scene, "title": self.title, "mode": self.mode, "sensing": self.sensing,
                "resolve": self.resolve, "dt": self.dt, "names": list(self.names), "dynamics": list(self.dynamics),
                "obstacle_names": list(self.obstacle_names),
                "params": {k: p.to_dict() for k, p in self.params.items()}, "outcome": list(self.outcome),
                "first_collision": self.first_collision, "collision_tolerance": COLLISION_TOL,
                "verdict_version": VERDICT_VERSION, "fleet_record_version": FLEET_RECORD_VERSION}
        np.savez_compressed(fh, meta=np.array(json.dumps(meta)), **{k: getattr(self, k) for k in _ARRAYS})

    def save(self, path: str | Path) -> Path:
        """Write the record to a ``.npz`` file atomically (``.npz`` appended when missing); returns the path."""
        return atomic_write_npz(path, self.write_npz)

    @classmethod
    def load(cls, path: str | Path) -> "FleetRecord":
        """Read a record written by :meth:`save` and judge it again (see the module docstring).

        Raises
        ------
        RecordError
            Not a regular file, empty, not an ``.npz`` of :meth:`save`, a crafted archive, arrays
            that disagree in shape, or stored outcomes that disagree with the verdict of its arrays.
        """
        import zipfile
        import zlib

        path = Path(path)
        file = str(path)
        kind = irregular_kind(os.stat(path).st_mode)
        if kind is not None:
            raise RecordError(file, f"is {kind}, not a regular file; give a saved fleet record (.npz)")
        with open(path, "rb") as fh:
            if os.fstat(fh.fileno()).st_size == 0:
                raise RecordError(file, "empty file; not a saved fleet record")
            if not fh.read(2).startswith(b"PK"):
                raise RecordError(file, "not a saved fleet record (not a .npz archive)")
            fh.seek(0)
            try:
                members = npz_members(fh, file)
                fh.seek(0)
                with np.load(fh, allow_pickle=False) as data:
                    meta = cls._meta(data, members, file)
                    arrays = {}
                    for key, ndim in _ARRAYS.items():
                        if f"{key}.npy" not in members:
                            raise RecordError(file, f"array {key!r} is missing")
                        shape, dtype = members[f"{key}.npy"]
                        if len(shape) != ndim or dtype.kind not in "iuf":
                            raise RecordError(file, f"array {key!r} is {dtype} of shape {shape}; expected "
                                                    f"{ndim} dimensions of numbers")
                        arrays[key] = data[key]
            except (zipfile.BadZipFile, EOFError, zlib.error, OSError) as exc:
                raise RecordError(file, f"truncated or corrupt .npz ({exc})") from None
            except ValueError as exc:
                if isinstance(exc, RecordError):
                    raise
                raise RecordError(file, f"not a saved fleet record ({exc})") from None
        stored = (meta.pop("outcome"), meta.pop("first_collision"))
        for key in ("collision_tolerance", "verdict_version", "fleet_record_version"):
            meta.pop(key)
        try:
            params = {k: Params(**v) for k, v in meta.pop("params").items()}
        except (TypeError, ValueError) as exc:
            raise RecordError(file, f"meta 'params' is not a parameter set ({exc})") from None
        try:
            rec = cls(**meta, params=params, **arrays)
        except RecordError as exc:
            raise RecordError(file, exc.problem) from None
        if (rec.outcome, rec.first_collision) != (list(stored[0]), list(stored[1])):
            raise RecordError(file, f"stored outcomes {stored[0]} (first collisions {stored[1]}) disagree with the "
                                    f"verdict of its arrays, {rec.outcome} ({rec.first_collision}); the file was "
                                    "changed after it was written")
        return rec

    @staticmethod
    def _meta(data: Any, members: dict, file: str) -> dict[str, Any]:
        if "meta.npy" not in members:
            raise RecordError(file, "no 'meta' entry: not written by FleetRecord.save")
        shape, dtype = members["meta.npy"]
        if shape != () or dtype.kind != "U" or dtype.itemsize > MAX_META_BYTES:
            raise RecordError(file, f"'meta' is a {dtype} array of shape {shape}; expected one string")
        try:
            meta = json.loads(str(data["meta"]))
        except (json.JSONDecodeError, RecursionError) as exc:
            raise RecordError(file, f"'meta' is not valid JSON ({exc})") from None
        if not isinstance(meta, dict):
            raise RecordError(file, "'meta' is not a JSON object")
        for key, kind in _META.items():
            if key not in meta:
                raise RecordError(file, f"meta has no {key!r}")
            kinds = (int, float) if kind is float else (kind,)
            if isinstance(meta[key], bool) or not isinstance(meta[key], kinds):
                raise RecordError(file, f"meta {key!r} = {meta[key]!r} is not a {kind.__name__}")
        unknown = sorted(set(meta) - set(_META))
        if unknown:
            raise RecordError(file, f"meta has unknown key {unknown[0]!r}")
        if meta["fleet_record_version"] != FLEET_RECORD_VERSION:
            raise RecordError(file, f"fleet record version {meta['fleet_record_version']}; this cbf_lab reads "
                                    f"version {FLEET_RECORD_VERSION}")
        if not math.isfinite(meta["sensing"]) or not math.isfinite(meta["dt"]):
            raise RecordError(file, "meta 'sensing' or 'dt' is not finite")
        return meta
