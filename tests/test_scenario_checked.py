"""A Scenario is checked when it is built: the loader's bad input, through the constructors.

Every bad scenario mapping of the loader's tests (tests/test_scenario.py, test_bad_input_numbers.py,
test_bad_input_sizes.py, test_bad_input_consistency.py) is built again in Python: the one
field that is bad is given to ``dataclasses.replace`` of the good scenario (a bad obstacle is
built with :mod:`cbf_lab.build`'s constructors, ``dataclasses.replace`` of a MovingObstacle or
a :class:`~cbf_lab.dynamics.StopRule`). The same message comes out: the same problem text and
value, under the key the file uses (``goal.position``, ``robot.parts``) for a scenario's
field, and under the obstacle's own key (``velocity``, ``radius``) for an obstacle's, with the
object built named instead of the file (``<Scenario>``, ``<circle_obstacle 'c'>``).
"""

from __future__ import annotations

import copy
import dataclasses
import re
import tomllib
from typing import Any, Callable

import numpy as np
import pytest

from cbf_lab.build import circle_obstacle, make_scenario, polygon_obstacle, rectangle_obstacle
from cbf_lab.config import MAX_POLYGON_VERTICES, MAX_SNAPSHOT_TIMES, MAX_STRING_CHARS, STOP_AXES
from cbf_lab.dynamics import MovingObstacle, StopRule
from cbf_lab.errors import ScenarioError, shown
from cbf_lab.geometry.shapes import Circle
from cbf_lab.params import SCENARIOS_DIR, load_params
from cbf_lab.scenario import FILE_KEYS, Scenario, load_scenario, scenario_from_mapping
from cbf_lab.simulation import simulate
from test_bad_input_consistency import BAD_PARTS, BAD_PARTS_IDS, GOOD_PARTS, GOOD_PARTS_IDS
from test_bad_input_numbers import (
    BAD_RECTANGLE_SIZE_IDS, BAD_RECTANGLE_SIZES, CIRCLE_NUMBERS, EXTRA_CIRCLE, EXTRA_RECTANGLE, NON_FINITE,
    REPORTED_SCENARIO_VALUES, SCENARIO_NUMBERS, WRONG_SCENARIO_VALUES, _dotted, set_in,
)
from test_scenario import BAD_MAPPINGS

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

Mutate = Callable[[dict], None]


def mapping(name: str) -> dict:
    return tomllib.loads((SCENARIOS_DIR / f"{name}.toml").read_text())


def setting(path: tuple, value: Any) -> Mutate:
    return lambda d: set_in(d, path, copy.deepcopy(value))


def appending(entry: dict, path: tuple, value: Any) -> Mutate:
    def mutate(d: dict) -> None:
        d["obstacles"].append(copy.deepcopy(entry))
        set_in(d, path, copy.deepcopy(value))
    return mutate


# ---------------------------------------------------------------- the loader's cases, in one table
#: (base file, edit, the key the file's refusal names), from the loader's tests.
CASES: list[Any] = []
for i, (mutate, key, _) in enumerate(BAD_MAPPINGS):
    CASES.append(pytest.param("single_integrator", mutate, key, id=f"bad_mapping-{key}-{i}"))
for path, build in SCENARIO_NUMBERS:
    for x, name in zip(NON_FINITE, ("nan", "inf", "-inf")):
        CASES.append(pytest.param("unicycle", setting(path, build(x)), _dotted(path), id=f"number-{_dotted(path)}-{name}"))
for path, build in CIRCLE_NUMBERS:
    for x, name in zip(NON_FINITE, ("nan", "inf", "-inf")):
        CASES.append(pytest.param("unicycle", appending(EXTRA_CIRCLE, path, build(x)), _dotted(path),
                                  id=f"circle-{_dotted(path)}-{name}"))
for value, name in zip(BAD_RECTANGLE_SIZES, BAD_RECTANGLE_SIZE_IDS):
    CASES.append(pytest.param("unicycle", appending(EXTRA_RECTANGLE, ("obstacles", 2, "size"), value),
                              "obstacles[2].size", id=f"rectangle-size-{name}"))
for i, (path, value) in enumerate(WRONG_SCENARIO_VALUES + REPORTED_SCENARIO_VALUES):
    CASES.append(pytest.param("unicycle", setting(path, value), _dotted(path), id=f"wrong-{_dotted(path)}-{i}"))
# tests/test_bad_input_sizes.py: a huge polygon, nine snapshot times, long strings
_RING = np.column_stack((20 + np.cos(a := np.linspace(0.0, 2 * np.pi, MAX_POLYGON_VERTICES + 1, endpoint=False)),
                         20 + np.sin(a))).tolist()
CASES += [
    pytest.param("single_integrator", appending({"name": "blob", "shape": "polygon"}, ("obstacles", 2, "vertices"),
                                                _RING), "obstacles[2].vertices", id="size-huge-polygon"),
    pytest.param("single_integrator", setting(("snapshot_times",), [float(t) for t in range(MAX_SNAPSHOT_TIMES + 1)]),
                 "snapshot_times", id="size-nine-snapshots"),
    pytest.param("single_integrator", setting(("title",), "x" * (MAX_STRING_CHARS + 1)), "title", id="size-long-title"),
    pytest.param("single_integrator", setting(("obstacles", 0, "name"), "c" * (MAX_STRING_CHARS + 1)),
                 "obstacles[0].name", id="size-long-obstacle-name"),
]
# tests/test_bad_input_consistency.py and test_scenario.py: parts, the goal, the start
CASES += [pytest.param("single_integrator", setting(("robot", "parts"), parts), "robot.parts", id=f"parts-{name}")
          for parts, name in zip(BAD_PARTS, BAD_PARTS_IDS)]
CASES += [
    pytest.param("single_integrator", setting(("goal", "position"), [3.2, 3.3]), "goal.position",
                 id="goal-inside-static-obstacle"),
    pytest.param("single_integrator", setting(("obstacles", 0, "center"), [0.8, 0.8]), "obstacles[0]",
                 id="obstacle-overlapping-the-start"),
    pytest.param("single_integrator", setting(("robot", "vertices"), [[0.0, 0.0], [1.5, 1.5], [1.5, 0.0], [0.0, 1.5]]),
                 "robot.vertices", id="bowtie-robot"),
]

#: Keys of the file's structure, which a Python object has no counterpart of: a key that is not a
#: table or not an array of tables, an unknown key, an obstacle's shape or a stop rule's axis
#: named by a string (an object holds the Shape and the axis index).
FILE_ONLY = {"colour", "robot", "goal", "obstacles", "obstacles[1].shape", "obstacles[0].shape",
             "obstacles[0].stop.axis"}
CODE_CASES = [c for c in CASES if c.values[2] not in FILE_ONLY]


def test_the_file_only_keys_are_few():
    assert len(CASES) - len(CODE_CASES) == 7 and len(CODE_CASES) >= 80


# ---------------------------------------------------------------- a mapping built in Python
def obstacle_in_code(entry: dict, index: int) -> MovingObstacle:
    """The obstacle of a ``[[obstacles]]`` table, built with the constructors of cbf_lab.build."""
    kw: dict[str, Any] = {"name": entry.get("name", f"obstacles[{index}]")}
    if "velocity" in entry:
        kw["velocity"] = entry["velocity"]
    if entry["shape"] == "circle":
        obs = circle_obstacle(entry["center"], entry["radius"], **kw)
    elif entry["shape"] == "rectangle":
        obs = rectangle_obstacle(entry["center"], entry["size"], **kw)
    else:
        obs = polygon_obstacle(entry["vertices"], **kw)
    if "acceleration" in entry:
        obs = dataclasses.replace(obs, acceleration=entry["acceleration"])
    if "stop" in entry:
        stop = entry["stop"]
        obs = dataclasses.replace(obs, stop=StopRule(STOP_AXES.index(stop["axis"]), stop["op"], stop["value"]))
    return obs


def changes_in_code(good: dict, bad: dict) -> dict[str, Any]:
    """The fields of the good file's Scenario to replace to get the bad file's, the bad values as given."""
    changes: dict[str, Any] = {}
    for key in ("name", "title", "dynamics", "snapshot_times", "cbf"):
        if repr(bad.get(key)) != repr(good.get(key)):
            changes[key] = bad.get(key)
    robot, good_robot = bad["robot"], good["robot"]
    if repr(robot) != repr(good_robot):
        if repr(robot.get("heading")) != repr(good_robot.get("heading")):
            changes["start_heading"] = robot["heading"]
        if repr([robot["vertices"], robot.get("parts")]) != repr([good_robot["vertices"], good_robot.get("parts")]):
            # the robot as the file draws it: its frame's origin at (0, 0), so the file's numbers as they are
            changes.update(robot_vertices=robot["vertices"], robot_parts=robot.get("parts", ()), start=[0.0, 0.0])
    if repr(bad["goal"]) != repr(good["goal"]):
        changes["goal"] = bad["goal"]["position"]
    if repr(bad.get("obstacles")) != repr(good.get("obstacles")):
        changes["obstacles"] = tuple(obstacle_in_code(e, i) for i, e in enumerate(bad["obstacles"]))
    return changes


def object_key(file_key: str) -> str:
    """The key an object names for the file's key: an obstacle's own field (``obstacles[2].radius`` is
    ``radius``, ``obstacles[0].stop.value`` is ``value``); a scenario's field keeps the file's key."""
    found = re.fullmatch(r"obstacles\[\d+\]\.(?:stop\.)?(\w+)", file_key)
    return found.group(1) if found else file_key


@pytest.mark.parametrize("base, mutate, key", CODE_CASES)
def test_the_loaders_bad_input_through_the_constructors(base, mutate, key):
    good_map = mapping(base)
    data = copy.deepcopy(good_map)
    mutate(data)
    with pytest.raises(ScenarioError) as in_file:
        scenario_from_mapping(data, file="mine.toml")
    assert in_file.value.key == key and in_file.value.file == "mine.toml"

    good = scenario_from_mapping(good_map, file="good.toml")
    with pytest.raises(ScenarioError) as in_code:  # an obstacle refuses when it is built, a scenario when replaced
        changes = changes_in_code(good_map, data)
        assert changes, "the edit changed nothing the constructors are given"
        dataclasses.replace(good, **changes)
    err = in_code.value
    assert err.key == object_key(key), str(err)
    assert err.problem == in_file.value.problem, f"\n{err}\n{in_file.value}"
    assert shown(err.value) == shown(in_file.value.value)
    if err.key == key:  # a field of the scenario (or an obstacle against the scenario): the Scenario is named
        assert err.file == "<Scenario>", str(err)
    else:  # an obstacle's field: the constructor, the obstacle or its stop rule
        assert re.fullmatch(r"<(circle|rectangle|polygon)_obstacle( '.*')?>|<MovingObstacle '.*'>|<StopRule>",
                            err.file, re.S), err.file


@pytest.mark.parametrize("parts", GOOD_PARTS, ids=GOOD_PARTS_IDS)
def test_parts_that_make_up_the_polygon_are_accepted_in_code(parts):
    good_map = mapping("single_integrator")
    data = copy.deepcopy(good_map)
    data["robot"]["parts"] = parts
    made = dataclasses.replace(scenario_from_mapping(good_map), **changes_in_code(good_map, data))
    assert len(made.robot_parts) == len(parts) and all(p.dtype == float and p.shape == (4,) for p in made.robot_parts)


def test_the_shipped_files_rebuilt_in_code_are_the_files():
    for name in ("single_integrator", "unicycle", "crossing", "large_obstacle"):
        s = load_scenario(name)
        data = mapping(name)
        again = Scenario(name=s.name, title=s.title, dynamics=s.dynamics, robot_vertices=s.robot_vertices.tolist(),
                         robot_parts=[p.tolist() for p in s.robot_parts], start=tuple(s.start),
                         start_heading=s.start_heading, goal=list(s.goal),
                         obstacles=[obstacle_in_code(e, i) for i, e in enumerate(data.get("obstacles", []))],
                         snapshot_times=list(s.snapshot_times), cbf=s.cbf)
        assert again.source == "<Scenario>"
        for field in ("robot_vertices", "start", "goal"):
            assert type(getattr(again, field)) is np.ndarray
            np.testing.assert_array_equal(getattr(again, field), getattr(s, field))
        for a, b in zip(again.obstacles, s.obstacles, strict=True):
            np.testing.assert_allclose(a.position, b.position, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(a.velocity, b.velocity)
            assert (a.name, a.stop, type(a.shape)) == (b.name, b.stop, type(b.shape))
        assert again.snapshot_times == s.snapshot_times and isinstance(again.obstacles, tuple)


# ---------------------------------------------------------------- the three cases
S1 = load_scenario("single_integrator")


def test_parts_that_do_not_cover_the_vertices_are_refused():
    """They ran and 'arrived' at -0.074 m."""
    with pytest.raises(ScenarioError) as info:
        dataclasses.replace(S1, robot_parts=(S1.robot_parts[0],))  # one arm of the L left unprotected
    err = info.value
    assert (err.file, err.key) == ("<Scenario>", "robot.parts") and "not the robot polygon" in err.problem
    assert err.value == [S1.robot_parts[0].tolist()]


@pytest.mark.parametrize("goal", [[12.0, 10.0, 0.0], (12.0,), np.array([12.0, 10.0, 1.0]), [[12.0, 10.0]]])
def test_a_goal_of_other_than_two_numbers_is_refused(goal):
    with pytest.raises(ScenarioError) as info:
        dataclasses.replace(S1, goal=goal)
    assert (info.value.file, info.value.key) == ("<Scenario>", "goal.position")
    assert info.value.problem == "must be a list of 2 finite numbers, each within +-1e+06"


@pytest.mark.parametrize("goal", [[5, 5], (5.0, 5.0), np.array([5, 5]), [np.float32(5), np.int64(5)]])
def test_a_goal_list_is_taken_as_an_array(goal):
    s = dataclasses.replace(S1, goal=goal)
    assert type(s.goal) is np.ndarray and s.goal.dtype == float and s.goal.tolist() == [5.0, 5.0]
    assert s.goal is not goal
    rec = simulate(s, dataclasses.replace(load_params("paper", "single_integrator"), t_max=0.3))
    assert rec.state.shape == (4, 2)


# ---------------------------------------------------------------- in code only
def test_lists_are_taken_wherever_arrays_are():
    s = Scenario(name="l", title="L", dynamics="single_integrator", robot_vertices=S1.robot_vertices.tolist(),
                 robot_parts=[list(p) for p in S1.robot_parts], start=[0.5, 0.5], start_heading=0,
                 goal=(12, 10), obstacles=[circle_obstacle([5, 5], 1)], snapshot_times=[0, 1])
    assert type(s.robot_vertices) is np.ndarray and s.robot_vertices.dtype == float
    assert isinstance(s.robot_parts, tuple) and all(type(p) is np.ndarray for p in s.robot_parts)
    assert type(s.start_heading) is float and s.snapshot_times == (0.0, 1.0) and isinstance(s.obstacles, tuple)
    assert s.obstacles[0].position.dtype == float and s.obstacles[0].shape.radius == 1.0


@pytest.mark.parametrize("changes, key, words", [
    ({"cbf": "Exact"}, "cbf", "did you mean 'exact'"),
    ({"name": "../escaped"}, "name", "plain file name"),
    ({"name": "x" * (MAX_STRING_CHARS + 1)}, "name", "MAX_STRING_CHARS"),
    ({"title": ""}, "title", "non-empty"),
    ({"dynamics": "bicycle"}, "dynamics", "must be one of"),
    ({"start": [np.inf, 0.0]}, "start", "infinite"),
    ({"start": [2e6, 0.0]}, "start", "within +-1e+06"),
    ({"start_heading": np.nan}, "robot.heading", "NaN"),
    ({"robot_vertices": S1.robot_vertices[::-1]}, "robot.vertices", "clockwise"),
    ({"robot_parts": np.zeros((1, 3))}, "robot.parts", "[xmin, ymin, xmax, ymax]"),
    ({"robot_parts": [[0.0, 0.0, -1.0, 1.0]]}, "robot.parts[0]", "xmax > xmin"),
    ({"obstacles": S1.obstacles[0]}, "obstacles", "tuple of MovingObstacle"),
    ({"obstacles": (S1.obstacles[0], Circle(1.0))}, "obstacles[1]", "is not a MovingObstacle"),
    ({"snapshot_times": [0.0, -1.0]}, "snapshot_times", "entry 1 is -1"),
    ({"source": None}, "source", "must be a string"),
])
def test_a_bad_field_in_code_names_the_scenario_and_the_files_key(changes, key, words):
    with pytest.raises(ScenarioError) as info:
        dataclasses.replace(S1, **changes)
    assert (info.value.file, info.value.key) == ("<Scenario>", key), str(info.value)
    assert words in info.value.problem, str(info.value)
    assert "\n" not in str(info.value)


def test_a_scenario_field_is_not_blamed_on_the_parameters():
    # Before: the scenario's cbf = "Exact" was refused when simulate() copied it into the parameters, as
    # "<Params>: key 'cbf'". Now the Scenario refuses it when it is built.
    with pytest.raises(ScenarioError) as info:
        dataclasses.replace(S1, cbf="Exact")
    assert info.value.file == "<Scenario>" and "Params" not in str(info.value)


def test_a_start_in_collision_is_allowed_only_when_asked_for():
    circle = dataclasses.replace(S1.obstacles[0], position=S1.start + np.array([0.3, 0.2]))
    with pytest.raises(ScenarioError, match="starts overlapping the robot") as info:
        dataclasses.replace(S1, obstacles=(circle, S1.obstacles[1]))
    assert info.value.key == "obstacles[0]"
    inside = dataclasses.replace(S1, obstacles=(circle, S1.obstacles[1]), allow_start_overlap=True)
    assert inside.obstacles[0] is circle
    with pytest.raises(ScenarioError):  # not kept: a copy is checked again
        dataclasses.replace(inside, title="again")
    with pytest.raises(ScenarioError) as info:
        dataclasses.replace(S1, allow_start_overlap="yes")
    assert info.value.key == "allow_start_overlap"


@pytest.mark.parametrize("build, file, key, words", [
    (lambda: MovingObstacle(Circle(1.0), [np.nan, 0.0]), "<MovingObstacle 'obstacle'>", "position", "NaN"),
    (lambda: MovingObstacle(Circle(1.0), (0.0, 0.0), velocity=[1.0]), "<MovingObstacle 'obstacle'>", "velocity",
     "(m/s)"),
    (lambda: MovingObstacle(Circle(1.0), (0.0, 0.0), acceleration="fast"), "<MovingObstacle 'obstacle'>",
     "acceleration", "(m/s^2)"),
    (lambda: MovingObstacle("circle", (0.0, 0.0)), "<MovingObstacle 'obstacle'>", "shape", "must be a Shape"),
    (lambda: MovingObstacle(Circle(1.0), (0.0, 0.0), name=""), "<MovingObstacle>", "name", "non-empty"),
    (lambda: MovingObstacle(Circle(1.0), (0.0, 0.0), stop=(0, "<=", 1.0)), "<MovingObstacle 'obstacle'>", "stop",
     "StopRule"),
    (lambda: dataclasses.replace(S1.obstacles[1], velocity=[0.0, np.inf]), "<MovingObstacle 'rectangle'>",
     "velocity", "infinite"),
    (lambda: StopRule(2, "<=", 0.5), "<StopRule>", "axis", "<= 1"),
    (lambda: StopRule(0, "<", 0.5), "<StopRule>", "op", "must be one of"),
    (lambda: StopRule(0, "<=", np.nan), "<StopRule>", "value", "NaN"),
    (lambda: circle_obstacle((1.0, 1.0), -1.0), "<circle_obstacle 'circle'>", "radius", "> 0"),
    (lambda: circle_obstacle((1.0, 1.0), 1.0, velocity=[np.nan, 0.0]), "<circle_obstacle 'circle'>", "velocity",
     "NaN"),
    (lambda: circle_obstacle((1.0, 1.0), 1.0, name=3), "<circle_obstacle>", "name", "must be a string"),
    (lambda: rectangle_obstacle((1.0, 1.0), [1.0, 0.0]), "<rectangle_obstacle 'rectangle'>", "size", "> 0"),
    (lambda: polygon_obstacle([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]]), "<polygon_obstacle 'polygon'>", "vertices",
     "clockwise"),
])
def test_an_obstacle_names_itself_and_its_field(build, file, key, words):
    with pytest.raises(ScenarioError) as info:
        build()
    assert (info.value.file, info.value.key) == (file, key), str(info.value)
    assert words in info.value.problem, str(info.value)


def test_make_scenario_refuses_with_the_files_keys_once():
    parts = [(0.0, 0.0, 1.5, 0.8), (0.0, 0.0, 0.8, 1.5)]
    with pytest.raises(ScenarioError) as info:
        make_scenario("l", goal=(3.0, 3.5), robot_parts=parts, obstacles=[circle_obstacle((3.0, 3.5), 0.85)])
    assert (info.value.file, info.value.key) == ("<make_scenario 'l'>", "goal.position")
    with pytest.raises(ScenarioError) as info:
        make_scenario("l", goal=[5, "5"], robot_parts=parts)
    assert info.value.key == "goal.position" and info.value.value == [5, "5"]
    with pytest.raises(ScenarioError) as info:
        make_scenario("l", goal=(5.0, 5.0), robot_parts=[(0.0, 0.0, 1.0, np.nan)])
    assert info.value.key == "robot.parts" and "NaN" in info.value.problem
    with pytest.raises(ScenarioError) as info:
        make_scenario("l", goal=(5.0, 5.0), robot_parts=parts, obstacles=[Circle(1.0)])
    assert info.value.key == "obstacles[0]" and "not a MovingObstacle" in info.value.problem
    made = make_scenario("l", goal=np.array([5, 5]), robot_parts=np.array(parts), heading=1)
    assert made.source == "<make_scenario 'l'>" and made.start_heading == 1.0 and len(made.robot_parts) == 2
    assert set(FILE_KEYS) == {f.name for f in dataclasses.fields(Scenario)}
