"""Bad input, class 3: consistency between keys.

``[robot].parts`` must make up ``[robot].vertices`` (else the CBF protects a phantom robot), a
parameter set read for the other dynamics is refused, ``[goal].heading`` is refused as unused, a
goal inside an obstacle (static, or at the end of the horizon) is refused and one a moving
obstacle covers at the start is warned about; per-edge sampling of a circle and the union body
model without parts are refused with the key. Each case asserts the exception (or warning) type
and that the message names the key and the value; the CLI cases exit 2 with one line and no
traceback.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from cbf_lab.errors import ScenarioError, ScenarioWarning
from cbf_lab.params import SCENARIOS_DIR, load_params
from cbf_lab.preflight import check_run
from cbf_lab.scenario import PARTS_TOLERANCE, load_scenario, scenario_from_mapping
from cbf_lab.simulation import simulate
from helpers import assert_names, write
from test_bad_input_numbers import assert_cli_refuses, params_file, scenario_mapping

L_PARTS = [[0.0, 0.0, 1.5, 0.8], [0.0, 0.0, 0.8, 1.5]]


def with_parts(parts, name="single_integrator"):
    data = scenario_mapping(name)
    data["robot"]["parts"] = parts
    return data


# ---------------------------------------------------------------- parts against vertices
#: Parts of the single_integrator robot whose union is not its polygon, and their ids.
BAD_PARTS = [
    [[5.0, 5.0, 6.5, 5.8], [5.0, 5.0, 5.8, 6.5]],          # the L, 5 m away: a phantom robot
    [[0.0, 0.0, 1.5, 0.8]],                                # one arm left unprotected
    [[0.0, 0.0, 1.5, 1.5]],                                # the bounding box: more than the robot
    [[0.0, 0.0, 1.5, 0.8], [0.0, 0.9, 0.8, 1.5]],          # a gap between the parts
    [[0.0, 0.0, 1.5, 0.8], [0.0, 0.0, 0.8, 1.5 + 1e-3]],   # 1 mm too long
]
BAD_PARTS_IDS = ["shifted", "one-arm", "box", "gap", "1mm"]
#: Parts whose union is the polygon (the paper's, and other cuts), and their ids.
GOOD_PARTS = [
    L_PARTS,
    [[0.0, 0.0, 1.5, 0.8], [0.0, 0.8, 0.8, 1.5]],          # the same L without the overlap
    [[0.0, 0.0, 0.8, 1.5], [0.8, 0.0, 1.5, 0.8]],          # cut the other way
    [[0.0, 0.0, 1.5, 0.8], [0.0, 0.0, 0.8, 1.5 + PARTS_TOLERANCE / 2]],
]
GOOD_PARTS_IDS = ["paper", "stacked", "side-by-side", "within-tolerance"]


@pytest.mark.parametrize("parts", BAD_PARTS, ids=BAD_PARTS_IDS)
def test_parts_that_are_not_the_polygon(parts):
    with pytest.raises(ScenarioError) as info:
        scenario_from_mapping(with_parts(parts), file="mine.toml")
    assert_names(info.value, "mine.toml", "robot.parts", parts)
    assert "not the robot polygon" in str(info.value)


@pytest.mark.parametrize("parts", GOOD_PARTS, ids=GOOD_PARTS_IDS)
def test_parts_that_make_up_the_polygon_are_accepted(parts):
    s = scenario_from_mapping(with_parts(parts), file="mine.toml")
    assert len(s.robot_parts) == len(parts)


def test_parts_mismatch_in_a_file_via_cli(tmp_path, capsys):
    text = (SCENARIOS_DIR / "single_integrator.toml").read_text()
    old = "parts = [[0.0, 0.0, 1.5, 0.8], [0.0, 0.0, 0.8, 1.5]]"
    assert old in text
    path = write(tmp_path, text.replace(old, "parts = [[5.0, 5.0, 6.5, 5.8], [5.0, 5.0, 5.8, 6.5]]", 1))
    out = tmp_path / "out"
    assert_cli_refuses(capsys, ["simulate", path, "--out", out], str(path), "robot.parts", "[[5.0, 5.0, 6.5, 5.8]")
    assert not out.exists()


# ---------------------------------------------------------------- a parameter set for the other robot
@pytest.mark.parametrize("scenario, other", [("single_integrator", "unicycle"), ("unicycle", "single_integrator"),
                                             ("crossing", "unicycle")])
def test_parameter_set_for_the_other_dynamics(scenario, other):
    s = load_scenario(scenario)
    with pytest.raises(ScenarioError) as info:
        simulate(s, load_params("paper", other))
    msg = str(info.value)
    assert "key 'dynamics'" in msg and repr(other) in msg and s.dynamics in msg and "load_params" in msg, msg


def test_parameter_set_knows_its_dynamics():
    for model in ("single_integrator", "unicycle"):
        assert load_params("paper", model).dynamics == model
    # A set with no dynamics (built in code) is accepted by either scenario.
    free = dataclasses.replace(load_params("paper", "unicycle"), dynamics=None)
    for name in ("single_integrator", "unicycle"):
        assert check_run(load_scenario(name), free).steps == free.n_steps


def test_a_parameter_file_cannot_set_dynamics(tmp_path):
    path = params_file(tmp_path, "dynamics", "unicycle")
    with pytest.raises(ScenarioError) as info:
        load_params(path, "single_integrator")
    assert_names(info.value, path, "common.dynamics", "unicycle")


# ---------------------------------------------------------------- the goal heading
@pytest.mark.parametrize("heading", [0.0, 1.57, "north"])
def test_goal_heading_is_refused_as_unused(heading):
    data = scenario_mapping("unicycle")
    data["goal"]["heading"] = heading
    with pytest.raises(ScenarioError) as info:
        scenario_from_mapping(data, file="mine.toml")
    assert_names(info.value, "mine.toml", "goal.heading", heading)
    assert "not used" in str(info.value)


def test_goal_heading_in_a_file_via_cli(tmp_path, capsys):
    text = (SCENARIOS_DIR / "unicycle.toml").read_text()
    old = "position = [12.0, 10.0]"
    assert old in text
    path = write(tmp_path, text.replace(old, old + "\nheading = 0.0", 1))
    assert_cli_refuses(capsys, ["simulate", path, "--out", tmp_path / "out"], "goal.heading", "not used")


# ---------------------------------------------------------------- a goal inside an obstacle
def test_goal_inside_a_static_obstacle_is_refused_at_load():
    data = scenario_mapping("single_integrator")
    data["goal"]["position"] = [3.2, 3.3]  # inside the circle of radius 0.85 at (3.0, 3.5)
    with pytest.raises(ScenarioError) as info:
        scenario_from_mapping(data, file="mine.toml")
    assert_names(info.value, "mine.toml", "goal.position", [3.2, 3.3])
    assert "circle" in str(info.value) and "never" in str(info.value)


@pytest.mark.parametrize("name, obstacle, goal", [
    ("unicycle", 1, [14.2, 7.5]),            # rectangle B stops at x >= 14 on top of this goal
    ("single_integrator", 1, [8.5, -3.5]),   # the rectangle, moving down, ends here at t = 20 s
])
def test_goal_covered_at_the_end_of_the_horizon_is_refused(name, obstacle, goal):
    data = scenario_mapping(name)
    data["goal"]["position"] = goal
    scenario = scenario_from_mapping(data, file="mine.toml")  # not covered at t = 0: loads
    with pytest.raises(ScenarioError) as info:
        simulate(scenario, load_params("paper", name))
    assert_names(info.value, "mine.toml", "goal.position", goal)
    assert f"obstacles[{obstacle}]" in str(info.value) and "end of the horizon" in str(info.value)


def test_goal_covered_at_the_end_of_a_shorter_horizon_only():
    data = scenario_mapping("single_integrator")
    data["goal"]["position"] = [8.5, -3.5]
    scenario = scenario_from_mapping(data, file="mine.toml")
    short = dataclasses.replace(load_params("paper", "single_integrator"), t_max=10.0)
    assert check_run(scenario, short).steps == 100  # the rectangle is still on its way at t = 10 s


def test_goal_covered_only_at_the_start_is_warned_about():
    data = scenario_mapping("unicycle")
    data["goal"]["position"] = [6.0, 3.5]  # under rectangle A at t = 0; it moves away to x = 0.5
    scenario = scenario_from_mapping(data, file="mine.toml")
    with pytest.warns(ScenarioWarning, match=r"goal \[6.0, 3.5\] is inside obstacle obstacles\[0\].*at t = 0"):
        check_run(scenario, load_params("paper", "unicycle"))


# ---------------------------------------------------------------- keys that only fit together
def test_per_edge_sampling_of_a_circle_is_refused():
    params = dataclasses.replace(load_params("paper", "single_integrator"), sampling="per_edge")
    with pytest.raises(ScenarioError) as info:
        simulate(load_scenario("single_integrator"), params)
    assert "key 'sampling' = 'per_edge'" in str(info.value) and "obstacles[0]" in str(info.value)
    # With the circle as one exact row (the authors' setting) per-edge sampling is fine.
    assert check_run(load_scenario("single_integrator"), dataclasses.replace(params, exact_circles=True)).steps == 200


def test_union_body_model_needs_parts():
    data = scenario_mapping("single_integrator")
    del data["robot"]["parts"]
    scenario = scenario_from_mapping(data, file="mine.toml")
    with pytest.raises(ScenarioError) as info:
        simulate(scenario, load_params("paper", "single_integrator"))
    assert "robot.parts" in str(info.value) and "body_model" in str(info.value)
    rec = simulate(scenario, dataclasses.replace(load_params("paper", "single_integrator"), body_model="polygon",
                                                 t_max=0.5))
    assert len(rec.t) == 6
