"""The fleet's closed loop: a scene + parameters + a mode -> :class:`~cbf_lab.fleet.record.FleetRecord`.

Per step k (t_k = k dt), for the whole fleet at once:

1. the neighbour pairs within the sensing radius (:func:`cbf_lab.fleet.neighbours.neighbour_pairs`);
2. the pairwise rows of the mode, all pairs in one vectorised pass (:mod:`cbf_lab.fleet.pairwise`),
   pruned (:func:`cbf_lab.fleet.share.prune`) and shared out (:func:`cbf_lab.fleet.share.shares`);
3. the goals the CLFs see (the right-hand rule and the stall escape, :mod:`cbf_lab.fleet.rules`, or the true goals);
4. each robot's QP: its obstacle rows + its share of the pairwise rows (or the one joint QP of
   the centralized mode); a robot whose QP has no solution applies a verified backup input (the
   reciprocal modes, :meth:`cbf_lab.fleet.agent.Agent.fallback`) or brakes, and the step is counted;
5. every robot advances with its input held over the step (its parameter set's integrator).

The run ends when every robot's reference point is within its arrival tolerance at once, or
at the horizon. Arrived robots keep running their QP (they hold their goal and still give way).

Controller time per agent-step is CPU time of the thread (``time.thread_time``, steadier than
the wall clock on a loaded machine): the robot's own rows and QP, plus an equal share of the
step's fleet-wide work (steps 1-3). The loop is deterministic: the same scene, parameters and
mode give the same record bit for bit (step times aside).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from cbf_lab.barriers.cbf import concatenate
from cbf_lab.errors import ArgumentError
from cbf_lab.fleet.agent import FALLBACKS, Agent
from cbf_lab.fleet.bodies import pad_bodies, place
from cbf_lab.fleet.centralized import solve_joint
from cbf_lab.fleet.modes import Mode, mode_of
from cbf_lab.fleet.neighbours import neighbour_pairs
from cbf_lab.fleet.pairwise import PairTerms, disc_terms, exact_terms, sampled_terms
from cbf_lab.fleet.record import FleetRecord
from cbf_lab.fleet.rules import RESOLVERS, Resolver
from cbf_lab.fleet.scene import Fleet
from cbf_lab.fleet.share import ROW_BAND, prune, shares
from cbf_lab.params import Params, load_params

__all__ = ["simulate_fleet", "fleet_params", "SENSING_RADIUS", "MAX_SENSING_RADIUS"]

#: The default sensing radius, metres (on the circumscribed discs' gap).
SENSING_RADIUS = 5.0
#: The largest sensing radius accepted, metres.
MAX_SENSING_RADIUS = 6.0


def fleet_params(fleet: Fleet, params: Params | dict[str, Params] | str | None = None) -> dict[str, Params]:
    """The parameter set of each dynamics in the fleet, with the fleet's horizon.

    Parameters
    ----------
    fleet : Fleet
    params : Params, dict, str or None
        None or a name: the shipped set (``"paper"`` by default) for each robot's dynamics; a
        :class:`Params`: that set for every robot (its ``dynamics`` must be None or match); a dict
        from dynamics to Params.

    Returns
    -------
    dict
        dynamics -> Params, each with ``t_max`` = the fleet's.

    Raises
    ------
    ArgumentError
        A set made for other dynamics, or sets with different time steps.
    """
    dyns = sorted({r.dynamics for r in fleet.robots})
    if params is None or isinstance(params, str):
        sets = {d: load_params(params or "paper", d) for d in dyns}
    elif isinstance(params, Params):
        for d in dyns:
            if params.dynamics not in (None, d):
                raise ArgumentError("simulate_fleet()", "params", params.label,
                                    f"was read for {params.dynamics!r} robots; the fleet has {d!r} robots; pass a dict "
                                    "{dynamics: Params} or None for the paper's set of each")
        sets = {d: params for d in dyns}
    elif isinstance(params, dict):
        missing = [d for d in dyns if d not in params]
        if missing:
            raise ArgumentError("simulate_fleet()", "params", sorted(params),
                                f"has no parameter set for the fleet's {missing[0]!r} robots")
        sets = {d: params[d] for d in dyns}
    else:
        raise ArgumentError("simulate_fleet()", "params", type(params).__name__,
                            "must be None, a set's name, a Params or a dict {dynamics: Params}")
    dts = {p.dt for p in sets.values()}
    if len(dts) > 1:
        raise ArgumentError("simulate_fleet()", "params", sorted(dts), "the sets have different time steps dt; "
                                                                       "one fleet steps with one dt")
    return {d: dataclasses.replace(p, t_max=fleet.t_max) for d, p in sets.items()}


def _check_options(sensing: float, resolve: str, fallback: str = "backup") -> None:
    if isinstance(sensing, bool) or not isinstance(sensing, (int, float)) or not math.isfinite(sensing) \
            or not 0 < sensing <= MAX_SENSING_RADIUS:
        raise ArgumentError("simulate_fleet()", "sensing", sensing,
                            f"must be a number in (0, {MAX_SENSING_RADIUS:g}] metres")
    if resolve not in RESOLVERS:
        raise ArgumentError("simulate_fleet()", "resolve", resolve, f"use one of {', '.join(RESOLVERS)}")
    if fallback not in FALLBACKS:
        raise ArgumentError("simulate_fleet()", "fallback", fallback, f"use one of {', '.join(FALLBACKS)}")


def _pair_terms(mode: Mode, world_parts, world_points, valid, poses, radii, i, j, parts_valid) -> PairTerms:
    if mode.rows == "disc":
        return disc_terms(poses[:, :2], radii, i, j)
    if mode.rows == "sampled":
        return sampled_terms(world_parts, world_points, valid, poses, i, j)
    return exact_terms(world_parts, world_points, valid, poses, i, j, parts_valid)


def simulate_fleet(fleet: Fleet, params: Params | dict[str, Params] | str | None = None, mode: str | None = None, *,
                   sensing: float = SENSING_RADIUS, resolve: str = "rhr", band: float = ROW_BAND,
                   solver: str | None = None, fallback: str = "backup") -> FleetRecord:
    """Run a fleet scene in closed loop (see the module docstring).

    Parameters
    ----------
    fleet : Fleet
        From :func:`cbf_lab.fleet.load_fleet` or a generator of :mod:`cbf_lab.fleet.generators`.
    params : Params, dict, str or None
        See :func:`fleet_params`; default the paper's set for each robot's dynamics.
    mode : str or None
        One of :data:`cbf_lab.fleet.modes.MODES`; default ``"exact-reciprocal"``.
    sensing : float
        Sensing radius on the circumscribed discs' gap, metres (<= 6).
    resolve : {"rhr", "none"}
        Deadlock resolution: the right-hand rule on the CLF's goal, or none.
    band : float
        Pairwise rows more than this above their pair's smallest h are dropped, metres.
    solver : str or None
        QP backend of every robot (default the parameter set's; the centralized mode uses daqp).
    fallback : {"backup", "brake"}
        What a robot whose QP has no solution does in the reciprocal modes: a verified backup
        input (:meth:`cbf_lab.fleet.agent.Agent.fallback`; it brakes when none is verified or the
        scene has no obstacles), or brake (u = 0). The non-cooperative modes always brake: their
        brake does not meet the pairwise rows either, and the backup does not check the other
        robots (measured: it changed the doorway runs of the stored study for the worse).

    Returns
    -------
    FleetRecord
    """
    m = mode_of(mode)
    _check_options(sensing, resolve, fallback)
    sets = fleet_params(fleet, params)
    robots = fleet.robots
    N = len(robots)
    dt = next(iter(sets.values())).dt
    n_steps = int(round(fleet.t_max / dt))
    alpha = {p.alpha for p in sets.values()}
    alpha_joint = min(alpha)
    # Obstacle tracks (eq. 3) over the horizon.
    n_obs = len(fleet.obstacles)
    if n_obs:
        tracks = [o.trajectory(n_steps, dt) for o in fleet.obstacles]
        obs_pos = np.stack([p for p, _ in tracks], axis=1)
        obs_vel = np.stack([v for _, v in tracks], axis=1)
    else:
        obs_pos = obs_vel = np.zeros((n_steps + 1, 0, 2))
    # The backup only where braking is what it improves on: in the reciprocal modes braking meets every
    # pairwise half, and so does the scaled backup; a non-cooperative robot's brake meets neither (kept).
    own_fallback = fallback if m.sharing == "reciprocal" else "brake"
    agents = [Agent(r, sets[r.dynamics], m.rows, fleet.obstacles, solver, (obs_pos, obs_vel), own_fallback)
              for r in robots]
    bodies = [r.body for r in robots]
    if m.rows == "sampled":
        points = [r.body.shape().sample_boundary(sets[r.dynamics].M, sets[r.dynamics].sampling) for r in robots]
    else:
        points = [b.points() for b in bodies]
    pad = pad_bodies(bodies, points)
    valid = pad.point_valid
    radii = np.array([b.radius for b in bodies])
    guard = np.array([a.guard for a in agents])
    goals = np.array([r.goal for r in robots])
    tol = np.array([a.params.arrival_tolerance for a in agents])
    integrators = [a.params.integrator for a in agents]

    poses = np.empty((n_steps + 1, N, 3))
    poses[0] = np.array([r.start for r in robots])
    controls = np.zeros((n_steps, N, 2))
    cpu = np.zeros((n_steps, N))
    unsolved = np.zeros((n_steps, N), dtype=np.int8)
    neighbours = np.zeros((n_steps, N), dtype=np.int16)
    states = [a.state(poses[0, r]) for r, a in enumerate(agents)]
    velocities = np.zeros((N, 3))
    clock = time.thread_time
    resolver = Resolver(N, dt, tol, resolve)
    K = n_steps
    for k in range(n_steps):
        t0 = clock()
        pose = poses[k]
        pos = pose[:, :2]
        i, j, gap = neighbour_pairs(pos, radii, sensing)
        np.add.at(neighbours[k], i, 1)
        np.add.at(neighbours[k], j, 1)
        if len(i):
            world_parts = place(pad.parts, pose) if m.rows != "disc" else None
            world_points = place(pad.points, pose) if m.rows != "disc" else None
            terms = prune(_pair_terms(m, world_parts, world_points, valid, pose, radii, i, j, pad.parts_valid), len(i),
                          band)
        else:
            terms = disc_terms(pos, radii, i, j)
        seen = resolver.goals(k, pos, velocities, goals, i, j, gap)
        if m.sharing == "centralized":
            obstacle_rows = [a.obstacle_rows(states[r], obs_pos[k], obs_vel[k]) for r, a in enumerate(agents)]
            U, ok = solve_joint(agents, states, seen, obstacle_rows, terms, guard, alpha_joint)
            controls[k] = U
            if not ok:
                unsolved[k] = 1
            cpu[k] = (clock() - t0) / N
        else:
            share = shares(terms, N, m.sharing, velocities, guard, own_field_only=(m.rows == "sampled"
                                                                                   and m.sharing == "noncooperative"))
            common = (clock() - t0) / N
            for r, a in enumerate(agents):
                t1 = clock()
                x = states[r]
                rows = share.rows(r, a.model, x, n_obs)
                own = a.obstacle_rows(x, obs_pos[k], obs_vel[k])
                if own is not None:
                    rows = concatenate([own, rows])
                u, code = a.solve(x, seen[r], rows, k)
                controls[k, r, :len(u)] = u
                unsolved[k, r] = code
                cpu[k, r] = clock() - t1 + common
        for r, a in enumerate(agents):
            states[r] = a.model.step(states[r], controls[k, r, :a.model.m], dt, integrators[r])
            poses[k + 1, r, :2] = states[r][:2]
            poses[k + 1, r, 2] = states[r][2] if a.model.n == 3 else robots[r].start[2]
        velocities = (poses[k + 1] - poses[k]) / dt
        gaps = np.hypot(*(poses[k + 1, :, :2] - goals).T)
        if np.all(gaps <= tol):
            K = k + 1
            break
    return FleetRecord.from_run(fleet, m.name, sets, sensing, resolve, dt, poses[:K + 1], controls[:K], cpu[:K],
                                unsolved[:K], neighbours[:K], obs_pos[:K + 1], tol)
