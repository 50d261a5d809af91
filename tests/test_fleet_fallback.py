"""What a fleet robot does when its QP has no solution: a verified backup input, not a brake against a moving obstacle.

Two scenes written by hand, independently of the project (``tests/data/plaza.toml``,
``tests/data/corridor.toml``), and the situation that made the plaza collide: the unicycle 'bar'
(a 2 m x 0.4 m bar) hit side-on by the cart, where no input in the box meets the cart's row.
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from cbf_lab.barriers.cbf import CBFRows
from cbf_lab.controller import phase1_margin
from cbf_lab.errors import ArgumentError
from cbf_lab.fleet import load_fleet, simulate_fleet
from cbf_lab.fleet.agent import Agent, pair_scale
from cbf_lab.fleet.simulate import fleet_params
from tolerances import CROSS_PATH_ATOL

pytestmark = pytest.mark.numbers

DATA = Path(__file__).parent / "data"
# 'bar' at the step where its QP first had no solution in the plaza with braking (t = 8.9 s): its
# pose (x, y, theta), an input to the test, read from that run.
BAR_POSE = np.array([-1.2150329, 3.96287038, 2.50039165])
BAR_STEP = 89


@pytest.mark.parametrize("scene", ["plaza", "corridor"])
def test_the_hand_written_scenes_have_no_collision_in_the_default_mode_and_every_robot_arrives(scene):
    rec = simulate_fleet(load_fleet(DATA / f"{scene}.toml"))
    assert not rec.collided.any(), [c.message for c in rec.collisions if c is not None]
    assert rec.rates()["arrival"] == 1.0
    if scene == "plaza":  # the step that braked before now takes a verified backup input
        assert np.count_nonzero(rec.infeasible == 2) >= 1
        assert np.count_nonzero(rec.infeasible == 1) == 0


def test_braking_instead_lets_the_cart_drive_into_the_bar():
    rec = simulate_fleet(load_fleet(DATA / "plaza.toml"), fallback="brake")
    names = [rec.names[r] for r in np.flatnonzero(rec.collided)]
    assert names == ["bar"]
    assert np.count_nonzero(rec.infeasible == 2) == 0 and np.count_nonzero(rec.infeasible == 1) > 0


def _bar_agent(fallback):
    fleet = load_fleet(DATA / "plaza.toml")
    robot = next(r for r in fleet.robots if r.name == "bar")
    params = fleet_params(fleet)["unicycle"]
    n = BAR_STEP + 20
    tracks = [o.trajectory(n, params.dt) for o in fleet.obstacles]
    pos = np.stack([p for p, _ in tracks], axis=1)
    vel = np.stack([v for _, v in tracks], axis=1)
    return Agent(robot, params, "exact", fleet.obstacles, None, (pos, vel), fallback), pos, vel


def test_side_on_no_input_meets_the_cart_row_and_the_backup_is_verified_clear():
    agent, pos, vel = _bar_agent("backup")
    x = BAR_POSE.copy()
    rows = agent.obstacle_rows(x, pos[BAR_STEP], vel[BAR_STEP])
    # the cause: some cart row cannot be met by any input in the box (the cart's corner beside the
    # middle of the bar's long side: v does not move the side, omega barely does)
    A = -rows.Lgh
    b = rows.Lfh + rows.dh_dt + agent.params.alpha * rows.h
    assert phase1_margin(A, b, agent.model.u_min_array, agent.model.u_max_array) < 0
    cart = rows.obstacle == 1
    worst = np.argmin(b + np.abs(rows.Lgh) @ agent.model.u_max_array)  # best any input can do per row
    assert cart[worst] and abs(rows.Lgh[worst, 0]) < 1e-9 and rows.dh_dt[worst] < -agent.params.alpha * rows.h[worst]
    u, code = agent.solve(x, np.array([-6.0, -0.3]), rows, BAR_STEP)
    assert code == 2 and np.all(np.abs(u) <= agent.model.u_max_array)
    assert agent.backup.clearances(BAR_STEP, x, u[None])[0] >= 0.0
    assert agent.backup.clearances(BAR_STEP, x, np.zeros((1, 2)))[0] < 0.0  # braking is hit within the horizon
    brake, _, _ = _bar_agent("brake")
    u0, code0 = brake.solve(x, np.array([-6.0, -0.3]), rows, BAR_STEP)
    assert code0 == 1 and not u0.any() and brake.backup is None


def _rows(rng, n_obs, n_rows, m=2):
    return CBFRows(rng.uniform(0.05, 1.0, n_rows), rng.uniform(-0.1, 0.1, n_rows), rng.normal(size=(n_rows, m)),
                   rng.uniform(-0.5, 0.0, n_rows), np.concatenate((np.zeros(2, dtype=int),
                                                                    np.full(n_rows - 2, n_obs))))


def test_the_scaled_inputs_are_the_largest_no_worse_than_braking_on_the_pairwise_rows():
    rng = np.random.default_rng(3)
    alpha = 1.0
    for _ in range(20):
        rows = _rows(rng, 1, 8)
        U = rng.uniform(-2.0, 2.0, (9, 2))
        s = pair_scale(rows, 1, U, alpha)
        pair = rows.obstacle >= 1
        c = rows.Lfh[pair] + rows.dh_dt[pair] + alpha * rows.h[pair]
        v0 = max(0.0, -c.min())

        def worst(scale):
            return np.maximum(0.0, -(c[None] + (scale[:, None] * U) @ rows.Lgh[pair].T)).max(axis=1)

        assert np.all((s >= 0) & (s <= 1))
        assert np.all(worst(s) <= v0 + CROSS_PATH_ATOL)
        short = s < 1
        assert np.all(worst(np.minimum(s + 1e-6, 1.0))[short] > v0)  # s is the largest such fraction
    none = CBFRows(np.ones(2), np.zeros(2), np.ones((2, 2)), np.zeros(2), np.zeros(2, dtype=int))
    assert np.array_equal(pair_scale(none, 1, np.ones((3, 2)), alpha), np.ones(3))


def test_a_bad_fallback_is_a_one_line_error():
    fleet = load_fleet(DATA / "corridor.toml")
    with pytest.raises(ArgumentError, match="fallback"):
        simulate_fleet(fleet, fallback="pray")


def test_the_noncooperative_modes_keep_braking():
    rec = simulate_fleet(load_fleet(DATA / "plaza.toml"), mode="exact-noncooperative")
    assert np.count_nonzero(rec.infeasible == 1) > 0 and np.count_nonzero(rec.infeasible == 2) == 0


def test_a_faster_cart_needs_a_backup_that_drives_then_brakes():
    # at 0.6 m/s the cart meets the bar standing north of the pillar: reversing for the whole 1.5 s
    # horizon runs into the pillar, so only a policy held for a few steps and then braking is verified
    fleet = load_fleet(DATA / "plaza.toml")
    obstacles = list(fleet.obstacles)
    obstacles[1] = dataclasses.replace(obstacles[1], velocity=np.array([0.6, 0.0]))
    fast = dataclasses.replace(fleet, obstacles=tuple(obstacles))
    rec = simulate_fleet(fast)
    assert not rec.collided.any(), [c.message for c in rec.collisions if c is not None]
    assert np.count_nonzero(rec.infeasible == 2) >= 1
    braked = simulate_fleet(fast, fallback="brake")
    assert [braked.names[r] for r in np.flatnonzero(braked.collided)] == ["bar"]
