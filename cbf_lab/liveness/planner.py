"""Planner escape: an anytime lattice A* over robot motion primitives, its path as the CLF's goal.

Literature: a global planner layered over a CBF safety filter, the planner's path as the
CLF's goal: hybrid A* / state lattices over motion primitives (Dolgov et al. 2010; Pivtoraiko
and Kelly 2009), the "planner + CBF-QP" layering of Singletary et al. 2021, pure-pursuit
tracking of the path (Coulter 1992).

How it works
------------
**Edges.** Every edge of the search is an exact trajectory of the robot's model with a
constant input held for a duration (:func:`unicycle_primitives`, :func:`holonomic_primitives`):

* unicycle: arcs held ``duration`` s at v = ``speed`` (at most u_max[0]) with omega in
  {-w, -w/2, 0, w/2, w}, w = u_max[1], at v = +-``speed``/2 with omega in {-w, 0, w}
  (reversing too: the heading CLF V_theta is zero with the goal straight behind as well as
  ahead, so a goal behind the robot on the path backs it up), and turns in place (v = 0,
  omega = +-w for 45 degrees). Poses along an edge are the closed-form solution of eq. (2)
  with (v, omega) constant, so every edge is a motion the unicycle can make within its bounds;
* single integrator: the 8 grid moves of one ``resolution`` cell at ``speed`` along the move
  (at most the smaller u_max), at the fixed heading: a holonomic grid search.

**Collision check.** An expansion checks all its edges at once: each edge is sampled at
poses close enough that the robot's farthest vertex and the fastest obstacle together move
at most 2 ``margin`` between two samples (so between samples the robot keeps clearance >= 0
when both samples keep ``margin``); at each sample the robot's exact polygon must keep the
required gap to every obstacle at its *predicted* position at the time the robot would be
there (the tracks of eq. 3, ``EscapeContext.obstacle_position``, linear between steps; time
along the plan = the primitives' durations). A bounding-circle test in numpy clears most
samples; the rest go to one vectorised :func:`shapely.intersects` call per obstacle against
the obstacle grown by the gap (prepared, cached), the gap of a moving obstacle widened by
``speed_gap`` x its top speed. The required gap is ``margin``, ramped from
half the start pose's clearance over the first ``ramp`` metres of path (a robot stuck in a deadlock
starts closer than ``margin``; a steep ramp leaves it only edges whose clearance grows fast, and a
robot backed against an obstacle often has none: the search then fails at its first expansion).

**Search.** A* over continuous poses with a closed set of (x, y) cells of ``resolution``
metres and ``headings`` heading bins (hybrid A*); cost = time at top speed (duration x
``speed``, m) + ``turn_cost`` per radian turned, reversing twice that; f = g + ``weight`` h. The
heuristic h is the 8-connected Dijkstra distance from the goal
(:func:`scipy.sparse.csgraph.dijkstra`; Euclidean without scipy or where the grid cannot see
the start) over the cells that keep the robot's inner disc (the reference point's distance to
the robot's boundary) plus ``margin`` off the obstacles that do not move from the planning
step on; moving obstacles enter only through the edge check. The goal is reached when a
sample comes within ``goal_tolerance`` of the goal position.

**Bounded step time.** The search is anytime across steps (:class:`LatticeSearch`): each step
it expands at most ``expansions`` nodes and stops earlier once ``budget`` seconds of the
injected ``clock`` have passed in this step; the frontier is kept and the search resumes at
the next step (meanwhile the CLF follows the old path, or the true goal; during the very first
search the CLF's goal is the robot's own position: it waits, a few steps; that search's first
step gets ``first_expansions`` and ``first_budget`` instead). The expansion order
does not depend on where the search was cut, so the path equals the one-shot search's. A
search fails after ``max_expansions`` nodes. A found path is cached while it stays valid:
every ``check_every`` seconds its remaining samples, re-timed from now, are checked against
the predicted obstacles (half the margin); a search starts again when that fails, and (at
most once per ``replan_every`` s) on a detected deadlock, on a stall (moved less than
``stall_distance`` in ``stall_time``) or when the robot is ``max_deviation`` off the path.

**Tracking goal.** The CLF sees a point in the direction of the path point ``lookahead``
metres (along the path) ahead of the path point nearest the robot (pure pursuit), ``reach``
x the plan's speed there away from the robot: V_theta turns the unicycle toward it and V_d
drives it at about gamma_d x that distance / 2. Once that point is the path's end, and
whenever there is no path, the CLF sees the true goal. ``tracking="timed"`` (the unicycle's
default) keeps the robot to the plan's timing, the one its collision check against the moving
obstacles used: the speed in that distance is the plan's plus ``sync_gain`` x (path length the
schedule expects by now - the robot's), clipped to [0, u_max]; the schedule starts at the
search's step and restarts at every re-check that passes (which re-times the rest of the path
from the robot's path point). Plain pursuit drives the unicycle faster than the plan (reach
2.5 s), so it reaches a moving obstacle's crossing before the plan expected it there. (``tracking="stanley"`` steers along
the path's direction instead, corrected by the lateral offset; it arrived less often.)

Guarantees and limits
---------------------
Only the goal the CLF rows see changes; the CBF rows are untouched, so safety is the CBF's.
The path is collision-free (with the required gap) at its samples against the obstacles'
predicted positions at the plan's own timing; the closed loop tracks it only approximately
(the CLF's speed and turning differ from the plan's, and the CBF deflects it), so the robot
may meet obstacles the plan avoided: the CBF, not the planner, keeps it safe, and a stale path
is re-checked and replanned. The search is resolution-complete at best (no waiting primitive;
the closed set ignores time), cut at ``max_expansions``, and nothing guarantees arrival.
Step time: at most ``expansions`` node expansions and about ``budget`` seconds of search (plus
one expansion's overrun and, at a search's first step, its heuristic grid: a few ms) per step.
The ``expansions`` quota is the budget that acts by default (20 expansions per step, about
0.5 ms each on a quiet 2-core machine; 40 at the very first step, which also builds the heuristic grid: about 50 ms): a budget of work, not of
wall time, so a run is the same record every time on one machine, whatever its load. A wall
``budget`` on the injected ``clock`` (default inf: off) can cap a step's search as well, for
a live panel on a slow machine; a step the clock cuts first (counted in
:attr:`PlannerEscape.clock_cuts`) then makes the run depend on the machine's load. Clock
budgets of 18 ms and 60 ms were tried as defaults: under load (four processes on two cores)
they cut searches and the stored bake-off could not be reproduced.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cbf_lab.barriers.cbf import CBFRows
from cbf_lab.geometry.frames import cos_sin, directions
from cbf_lab.liveness.escape import Escape, EscapeContext
from cbf_lab.lazy import lazy_import

shapely = lazy_import("shapely")  # on first use: `import cbf_lab` stays light

#: Per-model defaults of :class:`PlannerEscape` (tuned on the bake-off's study seeds, exact CBF with the
#: guard): margin m, top speed m/s, reach s, tracking. The unicycle needs the wider margin (the exact CBF's
#: discrete guard and its approach-speed limit alpha h slow it near obstacles) and a slower plan.
DEFAULTS = {"unicycle": {"margin": 0.5, "speed": 1.5, "reach": 2.5, "tracking": "timed"},
            "single_integrator": {"margin": 0.3, "speed": 2.0, "reach": 2.0, "tracking": "pursuit"}}

__all__ = ["PlannerEscape", "DEFAULTS", "Primitives", "LatticeSearch", "Scene", "unicycle_primitives", "holonomic_primitives",
           "unicycle_poses"]


def _finite(name: str, value: object, positive: bool = True, allow_inf: bool = False) -> float:
    """``value`` as a float; ValueError naming ``name`` if it is NaN, infinite (unless allowed) or not > 0."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"PlannerEscape: {name} must be a number, got {value!r}") from None
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ValueError(f"PlannerEscape: {name} must be finite, got {value!r}")
    if positive and not v > 0:
        raise ValueError(f"PlannerEscape: {name} must be > 0, got {value!r}")
    return v


def unicycle_poses(v: np.ndarray, omega: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Exact solution of eq. (2) from the pose (0, 0, 0) with (v, omega) held constant.

    Parameters
    ----------
    v, omega : numpy.ndarray
        Broadcastable speeds, m/s and rad/s.
    t : numpy.ndarray
        Times, s.

    Returns
    -------
    numpy.ndarray
        (..., 3) poses (x, y, theta) at t, m and rad.
    """
    v, omega, t = np.broadcast_arrays(np.asarray(v, float), np.asarray(omega, float), np.asarray(t, float))
    th = omega * t
    small = np.abs(omega) < 1e-12
    w = np.where(small, 1.0, omega)
    d = directions(th.ravel()).reshape(th.shape + (2,))  # (..., 2): cos, sin of th
    x = np.where(small, v * t, v * d[..., 1] / w)
    y = np.where(small, 0.0, v * (1.0 - d[..., 0]) / w)
    return np.stack((x, y, th), axis=-1)


@dataclass(frozen=True)
class Primitives:
    """A set of motion primitives, each a constant input held for a duration.

    Attributes
    ----------
    u : numpy.ndarray
        (P, 2) the input of each primitive ((v, omega) for the unicycle, (v_x, v_y) in the body
        frame at the fixed heading for the single integrator).
    duration : numpy.ndarray
        (P,) s.
    tau : numpy.ndarray
        (P, S) sample times along each primitive, s (the last one is its duration).
    local : numpy.ndarray
        (P, S, 3) the robot's pose at those times from the pose (0, 0, 0), m and rad.
    length : numpy.ndarray
        (P,) path length of the reference point, m.
    cost : numpy.ndarray
        (P,) search cost, m.
    holonomic : bool
        True: the heading never changes (single integrator).
    """

    u: np.ndarray
    duration: np.ndarray
    tau: np.ndarray
    local: np.ndarray
    length: np.ndarray
    cost: np.ndarray
    holonomic: bool


def _n_samples(travel: float, margin: float) -> int:
    return max(2, int(math.ceil(travel / (2.0 * margin))))


def unicycle_primitives(speed: float, omega_max: float, duration: float, turn_cost: float, margin: float,
                        reach: float, obstacle_speed: float = 0.0, slow: float = 0.5,
                        in_place: bool = True, reverse: bool = True, reverse_cost: float = 2.0) -> Primitives:
    """Arcs held for ``duration``: v = speed with omega in {-w, -w/2, 0, w/2, w}, v = +-slow speed with
    omega in {-w, 0, w} (reversing too); and turns in place (v = 0, omega = +-w for 45 degrees).

    Parameters
    ----------
    speed : float
        Top v of the arcs, m/s (within the unicycle's |v| <= u_max[0]).
    omega_max : float
        w, rad/s (the unicycle's u_max[1]).
    duration : float
        How long an arc's input is held, s.
    turn_cost : float
        Cost per radian of heading change, m/rad.
    margin : float
        Samples are spaced so that the robot's farthest point (``reach`` m from the reference
        point) and an obstacle at ``obstacle_speed`` move together at most 2 ``margin`` between two.
    reach : float
        The robot's largest vertex distance from its reference point, m.
    obstacle_speed : float
        Fastest obstacle, m/s.
    slow : float
        The slow arcs' v as a fraction of ``speed``.
    in_place : bool
        Add the turns in place.
    reverse : bool
        Add the reversing arcs (the heading CLF V_theta is zero with the goal straight behind as
        well as ahead, so a goal behind the robot on the path makes the CLF back up along it).
    reverse_cost : float
        Their cost factor.

    Returns
    -------
    Primitives
        cost = duration x speed (the metres the top speed would cover: time is what costs)
        + ``turn_cost`` |omega| duration.
    """
    u = [(speed, f * omega_max) for f in (-1.0, -0.5, 0.0, 0.5, 1.0)]
    u += [(slow * speed, f * omega_max) for f in (-1.0, 0.0, 1.0)]
    if reverse:
        u += [(-slow * speed, f * omega_max) for f in (-1.0, 0.0, 1.0)]
    dur = [duration] * len(u)
    if in_place:
        Ti = (math.pi / 4) / omega_max
        u += [(0.0, -omega_max), (0.0, omega_max)]
        dur += [Ti, Ti]
    u, dur = np.array(u), np.array(dur)
    travel = (np.abs(u[:, 0]) + reach * np.abs(u[:, 1]) + obstacle_speed) * dur
    S = _n_samples(float(travel.max()), margin)
    tau = dur[:, None] * (np.arange(1, S + 1) / S)[None, :]
    local = unicycle_poses(u[:, :1], u[:, 1:], tau)
    length = np.abs(u[:, 0]) * dur
    cost = (speed * dur + turn_cost * np.abs(u[:, 1]) * dur) * np.where(u[:, 0] < 0, reverse_cost, 1.0)
    return Primitives(u, dur, tau, local, length, cost, False)


def holonomic_primitives(speed: float, cell: float, margin: float, obstacle_speed: float = 0.0) -> Primitives:
    """The 8 moves of one grid cell (diagonals sqrt(2) cells) at ``speed`` m/s along the move, heading fixed.

    Returns
    -------
    Primitives
        u = the world-frame velocity (v_x, v_y) of each move (|v_x|, |v_y| <= speed).
    """
    d = np.array([(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)], dtype=float)
    length = np.hypot(d[:, 0], d[:, 1]) * cell
    dur = length / speed
    u = d * cell / dur[:, None]
    S = _n_samples(float(((speed * math.sqrt(2) + obstacle_speed) * dur).max()), margin)
    tau = dur[:, None] * (np.arange(1, S + 1) / S)[None, :]
    local = np.concatenate((u[:, None, :] * tau[:, :, None], np.zeros(tau.shape + (1,))), axis=2)
    return Primitives(u, dur, tau, local, length, length.copy(), True)


class Scene:
    """The robot polygon against the obstacles' predicted positions, vectorised over poses.

    Parameters
    ----------
    context : EscapeContext
    k0 : int
        The step that time 0 of :meth:`clearance_ok` refers to.
    """

    def __init__(self, context: EscapeContext, k0: int, buffers: dict | None = None,
                 extra: np.ndarray | None = None) -> None:
        self.ctx = context
        self.k0 = int(k0)
        self.buffers = {} if buffers is None else buffers  # gap -> the obstacles grown by it, prepared
        self.body = np.asarray(context.robot.vertices, dtype=float)  # (V, 2) body frame, m
        self.r_robot = float(np.max(np.hypot(self.body[:, 0], self.body[:, 1])))
        self.geoms = [o.to_shapely() for o in context.obstacles]
        self.centers, self.radii = [], []
        for o in context.obstacles:
            ring = np.asarray(o.outline(), dtype=float)
            c = 0.5 * (ring.min(axis=0) + ring.max(axis=0))
            self.centers.append(c)
            self.radii.append(float(np.max(np.hypot(*(ring - c).T))))
        self.centers = np.array(self.centers).reshape(-1, 2)
        self.radii = np.array(self.radii)
        self.track = np.asarray(context.obstacle_position, dtype=float)  # (K + 1, n_obs, 2)
        n_obs = len(self.geoms)
        self.extra = np.zeros(n_obs) if extra is None else np.asarray(extra, dtype=float).reshape(n_obs)

    def positions(self, t: np.ndarray) -> np.ndarray:
        """(N, n_obs, 2) obstacle reference points at times t (s after step k0), linear between steps."""
        s = self.k0 + np.asarray(t, dtype=float) / self.ctx.dt
        last = self.track.shape[0] - 1
        s = np.clip(s, 0.0, float(last))
        i0 = np.floor(s).astype(int)
        i1 = np.minimum(i0 + 1, last)
        f = (s - i0)[:, None, None]
        return self.track[i0] * (1.0 - f) + self.track[i1] * f

    def clearance_ok(self, poses: np.ndarray, t: np.ndarray, gap: np.ndarray | float,
                     frac: np.ndarray | float = 1.0) -> np.ndarray:
        """Whether the robot at each pose keeps more than ``gap`` from every obstacle at time t.

        Parameters
        ----------
        poses : numpy.ndarray
            (N, 3) robot poses, m and rad.
        t : numpy.ndarray
            (N,) times after step k0, s.
        gap : float or numpy.ndarray
            (N,) required gap, m.
        frac : float or numpy.ndarray
            (N,) how much of each obstacle's ``extra`` gap (m, the Scene's) is added to ``gap``.

        Returns
        -------
        numpy.ndarray
            (N,) bool.
        """
        N = poses.shape[0]
        ok = np.ones(N, dtype=bool)
        if N == 0 or not self.geoms:
            return ok
        gap = np.broadcast_to(np.asarray(gap, dtype=float), (N,))
        frac = np.broadcast_to(np.asarray(frac, dtype=float), (N,))
        pos = self.positions(t)  # (N, n_obs, 2)
        d = np.hypot(*(poses[:, None, :2] - pos - self.centers[None]).transpose(2, 0, 1))  # (N, n_obs)
        near = d <= self.r_robot + self.radii[None, :] + gap[:, None] + frac[:, None] * self.extra[None, :]
        if not near.any():
            return ok
        rows = np.flatnonzero(near.any(axis=1))
        d = directions(poses[rows, 2])
        c, s = d[:, 0], d[:, 1]
        bx, by = self.body[:, 0], self.body[:, 1]
        wx = poses[rows, 0:1] + c[:, None] * bx - s[:, None] * by  # (R, V)
        wy = poses[rows, 1:2] + s[:, None] * bx + c[:, None] * by
        for j, geom in enumerate(self.geoms):
            sel = np.flatnonzero(near[rows, j])
            if sel.size == 0:
                continue
            r = rows[sel]
            coords = np.stack((wx[sel] - pos[r, j, 0:1], wy[sel] - pos[r, j, 1:2]), axis=2)  # obstacle frame
            polys = shapely.polygons(coords)
            g = gap[r] + frac[r] * self.extra[j] if self.extra[j] else gap[r]
            common = float(g.max())
            same = g == common
            if same.any():  # one gap for most samples: an intersection test with the grown obstacle
                ok[r[same]] &= ~shapely.intersects(polys[same], self.grown_one(common, j))
            if not same.all():
                ok[r[~same]] &= shapely.distance(polys[~same], geom) > g[~same]
        return ok

    def grown(self, gap: float) -> list:
        """The obstacles (own frames) grown by ``gap`` metres, prepared; cached per gap.

        A robot polygon that does not intersect one keeps more than about ``gap`` from the
        obstacle (the round joins of the buffer are 16-gons: up to 0.2 % of ``gap`` less).
        """
        got = self.buffers.get(gap)
        if got is None:
            got = [shapely.buffer(g, gap, quad_segs=4) for g in self.geoms]
            for b in got:
                shapely.prepare(b)
            self.buffers[gap] = got
        return got

    def grown_one(self, gap: float, j: int):
        """Obstacle j (own frame) grown by ``gap`` metres, prepared; cached per (gap, j)."""
        key = (gap, j)
        got = self.buffers.get(key)
        if got is None:
            got = shapely.buffer(self.geoms[j], gap, quad_segs=4)
            shapely.prepare(got)
            self.buffers[key] = got
        return got

    def clearance(self, pose: np.ndarray) -> float:
        """Exact clearance of the robot at ``pose`` to the obstacles at time 0 (step k0), m."""
        if not self.geoms:
            return math.inf
        pos = self.positions(np.zeros(1))[0]
        c, s = cos_sin(pose[2])
        ring = np.column_stack((pose[0] + c * self.body[:, 0] - s * self.body[:, 1],
                                pose[1] + s * self.body[:, 0] + c * self.body[:, 1]))
        polys = shapely.polygons(ring[None] - pos[:, None, :])
        return float(np.min(shapely.distance(polys, np.array(self.geoms, dtype=object))))


def cost_to_go(scene: Scene, goal: np.ndarray, lo: np.ndarray, shape: tuple[int, int], cell: float,
               radius: float, unblock: list[np.ndarray]) -> np.ndarray:
    """8-connected Dijkstra distance to ``goal`` over the grid cells free for a disc of ``radius``.

    Blocked: within ``radius`` of an obstacle that does not move from step ``scene.k0`` on.
    Cells of ``unblock`` (points, m) are free regardless. Returns (nx, ny), inf where unreachable.
    """
    nx, ny = shape
    gx, gy = np.meshgrid(lo[0] + cell * np.arange(nx), lo[1] + cell * np.arange(ny), indexing="ij")
    pts = np.column_stack((gx.ravel(), gy.ravel()))
    free = np.ones(nx * ny, dtype=bool)
    track = scene.track[min(scene.k0, scene.track.shape[0] - 1):]
    for j, o in enumerate(scene.ctx.obstacles):
        if np.ptp(track[:, j, :], axis=0).max() > 1e-9:
            continue  # moving: only the edge check sees it
        h, _ = o.sdf(pts - track[0, j])
        free &= h > radius
    for q in unblock:
        i, k = _cell_of(q, lo, cell, shape)
        if i >= 0:
            free[i * ny + k] = True
    gi = int(np.clip(round((goal[0] - lo[0]) / cell), 0, nx - 1))
    gk = int(np.clip(round((goal[1] - lo[1]) / cell), 0, ny - 1))
    idx = np.arange(nx * ny).reshape(nx, ny)
    fr = free.reshape(nx, ny)
    src, dst, w = [], [], []
    for di, dk in ((1, 0), (0, 1), (1, 1), (1, -1)):
        a = idx[0:nx - di, max(0, -dk):ny - max(0, dk)]
        b = idx[di:nx, max(0, dk):ny - max(0, -dk)]
        m = fr.ravel()[a.ravel()] & fr.ravel()[b.ravel()]
        src.append(a.ravel()[m])
        dst.append(b.ravel()[m])
        w.append(np.full(int(m.sum()), cell * math.hypot(di, dk)))
    try:
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra
    except ImportError:  # no scipy: Euclidean distance
        return np.hypot(gx - goal[0], gy - goal[1])
    n = nx * ny
    graph = coo_matrix((np.concatenate(w), (np.concatenate(src), np.concatenate(dst))), shape=(n, n)).tocsr()
    dist = dijkstra(graph, directed=False, indices=gi * ny + gk)
    return np.asarray(dist).reshape(nx, ny)


def _cell_of(q: np.ndarray, lo: np.ndarray, cell: float, shape: tuple[int, int]) -> tuple[int, int]:
    i, k = int(round((q[0] - lo[0]) / cell)), int(round((q[1] - lo[1]) / cell))
    if 0 <= i < shape[0] and 0 <= k < shape[1]:
        return i, k
    return -1, -1


class LatticeSearch:
    """One anytime A* over motion primitives, from a pose at step ``k0`` to a goal position.

    :meth:`run` expands nodes until its ``stop`` callback says so, the goal is reached, or
    the frontier (or ``max_expansions``) runs out; called again, it continues where it stopped.
    The expansion order depends only on the inputs, so any split of the work into calls gives
    the same path.

    Parameters
    ----------
    scene : Scene
        Obstacles, their tracks and the robot polygon (time 0 = step ``scene.k0``).
    start : numpy.ndarray
        (3,) start pose, m and rad.
    goal : numpy.ndarray
        (2,) goal position, m.
    primitives : Primitives
    cell : float
        Closed-set cell and heuristic grid, m.
    headings : int
        Heading bins of the closed set (1 for a holonomic search).
    speed : float
        m/s; time along the plan = path length / speed (a turn in place: its duration).
    margin : float
        Required gap to every obstacle, m (ramped from half the start clearance over ``ramp`` m of path).
    goal_tolerance : float
        m.
    weight : float
        f = g + weight h.
    max_expansions : int
    pad : float
        The grid covers start, goal and the obstacles now plus this, m.
    radius : float
        The heuristic's disc, m.
    batch : int
        Nodes taken off the frontier and expanded together (one vectorised collision check).
    ramp : float
        Path length over which the required gap grows from half the start clearance to ``margin``, m.
    """

    def __init__(self, scene: Scene, start: np.ndarray, goal: np.ndarray, primitives: Primitives, cell: float,
                 headings: int, speed: float, margin: float, goal_tolerance: float, weight: float,
                 max_expansions: int, pad: float, radius: float, batch: int = 1, ramp: float = 1.0) -> None:
        self.scene, self.prims, self.batch, self.ramp = scene, primitives, int(batch), float(ramp)
        self.goal = np.asarray(goal[:2], dtype=float)
        self.cell, self.headings, self.speed = cell, headings, speed
        self.margin, self.tol, self.weight, self.max_expansions = margin, goal_tolerance, weight, max_expansions
        start = np.asarray(start, dtype=float)
        obs_now = scene.positions(np.zeros(1))[0] + scene.centers if scene.geoms else np.zeros((0, 2))
        pts = np.vstack((start[None, :2], self.goal[None], obs_now))
        self.lo = pts.min(axis=0) - pad
        hi = pts.max(axis=0) + pad
        self.shape = (int(math.ceil((hi[0] - self.lo[0]) / cell)) + 1, int(math.ceil((hi[1] - self.lo[1]) / cell)) + 1)
        self.h_grid = cost_to_go(scene, self.goal, self.lo, self.shape, cell, radius, [start[:2], self.goal])
        if not math.isfinite(self._h_cell(start[None])[0]):
            self.h_grid = None  # the grid cannot see the start: Euclidean only
        c0 = scene.clearance(start)
        self.gap0 = min(margin, 0.5 * max(c0, 0.0))
        # node arrays (python lists: appended one expansion at a time)
        self.pose = [start]
        self.g = [0.0]
        self.t = [0.0]
        self.parent = [-1]
        self.prim = [-1]
        self.closed: set = set()
        self.best: dict = {self._key(start): 0.0}
        self.heap = [(self.weight * self._h(start[None])[0], 0, 0)]
        self.counter = 1
        self.expanded = 0
        self.status = "running"  # "found", "failed"
        self.goal_node = -1
        self.goal_sample = -1

    def _h_cell(self, p: np.ndarray) -> np.ndarray:
        if self.h_grid is None:
            return np.zeros(p.shape[0])
        i = np.rint((p[:, 0] - self.lo[0]) / self.cell).astype(int)
        k = np.rint((p[:, 1] - self.lo[1]) / self.cell).astype(int)
        inside = (i >= 0) & (i < self.shape[0]) & (k >= 0) & (k < self.shape[1])
        out = np.full(p.shape[0], np.inf)
        out[inside] = self.h_grid[i[inside], k[inside]]
        return out

    def _h(self, p: np.ndarray) -> np.ndarray:
        eu = np.hypot(p[:, 0] - self.goal[0], p[:, 1] - self.goal[1])
        if self.h_grid is None:
            return eu
        return np.maximum(eu, self._h_cell(p) - self.cell * math.sqrt(2))

    def _key(self, pose: np.ndarray) -> tuple[int, int, int]:
        h = 0 if self.headings == 1 else int(round(pose[2] / (2 * math.pi / self.headings))) % self.headings
        return (int(math.floor(pose[0] / self.cell)), int(math.floor(pose[1] / self.cell)), h)

    def _keys(self, poses: np.ndarray) -> list:
        """:meth:`_key` of every pose of a (B, P, 3) array, as nested lists of tuples."""
        kx = np.floor(poses[..., 0] / self.cell).astype(int).tolist()
        ky = np.floor(poses[..., 1] / self.cell).astype(int).tolist()
        if self.headings == 1:
            kh = np.zeros(poses.shape[:-1], dtype=int).tolist()
        else:
            kh = (np.rint(poses[..., 2] / (2 * math.pi / self.headings)).astype(int) % self.headings).tolist()
        return [list(zip(a, b, c)) for a, b, c in zip(kx, ky, kh)]

    def _edges(self, pose: np.ndarray) -> np.ndarray:
        """(P, S, 3) world poses of every primitive's samples from ``pose``."""
        L = self.prims.local
        if self.prims.holonomic:
            out = L.copy()
            out[..., 0] += pose[0]
            out[..., 1] += pose[1]
            out[..., 2] = pose[2]
            return out
        c, s = cos_sin(pose[2])
        return np.stack((pose[0] + c * L[..., 0] - s * L[..., 1], pose[1] + s * L[..., 0] + c * L[..., 1],
                         pose[2] + L[..., 2]), axis=-1)

    def _times(self, t0: float) -> np.ndarray:
        return t0 + self.prims.tau

    def run(self, stop: Callable[[], bool]) -> str:
        """Expand until ``stop()`` is true (checked after each expansion), the goal or the end.

        Returns
        -------
        str
            ``"found"``, ``"failed"`` or ``"running"`` (call again to continue).
        """
        P = self.prims
        L = P.length[:, None] * (P.tau / P.duration[:, None])  # (P, S) length along each edge
        while self.status == "running":
            batch = []
            while self.heap and len(batch) < self.batch and self.expanded + len(batch) < self.max_expansions:
                _, _, n = heapq.heappop(self.heap)
                key = self._key(self.pose[n])
                if key not in self.closed:
                    self.closed.add(key)
                    batch.append(n)
            if not batch:
                self.status = "failed"
                break
            self.expanded += len(batch)
            B = len(batch)
            g = np.array([self.g[n] for n in batch])
            t = np.array([self.t[n] for n in batch])
            poses = np.stack([self._edges(self.pose[n]) for n in batch])  # (B, P, S, 3)
            times = t[:, None, None] + P.tau[None]
            along = g[:, None, None] + L[None]
            gap = np.minimum(self.margin, self.gap0 + along * (self.margin / self.ramp))  # full margin after ramp m of path
            frac = np.minimum(1.0, along / self.ramp)  # a moving obstacle's extra gap: ramped from 0
            ok = self.scene.clearance_ok(poses.reshape(-1, 3), times.ravel(), gap.ravel(),
                                         frac.ravel()).reshape(times.shape)
            # a primitive is usable only if all its samples are; it reaches the goal at a sample
            # within the tolerance that all samples before it (and it) are good
            good = ok.all(axis=2)  # (B, P)
            near = np.hypot(poses[..., 0] - self.goal[0], poses[..., 1] - self.goal[1]) <= self.tol
            hit = near & np.cumprod(ok, axis=2).astype(bool)
            if hit.any():
                bi, pi = np.nonzero(hit.any(axis=2))
                i = int(np.argmin(g[bi] + P.cost[pi]))  # the cheapest (first in order on a tie)
                b_, p = int(bi[i]), int(pi[i])
                self._add(batch[b_], p, poses[b_, p, -1], g[b_] + P.cost[p], t[b_] + P.duration[p])
                self.goal_node, self.goal_sample = len(self.pose) - 1, int(np.argmax(hit[b_, p]))
                self.status = "found"
                break
            ends = poses[:, :, -1, :]  # (B, P, 3)
            hs = self._h(ends.reshape(-1, 3)[:, :2]).reshape(B, P.cost.shape[0])
            keys = self._keys(ends)
            for b_, p in zip(*np.nonzero(good & np.isfinite(hs))):
                end = ends[b_, p]
                k = keys[b_][p]
                if k in self.closed:
                    continue
                gc = float(g[b_] + P.cost[p])
                if gc >= self.best.get(k, math.inf):
                    continue
                self.best[k] = gc
                self._add(batch[b_], int(p), end, gc, float(t[b_] + P.duration[p]))
                heapq.heappush(self.heap, (gc + self.weight * float(hs[b_, p]), self.counter, len(self.pose) - 1))
                self.counter += 1
            if stop():
                break
        return self.status

    def _add(self, parent: int, prim: int, pose: np.ndarray, g: float, t: float) -> None:
        self.pose.append(np.array(pose))
        self.g.append(float(g))
        self.t.append(float(t))
        self.parent.append(parent)
        self.prim.append(prim)

    def path(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The found path's samples from the start pose on.

        Returns
        -------
        poses : numpy.ndarray
            (Q, 3) m and rad.
        times : numpy.ndarray
            (Q,) s after step ``scene.k0``.
        speeds : numpy.ndarray
            (Q,) the reference point's speed on the edge that ends at each sample, m/s (the
            start: that of the first edge).
        """
        if self.status != "found":
            raise RuntimeError("no path: the search has not found the goal")
        chain = []
        n = self.goal_node
        while n > 0:
            chain.append(n)
            n = self.parent[n]
        P = self.prims
        poses, times, speeds = [self.pose[0][None]], [np.zeros(1)], []
        for i, n in enumerate(reversed(chain)):
            par, p = self.parent[n], self.prim[n]
            e = self._edges(self.pose[par])[p]
            tt = self._times(self.t[par])[p]
            if i == len(chain) - 1:
                e, tt = e[:self.goal_sample + 1], tt[:self.goal_sample + 1]
            poses.append(e)
            times.append(tt)
            speeds.append(np.full(len(tt), P.length[p] / P.duration[p]))
        speeds = np.concatenate(speeds) if speeds else np.zeros(0)
        speeds = np.concatenate((speeds[:1] if speeds.size else np.zeros(1), speeds))
        return np.vstack(poses), np.concatenate(times), speeds


class PlannerEscape(Escape):
    """Lattice A* over motion primitives, its path tracked by the CLF's goal (see the module docstring).

    Parameters
    ----------
    context : EscapeContext
    resolution : float
        Closed-set and heuristic cell, and the single integrator's move, m.
    margin : float or None
        Gap every path sample keeps to the obstacles' predicted positions, m (None: :data:`DEFAULTS`).
    speed : float or None
        Top speed of the plan, m/s (None: :data:`DEFAULTS`) (clipped to u_max[0] for the unicycle, to the smaller u_max for
        the single integrator).
    duration : float
        How long a unicycle arc's input is held, s.
    headings : int
        Heading bins of the unicycle's closed set.
    turn_cost : float
        Cost per radian of heading change, m/rad.
    weight : float
        Heuristic weight (f = g + weight h; 1 is A*).
    lookahead : float
        Path distance from the nearest path point to the point the CLF's goal points at, m.
    reach : float or None
        (None: :data:`DEFAULTS`.) The CLF's goal is ``reach`` times the plan's speed at the look-ahead point from the robot
        (at least ``lookahead``), s (2 s = 2 / gamma_d for the paper's gamma_d = 1: the CLF then
        drives at about the plan's speed).
    goal_tolerance : float
        A path ends within this of the goal, m.
    pad : float
        The heuristic grid covers start, goal and obstacles plus this, m.
    budget : float
        Search time per step on ``clock``, s (default inf: no clock cut, so runs are
        deterministic; a live panel may set one, see the module docstring).
    expansions : int
        Most node expansions per step (keeps runs deterministic; see the module docstring).
    max_expansions : int
        A search fails after this many expansions.
    clock : callable
        () -> seconds; injected for tests (default :func:`time.perf_counter`).
    check_every : float
        How often the cached path is re-checked against the predicted obstacles, s.
    max_deviation : float
        Replan when the robot is this far from the path, m.
    replan_every : float
        Least time between two searches started on a deadlock, a stall, a deviation or a failed search, s.
    stall_time, stall_distance : float
        Replan when the robot has moved less than ``stall_distance`` m in the last ``stall_time`` s
        (it may be stuck without the detector's deadlock: a body turn the CBF blocks).
    eager : bool
        Plan from the first step (True) or only after a detected deadlock (False).
    batch : int
        Frontier nodes expanded together (one vectorised collision check per batch).
    tracking : {"pursuit", "timed", "stanley"} or None
        How the CLF's goal follows the path (see the module docstring; None: :data:`DEFAULTS`).
    steer_gain : float
        The "stanley" tracking's gain on the lateral offset, 1/s.
    speed_gap : float
        Each obstacle's required gap is ``margin`` + ``speed_gap`` x its top speed (s; the extra part
        ramped in from 0 over ``ramp`` m of path, half of it in the re-check): the CBF's alpha h bound makes the robot give way to an obstacle closing faster
        than alpha times the clearance, so a path that passes a moving obstacle at ``margin``
        is one the robot is pushed off.
    first_expansions, first_budget : int, float
        ``expansions`` and ``budget`` of the very first search step (the robot is at rest and
        waits for that plan: a longer first step shortens the wait; one long step per run stays
        out of the p99 step time).
    sync_gain : float
        The "timed" tracking's gain on how far the plan's schedule is ahead of the robot (path
        metres), 1/s.
    ramp : float
        Path length over which the required gap grows from half the start clearance to ``margin``, m.

    Attributes
    ----------
    path : numpy.ndarray or None
        (Q, 2) the path the CLF follows, m (None: none; the CLF sees the true goal).
    plans, found, clock_cuts, search_steps : int
        Searches started, searches that found a path, steps the clock cut, steps that searched.
    """

    name = "planner"

    def __init__(self, context: EscapeContext, resolution: float = 0.25, margin: float | None = None,
                 speed: float | None = None,
                 duration: float = 0.4, headings: int = 16, turn_cost: float = 0.2, weight: float = 2.0,
                 lookahead: float = 0.6, reach: float | None = None, goal_tolerance: float = 0.25,
                 pad: float = 3.0, budget: float = math.inf, expansions: int = 20, max_expansions: int = 800,
                 clock: Callable[[], float] = time.perf_counter, check_every: float = 0.5,
                 max_deviation: float = 1.0, replan_every: float = 1.0, stall_time: float = 2.0,
                 stall_distance: float = 0.3, eager: bool = True, batch: int = 1, tracking: str | None = None,
                 steer_gain: float = 2.0, ramp: float = 3.0,
                 sync_gain: float = 1.0, speed_gap: float = 0.8,
                 first_expansions: int = 40, first_budget: float = math.inf) -> None:
        super().__init__(context)
        defaults = DEFAULTS["unicycle" if context.model.n >= 3 else "single_integrator"]
        margin = defaults["margin"] if margin is None else margin
        speed = defaults["speed"] if speed is None else speed
        reach = defaults["reach"] if reach is None else reach
        tracking = defaults["tracking"] if tracking is None else tracking
        self.resolution = _finite("resolution", resolution)
        self.margin = _finite("margin", margin)
        self.speed = _finite("speed", speed)
        self.duration = _finite("duration", duration)
        self.turn_cost = _finite("turn_cost", turn_cost, positive=False)
        if self.turn_cost < 0:
            raise ValueError(f"PlannerEscape: turn_cost must be >= 0, got {turn_cost!r}")
        self.weight = _finite("weight", weight)
        self.lookahead = _finite("lookahead", lookahead)
        self.reach = _finite("reach", reach)
        self.goal_tolerance = _finite("goal_tolerance", goal_tolerance)
        self.pad = _finite("pad", pad)
        self.budget = _finite("budget", budget, allow_inf=True)
        self.check_every = _finite("check_every", check_every)
        self.max_deviation = _finite("max_deviation", max_deviation)
        self.replan_every = _finite("replan_every", replan_every, positive=False)
        self.stall_time = _finite("stall_time", stall_time)
        self.stall_distance = _finite("stall_distance", stall_distance)
        self.steer_gain = _finite("steer_gain", steer_gain, positive=False)
        self.ramp = _finite("ramp", ramp)
        self.sync_gain = _finite("sync_gain", sync_gain, positive=False)
        self.speed_gap = _finite("speed_gap", speed_gap, positive=False)
        self.first_budget = _finite("first_budget", first_budget, allow_inf=True)
        if tracking not in ("stanley", "pursuit", "timed"):
            raise ValueError(f"PlannerEscape: tracking must be 'stanley', 'pursuit' or 'timed', got {tracking!r}")
        self.tracking = tracking
        for name, value in (("headings", headings), ("expansions", expansions), ("max_expansions", max_expansions),
                            ("batch", batch), ("first_expansions", first_expansions)):
            _finite(name, value)
            if int(value) != value:
                raise ValueError(f"PlannerEscape: {name} must be a whole number, got {value!r}")
        if not callable(clock):
            raise ValueError(f"PlannerEscape: clock must be a callable returning seconds, got {clock!r}")
        self.headings, self.expansions, self.max_expansions = int(headings), int(expansions), int(max_expansions)
        self.batch = int(batch)
        self.first_expansions = int(first_expansions)
        self.clock = clock
        self.eager = bool(eager)
        dt = context.dt
        self.check_steps = max(1, int(round(self.check_every / dt)))
        self.replan_steps = max(1, int(round(self.replan_every / dt)))
        self.stall_steps = max(1, int(round(self.stall_time / dt)))
        self.unicycle = context.model.n >= 3
        u_max = np.asarray(context.model.u_max, dtype=float)
        self.plan_speed = min(self.speed, float(u_max[0]))
        self.v_cap = float(u_max.min()) if context.model.n < 3 else float(u_max[0])
        self._buffers: dict = {}
        scene = Scene(context, 0, self._buffers)
        self.r_robot = scene.r_robot
        tr = np.asarray(context.obstacle_position, dtype=float)
        v_each = (np.max(np.hypot(*np.diff(tr, axis=0).transpose(2, 0, 1)), axis=0) / dt if tr.shape[0] > 1 and tr.shape[1]
                  else np.zeros(tr.shape[1] if tr.ndim == 3 else 0))
        v_obs = float(v_each.max()) if v_each.size else 0.0
        # each obstacle's required gap grows with its speed: margin + speed_gap x speed (the CBF's
        # alpha h bound pushes the robot away from an obstacle that closes faster than alpha h)
        self.extra = max(0.0, self.speed_gap) * v_each
        if self.unicycle:
            self.primitives = unicycle_primitives(self.plan_speed, float(u_max[1]), self.duration, self.turn_cost,
                                                  self.margin, self.r_robot, v_obs)
        else:
            self.plan_speed = min(self.speed, float(u_max.min()))
            self.primitives = holonomic_primitives(self.plan_speed, self.resolution, self.margin, v_obs)
        try:  # imported here, not in the first step (the import takes a few hundred ms)
            import scipy.sparse.csgraph  # noqa: F401
        except ImportError:
            pass
        h0, _ = context.robot.sdf(np.zeros((1, 2)))
        self.radius = max(0.0, -float(h0[0]))  # the reference point's distance to the robot's boundary
        self.search: LatticeSearch | None = None
        self.path: np.ndarray | None = None   # (Q, 2) path positions, m
        self.path_poses: np.ndarray | None = None  # (Q, 3)
        self.path_along: np.ndarray | None = None  # (Q,) path length from its start, m
        self.index = 0
        self.sched = (0, 0)  # (step, path sample): the robot was due at that sample at that step
        self.last_start = -10**9
        self.last_check = 0
        self.plans = 0          # searches started
        self.found = 0          # searches that found a path
        self.clock_cuts = 0     # steps whose search the clock (not the expansion limit) cut
        self.search_steps = 0   # steps that expanded nodes
        self._trail: list = []  # the robot's positions, one per step

    # -- search -----------------------------------------------------------------------------
    def start_search(self, k: int, x: np.ndarray) -> LatticeSearch:
        """A new :class:`LatticeSearch` from state x at step k (not yet run)."""
        pose = np.array((float(x[0]), float(x[1]), self.context.heading(x)))
        self.search = LatticeSearch(Scene(self.context, k, self._buffers, self.extra), pose, self.context.goal[:2], self.primitives,
                                    self.resolution, self.headings if self.unicycle else 1, self.plan_speed,
                                    self.margin, self.goal_tolerance, self.weight, self.max_expansions, self.pad,
                                    self.radius + self.margin, self.batch, self.ramp)
        self.last_start, self.plans = k, self.plans + 1
        return self.search

    def _continue(self, t0: float) -> None:
        search = self.search
        first = self.search_steps == 0  # step 0: the robot is at rest and waits for this plan anyway
        quota = search.expanded + (self.first_expansions if first else self.expansions)
        budget = self.first_budget if first else self.budget
        cut = [False]

        def stop() -> bool:
            if search.expanded >= quota:
                return True
            if self.clock() - t0 >= budget:
                cut[0] = True
                return True
            return False

        status = search.run(stop)
        self.search_steps += 1
        self.clock_cuts += cut[0] and status == "running"
        if status == "found":
            self._adopt(*search.path())
            self.sched = (search.scene.k0, 0)
            self.found += 1
            self.search = None
        elif status == "failed":
            self.search = None

    def _adopt(self, poses: np.ndarray, times: np.ndarray, speeds: np.ndarray) -> None:
        self.path_poses, self.path_times, self.path_speeds = poses, times, speeds
        self.path = poses[:, :2].copy()
        if np.hypot(*(poses[-1, :2] - self.context.goal[:2])) <= self.goal_tolerance:
            self.path[-1] = self.context.goal[:2]
        self.path_along = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(self.path, axis=0).T))))
        self.index = 0

    def _valid(self, k: int) -> bool:
        """Whether the rest of the path, re-timed from step k, keeps half the margin off the predicted obstacles."""
        rest = self.path_poses[self.index + 1:]
        t = self.path_times[self.index + 1:] - self.path_times[self.index]
        scene = Scene(self.context, k, self._buffers, self.extra)
        ok = bool(scene.clearance_ok(rest, t, 0.5 * self.margin, 0.5).all())
        if ok:
            self.sched = (k, self.index)  # the timing just checked: from this path sample now
        return ok

    # -- the escape interface ---------------------------------------------------------------
    def goal(self, k: int, x: np.ndarray, rows: CBFRows, deadlocked: bool) -> np.ndarray:
        t0 = self.clock()
        p = np.asarray(x[:2], dtype=float)
        self._trail.append(p)
        if self.path is not None:
            self._progress(p)
        if self.search is None:
            want = False
            due = k - self.last_start >= self.replan_steps
            if self.path is None:
                want = (self.eager and k == 0) or (deadlocked or self.eager and self.plans > 0) and due
            elif due and (deadlocked or self._stalled(k, p)
                          or float(np.hypot(*(self.path[self.index] - p))) > self.max_deviation):
                want = True
            elif k - self.last_check >= self.check_steps:
                self.last_check = k
                want = not self._valid(k)
            if want:
                self.start_search(k, x)
        if self.search is not None:
            self._continue(t0)
            if self.path is not None:
                self._progress(p)
            elif self.search is not None and self.plans == 1:
                return np.concatenate((p, self.context.goal[2:]))  # the first plan: hold still until it is done
        return self._target(x, p, k)

    def _stalled(self, k: int, p: np.ndarray) -> bool:
        """Whether the robot moved less than ``stall_distance`` over the last ``stall_time`` (and is not at the goal)."""
        n = self.stall_steps
        if len(self._trail) <= n or k - self.last_start < n:
            return False
        moved = float(np.hypot(*(p - self._trail[-1 - n])))
        return moved < self.stall_distance and float(np.hypot(*(p - self.context.goal[:2]))) > 2 * self.goal_tolerance

    def _progress(self, p: np.ndarray) -> None:
        d = np.hypot(self.path[self.index:, 0] - p[0], self.path[self.index:, 1] - p[1])
        self.index += int(np.argmin(d))

    def _target(self, x: np.ndarray, p: np.ndarray, k: int = 0) -> np.ndarray:
        ctx = self.context
        if self.path is None:
            return ctx.goal
        along = self.path_along
        j = int(np.searchsorted(along, along[self.index] + self.lookahead, side="left"))
        if j >= len(self.path) - 1:
            return ctx.goal
        ahead = self.path[j] - p
        dist = float(np.hypot(*ahead))
        if dist < 1e-9:
            return ctx.goal
        speed = abs(float(self.path_speeds[j]))
        if self.tracking == "timed":
            # keep to the plan's timing (the one its collision check used): the speed the CLF is
            # asked for is the plan's, plus sync_gain x how far the schedule is ahead of the robot
            k_ref, i_ref = self.sched
            tp = float(self.path_times[i_ref]) + (k - k_ref) * ctx.dt
            s_sched = float(np.interp(tp, self.path_times, along))
            speed = min(max(speed + self.sync_gain * (s_sched - float(along[self.index])), 0.0), self.v_cap)
        reach = min(max(self.reach * speed, self.lookahead), float(np.hypot(*(ctx.goal[:2] - p))))
        if self.tracking in ("pursuit", "timed"):
            return np.concatenate((p + reach * ahead / dist, ctx.goal[2:]))
        # path-heading tracking: the direction of motion along the path at j, turned toward the path
        # by the lateral offset from the nearest path point (the Stanley steering law)
        psi = self._direction(j)
        i = self.index
        ti = self._direction(i)
        q = self.path[i]
        ct, st = cos_sin(ti)
        e = ct * (p[1] - q[1]) - st * (p[0] - q[0])  # > 0: the robot is left of the path
        phi = psi - math.atan2(self.steer_gain * e, speed + 0.5)
        return np.concatenate((p + reach * np.array(cos_sin(phi)), ctx.goal[2:]))

    def _direction(self, j: int) -> float:
        """Direction of motion along the path at sample j (its heading where the path turns in place), rad."""
        a, b = self.path[max(j - 1, 0)], self.path[min(j + 1, len(self.path) - 1)]
        d = b - a
        if float(np.hypot(*d)) < 1e-6:
            return float(self.path_poses[j, 2])
        return math.atan2(d[1], d[0])
