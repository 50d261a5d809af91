"""Scenario files: the shipped S1 / S2 geometry (the authors' configuration; docs/reference.md, section 3), and bad input."""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest

from cbf_lab.errors import ScenarioError
from cbf_lab.params import SCENARIOS_DIR
from cbf_lab.scenario import Scenario, load_scenario, scenario_from_mapping
from cbf_lab.geometry.shapes import paper_L
from helpers import assert_names, write

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

L_VERTICES = np.array([[0.0, 0.0], [1.5, 0.0], [1.5, 0.8], [0.8, 0.8], [0.8, 1.5], [0.0, 1.5]])
REF = L_VERTICES.mean(axis=0)  # (0.7667, 0.7667)


def shipped_text(name: str) -> str:
    return (SCENARIOS_DIR / f"{name}.toml").read_text()


def shipped_mapping(name: str) -> dict:
    return tomllib.loads(shipped_text(name))




# ---------------------------------------------------------------- shipped scenarios
@pytest.mark.parametrize("name", ["single_integrator", "unicycle"])
def test_shipped_scenarios_load(name):
    s = load_scenario(name)
    assert isinstance(s, Scenario)
    assert s.dynamics == name and s.name == name
    assert load_scenario(SCENARIOS_DIR / f"{name}.toml").name == name
    # The L robot, reference point at the vertex mean, heading 0, goal position (12, 10).
    np.testing.assert_allclose(s.start, [23 / 30, 23 / 30], atol=1e-12)
    assert s.start_heading == 0.0
    np.testing.assert_allclose(s.goal, [12.0, 10.0])
    np.testing.assert_allclose(s.robot_vertices, L_VERTICES - REF, atol=1e-12)
    assert len(s.robot_parts) == 2
    # The union shape is the paper's L: same field as shapes.paper_L at random body points.
    q = np.random.default_rng(0).uniform(-2.5, 2.5, size=(200, 2))
    np.testing.assert_allclose(s.robot_shape("union").sdf(q)[0], paper_L(model="union").sdf(q)[0], atol=1e-12)
    np.testing.assert_allclose(s.robot_shape("polygon").sdf(q)[0], paper_L(model="polygon").sdf(q)[0], atol=1e-12)
    n = 2 if name == "single_integrator" else 3
    assert s.initial_state().shape == (n,)


def test_s1_geometry():
    s = load_scenario("single_integrator")
    circle, rect = s.obstacles
    np.testing.assert_allclose(circle.position, [3.0, 3.5])
    assert circle.shape.radius == pytest.approx(0.85)
    assert circle.is_static
    np.testing.assert_allclose(rect.position, [8.5, 10.5])  # centre of (7.5..9.5) x (10..11)
    np.testing.assert_allclose(rect.velocity, [0.0, -0.7])
    assert rect.stop is None
    # rectangle outline: 2 m x 1 m
    xmin, ymin, xmax, ymax = rect.shape.bounds
    assert (xmax - xmin, ymax - ymin) == pytest.approx((2.0, 1.0))
    assert s.snapshot_times == (0.0, 2.3, 4.5, 12.2)


def test_s2_geometry():
    s = load_scenario("unicycle")
    a, b = s.obstacles
    np.testing.assert_allclose(a.position, [6.0, 3.5])
    np.testing.assert_allclose(a.velocity, [-0.6, 0.0])
    assert (a.stop.axis, a.stop.op, a.stop.value) == (0, "<=", 0.5)
    np.testing.assert_allclose(b.position, [4.5, 7.5])
    np.testing.assert_allclose(b.velocity, [0.55, 0.0])
    assert (b.stop.axis, b.stop.op, b.stop.value) == (0, ">=", 14.0)
    assert s.snapshot_times == (0.0, 5.4, 14.2, 19.8)


# ---------------------------------------------------------------- bad files (edited shipped text)
def edited(tmp_path, name, old, new):
    text = shipped_text(name)
    assert old in text, old
    return write(tmp_path, text.replace(old, new, 1))


def test_missing_key(tmp_path):
    path = edited(tmp_path, "single_integrator", "position = [12.0, 10.0]\n", "")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert_names(info.value, path, "goal.position", None)
    assert "missing" in str(info.value)


def test_misspelled_key(tmp_path):
    path = edited(tmp_path, "single_integrator", "velocity = [0.0, -0.7]", "velocty = [0.0, -0.7]")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert_names(info.value, path, "obstacles[1].velocty", [0.0, -0.7])


def test_wrong_type(tmp_path):
    path = edited(tmp_path, "single_integrator", "radius = 0.85", 'radius = "big"')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert_names(info.value, path, "obstacles[0].radius", "big")


@pytest.mark.parametrize("radius", ["0.0", "-0.85"])
def test_non_positive_radius(tmp_path, radius):
    path = edited(tmp_path, "single_integrator", "radius = 0.85", f"radius = {radius}")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert_names(info.value, path, "obstacles[0].radius", float(radius))


def test_obstacle_overlapping_robot_at_start(tmp_path):
    # Circle centred on the robot's reference point.
    path = edited(tmp_path, "single_integrator", "center = [3.0, 3.5]", "center = [0.8, 0.8]")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert_names(info.value, path, "obstacles[0]", "circle")
    assert "overlap" in str(info.value)


def test_obstacle_touching_gap_is_accepted(tmp_path):
    # A circle 0.05 m right of the L's lower arm (x = 1.5) is fine.
    path = edited(tmp_path, "single_integrator", "center = [3.0, 3.5]", "center = [2.4, 0.4]")
    s = load_scenario(path)
    np.testing.assert_allclose(s.obstacles[0].position, [2.4, 0.4])


def test_non_simple_robot_polygon(tmp_path):
    old = "vertices = [[0.0, 0.0], [1.5, 0.0], [1.5, 0.8], [0.8, 0.8], [0.8, 1.5], [0.0, 1.5]]"
    bowtie = [[0.0, 0.0], [1.5, 1.5], [1.5, 0.0], [0.0, 1.5]]
    path = edited(tmp_path, "single_integrator", old, f"vertices = {bowtie}")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert_names(info.value, path, "robot.vertices", bowtie)


@pytest.mark.parametrize(
    "old, new, key, value",
    [
        ('op = "<="', 'op = "<"', "obstacles[0].stop.op", "<"),
        ('axis = "x", op = "<="', 'axis = "z", op = "<="', "obstacles[0].stop.axis", "z"),
        ("value = 0.5", 'value = "half"', "obstacles[0].stop.value", "half"),
        ("value = 0.5", "value = 0.5, when = 3", "obstacles[0].stop.when", 3),
        ('stop = { axis = "x", op = "<=", value = 0.5 }', 'stop = "x <= 0.5"', "obstacles[0].stop", "x <= 0.5"),
    ],
)
def test_bad_stop_rule(tmp_path, old, new, key, value):
    path = edited(tmp_path, "unicycle", old, new)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert_names(info.value, path, key, value)


def test_missing_scenario_file(tmp_path):
    path = tmp_path / "absent.toml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(path) in str(info.value)


def test_unknown_scenario_name():
    with pytest.raises(ScenarioError) as info:
        load_scenario("single_integrater")
    assert "single_integrater" in str(info.value) and "single_integrator" in str(info.value)


# ---------------------------------------------------------------- bad mappings
#: Edits of the parsed single_integrator file, each with the key and the value it is refused for.
BAD_MAPPINGS = [
    (lambda d: d.__setitem__("dynamics", "bicycle"), "dynamics", "bicycle"),
    (lambda d: d.__setitem__("colour", "red"), "colour", "red"),
    (lambda d: d["goal"].__setitem__("position", [12.0]), "goal.position", [12.0]),
    (lambda d: d["obstacles"][1].__setitem__("shape", "blob"), "obstacles[1].shape", "blob"),
    (lambda d: d["obstacles"][0].__setitem__("center", [3.0, float("nan")]), "obstacles[0].center", None),
    (lambda d: d["robot"].__setitem__("heading", "north"), "robot.heading", "north"),
    (lambda d: d["obstacles"].append({"shape": "rectangle", "center": [6.0, 6.0], "size": [1.0, -1.0]}),
     "obstacles[2].size", [1.0, -1.0]),
]


@pytest.mark.parametrize("mutate, key, value", BAD_MAPPINGS)
def test_bad_mapping(mutate, key, value):
    data = copy.deepcopy(shipped_mapping("single_integrator"))
    mutate(data)
    with pytest.raises(ScenarioError) as info:
        scenario_from_mapping(data, file="mine.toml")
    msg = str(info.value)
    assert "mine.toml" in msg and key in msg, msg
    if value is not None:
        assert repr(value) in msg, msg


def test_mapping_round_trip_equals_file():
    a = scenario_from_mapping(shipped_mapping("unicycle"), file="x.toml")
    b = load_scenario("unicycle")
    np.testing.assert_array_equal(a.start, b.start)
    np.testing.assert_array_equal(a.goal, b.goal)
    assert [o.name for o in a.obstacles] == [o.name for o in b.obstacles]


# ---------------------------------------------------------------- start heading and body geometry
def test_start_heading_with_parts_matches_the_polygon_model():
    # Vertices and parts are body-frame geometry, so S2's two-rectangle robot can
    # start at any heading. The run with the union of the parts is checked against the polygon
    # model: the exact clearance of the same trajectory computed with the union shape equals the
    # recorded one (computed with the polygon), and the polygon-model run follows the same path.
    import dataclasses

    from cbf_lab.params import load_params
    from cbf_lab.simulation import exact_clearance, simulate

    data = copy.deepcopy(shipped_mapping("unicycle"))
    data["robot"]["heading"] = 0.7
    s = scenario_from_mapping(data, file="turned.toml")
    assert s.start_heading == 0.7 and len(s.robot_parts) == 2
    # At t = 0 the world outline is the drawn L turned by 0.7 rad about its vertex mean.
    c, sn = np.cos(0.7), np.sin(0.7)
    expected = (L_VERTICES - REF) @ np.array([[c, sn], [-sn, c]]) + REF
    np.testing.assert_allclose(s.robot_shape("polygon").transformed(s.start, 0.7).vertices, expected, atol=1e-12)

    params = load_params("paper", "unicycle")
    assert params.body_model == "union"
    union_run = simulate(s, params)
    assert union_run.outcome == "arrived"
    assert union_run.state[0, 2] == 0.7
    shapes = [o.shape for o in s.obstacles]
    with_union = exact_clearance(s.robot_shape("union"), shapes, union_run.pose, union_run.obstacle_position)
    assert np.all(union_run.clearance > 0)
    np.testing.assert_allclose(with_union, union_run.clearance, atol=1e-9, rtol=0)

    polygon_run = simulate(s, dataclasses.replace(params, body_model="polygon"))
    assert polygon_run.outcome == "arrived" and len(polygon_run.t) == len(union_run.t)
    np.testing.assert_allclose(polygon_run.pose, union_run.pose, atol=1e-6, rtol=0)
    np.testing.assert_allclose(polygon_run.clearance, union_run.clearance, atol=1e-6, rtol=0)


def test_body_frame_is_heading_free():
    # The same file at two start headings gives the same body-frame geometry.
    data = copy.deepcopy(shipped_mapping("unicycle"))
    data["robot"]["heading"] = -2.0
    turned, straight = scenario_from_mapping(data), load_scenario("unicycle")
    np.testing.assert_array_equal(turned.robot_vertices, straight.robot_vertices)
    for a, b in zip(turned.robot_parts, straight.robot_parts):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(turned.initial_state(), [*straight.start, -2.0])
