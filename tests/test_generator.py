"""Random scenarios (cbf_lab.study.generator): deterministic, valid, varied; and the study's seed set."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from cbf_lab.geometry.clearance import clearance
from cbf_lab.errors import ScenarioError
from cbf_lab.study.generator import (
    GOAL,
    HORIZON,
    SEED_SET,
    load_seed_set,
    random_scenario,
    scenario_mapping,
    scenario_toml,
)
from cbf_lab.scenario import Scenario, load_scenario
from cbf_lab.geometry.shapes import Circle, Polygon

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

PAPER_L = np.array([[0.0, 0.0], [1.5, 0.0], [1.5, 0.8], [0.8, 0.8], [0.8, 1.5], [0.0, 1.5]])
PAIRS = load_seed_set()


def same_scenario(a: Scenario, b: Scenario) -> bool:
    if (a.name, a.dynamics, a.start_heading, len(a.obstacles)) != (b.name, b.dynamics, b.start_heading, len(b.obstacles)):
        return False
    if not all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("robot_vertices", "start", "goal")):
        return False
    for oa, ob in zip(a.obstacles, b.obstacles):
        if type(oa.shape) is not type(ob.shape) or oa.name != ob.name:
            return False
        if not (np.array_equal(oa.position, ob.position) and np.array_equal(oa.velocity, ob.velocity)
                and np.array_equal(oa.shape.outline(), ob.shape.outline())):
            return False
    return True


# ------------------------------------------------------------ determinism
@pytest.mark.parametrize("dynamics", ["single_integrator", "unicycle"])
def test_same_seed_same_scenario(dynamics):
    for seed in (0, 7, 123456):
        assert scenario_mapping(seed, dynamics) == scenario_mapping(np.int64(seed), dynamics)
        assert same_scenario(random_scenario(seed, dynamics), random_scenario(seed, dynamics))


def test_different_seeds_differ_and_dynamics_only_changes_the_model():
    a, b = scenario_mapping(1, "unicycle"), scenario_mapping(2, "unicycle")
    assert a["obstacles"] != b["obstacles"]
    si = scenario_mapping(1, "single_integrator")
    assert si["obstacles"] == a["obstacles"] and si["dynamics"] == "single_integrator"


def test_toml_text_rebuilds_the_scenario(tmp_path):
    for seed, dynamics in PAIRS[:6]:
        path = tmp_path / f"s{seed}.toml"
        path.write_text(scenario_toml(seed, dynamics))
        assert same_scenario(load_scenario(path), random_scenario(seed, dynamics))


# ------------------------------------------------------------ validity
def test_every_scenario_of_the_seed_set_is_valid():
    robot0 = Polygon(PAPER_L)
    goal_region = shapely.Polygon(PAPER_L - PAPER_L.mean(axis=0) + np.array(GOAL[:2]))
    for seed, dynamics in PAIRS:
        s = random_scenario(seed, dynamics)
        assert s.dynamics == dynamics and s.name == f"random_{seed:04d}_{dynamics}"
        np.testing.assert_allclose(s.start, PAPER_L.mean(axis=0), atol=1e-15)  # the paper's start pose
        assert s.start_heading == 0.0
        np.testing.assert_array_equal(s.goal, GOAL)
        np.testing.assert_allclose(s.robot_vertices + s.start, PAPER_L, atol=1e-15)
        assert len(s.robot_parts) == 2
        assert 2 <= len(s.obstacles) <= 4
        for obs in s.obstacles:
            placed = obs.shape.transformed(obs.position, 0.0)
            assert clearance(robot0, placed) >= 0.5 - 1e-9, (seed, obs.name)  # apart from the robot at t = 0
            speed = float(np.hypot(*obs.velocity))
            if obs.is_static:
                assert shapely.distance(placed.to_shapely(), goal_region) >= 0.5 - 1e-9
            else:
                assert 0.5 - 2e-3 <= speed <= 0.7 + 2e-3, (seed, obs.name, speed)  # rounded to 1 mm/s
                end = obs.shape.transformed(obs.position + HORIZON * obs.velocity, 0.0)
                swept = shapely.convex_hull(shapely.union(placed.to_shapely(), end.to_shapely()))
                assert shapely.distance(swept, goal_region) >= 0.5 - 2e-3, (seed, obs.name)


def test_obstacles_are_placed_in_the_way():
    """Every static obstacle, and every moving one at some time, is within 2.5 m of the start-goal line."""
    start, goal = PAPER_L.mean(axis=0), np.array(GOAL[:2])
    line = shapely.LineString([start, goal])
    for seed, dynamics in PAIRS:
        for obs in random_scenario(seed, dynamics).obstacles:
            path = shapely.LineString([obs.position, obs.position + HORIZON * obs.velocity]) if not obs.is_static \
                else shapely.Point(obs.position)
            assert shapely.distance(path, line) <= 2.5, (seed, obs.name)


def test_variety_over_the_seed_set():
    kinds, counts, moving, turned = set(), set(), [], 0
    for seed, dynamics in PAIRS:
        data = scenario_mapping(seed, dynamics)
        counts.add(len(data["obstacles"]))
        for obs in data["obstacles"]:
            kinds.add(obs["shape"])
            moving.append(any(obs["velocity"]))
            turned += obs["shape"] == "polygon"
    assert counts == {2, 3, 4}
    assert kinds == {"circle", "rectangle", "polygon"}  # polygon: a turned rectangle
    assert 0.4 <= np.mean(moving) <= 0.9 and turned > 5
    radii = [o.shape.radius for s, d in PAIRS for o in random_scenario(s, d).obstacles if isinstance(o.shape, Circle)]
    assert min(radii) >= 0.4 and max(radii) <= 1.0 and np.ptp(radii) > 0.3


# ------------------------------------------------------------ errors
@pytest.mark.parametrize("seed", [1.0, "3", None, True, [1]])
def test_bad_seed_type(seed):
    with pytest.raises(TypeError, match="seed must be a non-negative integer"):
        random_scenario(seed, "unicycle")


def test_negative_seed_and_unknown_dynamics():
    with pytest.raises(ValueError, match="non-negative"):
        random_scenario(-1, "unicycle")
    with pytest.raises(ValueError, match="unknown dynamics 'car'"):
        random_scenario(1, "car")


# ------------------------------------------------------------ the seed set
def test_seed_set_file():
    assert SEED_SET.is_file() and SEED_SET.parent.name == "study"
    assert len(PAIRS) >= 50
    by_model = {d: [s for s, dd in PAIRS if dd == d] for d in ("single_integrator", "unicycle")}
    assert len(by_model["single_integrator"]) == len(by_model["unicycle"]) == len(PAIRS) // 2
    assert PAIRS == sorted(PAIRS)


@pytest.mark.parametrize("text, match", [
    ("unicycle = [1, 1]", "seed listed twice"),
    ("car = [1]", "unknown key"),
    ("unicycle = [1.5]", "non-negative integer"),
    ("unicycle = [-2]", "non-negative integer"),
    ("unicycle = 3", "must be a list"),
    ("name = 'x'", "no seeds"),
    ("unicycle = [", "not valid TOML"),
])
def test_bad_seed_set_files(tmp_path, text, match):
    path = tmp_path / "seeds.toml"
    path.write_text(text + "\n")
    with pytest.raises(ScenarioError, match=match):
        load_seed_set(path)
    with pytest.raises(ScenarioError, match="not found"):
        load_seed_set(tmp_path / "missing.toml")


def test_speeds_like_the_papers():
    speeds = [math.hypot(*o.velocity) for s, d in PAIRS for o in random_scenario(s, d).obstacles if not o.is_static]
    assert len(speeds) > 40 and np.ptp(speeds) > 0.15
