"""Bad input, class 1: numbers are checked completely (NaN, +-inf, wrong types) in files and in code.

Every float of a parameter set and of a scenario gets NaN, +inf and -inf (a comparison such as
``x < 0`` is False for NaN, so each case is tested explicitly); booleans, integers and choices
get values of the wrong type. Each case asserts the exception type, that the message names the
file, the key and the value, and for the CLI that the exit status is 2 with one line and no
traceback.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib

import numpy as np
import pytest

from cbf_lab.cli import main
from cbf_lab.errors import ScenarioError
from cbf_lab.params import PARAMS_DIR, SCENARIOS_DIR, Params, load_params, params_from_mapping
from cbf_lab.scenario import load_scenario, scenario_from_mapping
from cbf_lab.simulation import simulate
from helpers import assert_names, write

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

NAN, INF = float("nan"), float("inf")
NON_FINITE = [NAN, INF, -INF]
PARAMS = load_params("paper", "single_integrator")
FIELDS = {f.name: f for f in dataclasses.fields(Params)}
FLOAT_KEYS = [k for k, f in FIELDS.items() if f.type == "float"]
INT_KEYS = [k for k, f in FIELDS.items() if f.type == "int"]
BOOL_KEYS = [k for k, f in FIELDS.items() if f.type == "bool"]
PAIR_KEYS = [k for k, f in FIELDS.items() if f.type.startswith("tuple")]
CHOICE_KEYS = ["sampling", "cbf", "body_model", "integrator", "escape", "backup", "scale_opt_shape"]


def paper_mapping() -> dict:
    return tomllib.loads((PARAMS_DIR / "paper.toml").read_text())


def scenario_mapping(name: str = "unicycle") -> dict:
    return tomllib.loads((SCENARIOS_DIR / f"{name}.toml").read_text())


def test_every_field_is_covered():
    # The lists above are derived from the dataclass; this guards against a field of a new type.
    assert set(FLOAT_KEYS) | set(INT_KEYS) | set(BOOL_KEYS) | set(PAIR_KEYS) | set(CHOICE_KEYS) \
        | {"solver", "name", "dynamics"} == set(FIELDS)
    assert {"margin", "discrete_guard", "spacing", "dt", "alpha"} <= set(FLOAT_KEYS)


# ---------------------------------------------------------------- parameter files (TOML text)
def _as_toml(value) -> str:
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_as_toml(v) for v in value) + "]"
    return repr(value)


def params_file(tmp_path, key, value, table="common"):
    data = paper_mapping()
    lines = [f'name = "bad"', "[common]"]
    lines += [f"{k} = {_as_toml(v)}" for k, v in data["common"].items() if not (table == "common" and k == key)]
    if table == "common":
        lines.append(f"{key} = {_as_toml(value)}")
    lines.append("[single_integrator]")
    lines += [f"{k} = {_as_toml(v)}" for k, v in data["single_integrator"].items()
              if not (table == "single_integrator" and k == key)]
    if table == "single_integrator":
        lines.append(f"{key} = {_as_toml(value)}")
    return write(tmp_path, "\n".join(lines) + "\n")


@pytest.mark.parametrize("value", NON_FINITE, ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("key", FLOAT_KEYS)
def test_non_finite_float_in_parameter_file(tmp_path, key, value):
    path = params_file(tmp_path, key, value)
    with pytest.raises(ScenarioError) as info:
        load_params(path, "single_integrator")
    assert_names(info.value, path, f"common.{key}", value)
    assert "finite" in str(info.value)


@pytest.mark.parametrize("value", NON_FINITE, ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("key", PAIR_KEYS)
def test_non_finite_entry_of_a_pair_in_parameter_file(tmp_path, key, value):
    path = params_file(tmp_path, key, [2.0, value], table="single_integrator")
    with pytest.raises(ScenarioError) as info:
        load_params(path, "single_integrator")
    assert_names(info.value, path, f"single_integrator.{key}", [2.0, value])


WRONG_TYPES = (
    [(k, v) for k in FLOAT_KEYS for v in (True, "1.0", [1.0])]
    + [(k, v) for k in INT_KEYS for v in (24.9, 24.0, True, "24")]
    + [(k, v) for k in BOOL_KEYS for v in ("no", "false", "true", 0, 1)]
    + [(k, v) for k in CHOICE_KEYS for v in ("nonsense", 1, True)]
    + [("solver", v) for v in ("", 3, False)]
)


@pytest.mark.parametrize("key, value", WRONG_TYPES)
def test_wrong_type_in_parameter_file(tmp_path, key, value):
    path = params_file(tmp_path, key, value)
    with pytest.raises(ScenarioError) as info:
        load_params(path, "single_integrator")
    assert_names(info.value, path, f"common.{key}", value)


@pytest.mark.parametrize("key, value", [("u_max", [2.0]), ("u_max", "2"), ("R", [True, 2.0]), ("R", [2.0, "2"]),
                                        ("u_max", [2.0, -2.0]), ("R", [2.0, 0.0])])
def test_bad_pair_in_parameter_file(tmp_path, key, value):
    path = params_file(tmp_path, key, value, table="single_integrator")
    with pytest.raises(ScenarioError) as info:
        load_params(path, "single_integrator")
    assert_names(info.value, path, f"single_integrator.{key}", value)


@pytest.mark.parametrize("key", ["margin", "discrete_guard", "spacing"])
def test_negative_where_zero_is_the_least(key):
    data = copy.deepcopy(paper_mapping())
    data["common"][key] = -1e-9
    with pytest.raises(ScenarioError) as info:
        params_from_mapping(data, "single_integrator", file="mine.toml")
    assert_names(info.value, "mine.toml", f"common.{key}", -1e-9)


@pytest.mark.parametrize("key, value", [("name", 3), ("description", ["x"]), ("common", 1.0)])
def test_wrong_type_at_the_top_of_a_parameter_file(key, value):
    data = copy.deepcopy(paper_mapping())
    data[key] = value
    with pytest.raises(ScenarioError) as info:
        params_from_mapping(data, "single_integrator", file="mine.toml")
    assert_names(info.value, "mine.toml", key, value)


def test_the_reported_nan_margin_is_refused(tmp_path):
    # The worst case: margin = nan switched the CBF off and the report still said "reproduced".
    text = (PARAMS_DIR / "paper.toml").read_text()
    assert "margin = 0.0" in text
    path = write(tmp_path, text.replace("margin = 0.0", "margin = nan", 1))
    with pytest.raises(ScenarioError) as info:
        load_params(path, "single_integrator")
    assert_names(info.value, path, "common.margin", NAN)


# ---------------------------------------------------------------- the same values in code
@pytest.mark.parametrize("value", NON_FINITE, ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("key", FLOAT_KEYS)
def test_non_finite_float_in_replace(key, value):
    with pytest.raises(ScenarioError) as info:
        dataclasses.replace(PARAMS, **{key: value})
    assert_names(info.value, "<Params>", key, value)


@pytest.mark.parametrize("key, value", WRONG_TYPES + [("u_max", (2.0, NAN)), ("R", (INF, 1.0)), ("u_max", (2.0,)),
                                                       ("dynamics", "bicycle"), ("name", 3)])
def test_wrong_type_in_replace(key, value):
    with pytest.raises(ScenarioError) as info:
        dataclasses.replace(PARAMS, **{key: value})
    assert_names(info.value, "<Params>", key, value)


def test_replace_keeps_the_types_it_accepts():
    p = dataclasses.replace(PARAMS, alpha=2, M=np.int64(12), dh_dt=np.bool_(False), u_max=[1, 1.5])
    assert type(p.alpha) is float and p.alpha == 2.0
    assert type(p.M) is int and p.M == 12
    assert p.dh_dt is False
    assert p.u_max == (1.0, 1.5) and all(type(v) is float for v in p.u_max)


# ---------------------------------------------------------------- the widget's rerun
@pytest.mark.parametrize("kwargs, key", [
    ({"M": 24.9}, "M"),
    ({"M": "24"}, "M"),
    ({"dh_dt": "no"}, "dh_dt"),
    ({"dh_dt": 0}, "dh_dt"),
    ({"alpha": NAN}, "alpha"),
    ({"alpha": "1.5"}, "alpha"),
    ({"slack_weight": INF}, "slack_weight"),
    ({"exact_circles": "false"}, "exact_circles"),
])
def test_rerun_refuses_instead_of_casting(kwargs, key):
    from cbf_lab.panels.rerun import rerun

    with pytest.raises(ScenarioError) as info:
        rerun(load_scenario("single_integrator"), PARAMS, **kwargs)
    assert_names(info.value, "<Params>", key, kwargs[key])


# ---------------------------------------------------------------- scenarios
def set_in(data, path, value):
    node = data
    for step in path[:-1]:
        node = node[step]
    node[path[-1]] = value


def _dotted(path) -> str:
    out = ""
    for step in path:
        out += f"[{step}]" if isinstance(step, int) else (f".{step}" if out else step)
    return out


#: Every number of the scenario schema, as a path into the parsed unicycle file and a builder
#: of the value with one entry replaced by x.
SCENARIO_NUMBERS = [
    (("robot", "heading"), lambda x: x),
    (("robot", "vertices"), lambda x: [[0.0, 0.0], [1.5, 0.0], [1.5, x], [0.8, 0.8], [0.8, 1.5], [0.0, 1.5]]),
    (("robot", "parts"), lambda x: [[0.0, 0.0, x, 0.8], [0.0, 0.0, 0.8, 1.5]]),
    (("goal", "position"), lambda x: [12.0, x]),
    (("obstacles", 0, "vertices"), lambda x: [[5.0, 3.0], [x, 3.0], [7.0, 4.0], [5.0, 4.0]]),
    (("obstacles", 0, "velocity"), lambda x: [x, 0.0]),
    (("obstacles", 0, "acceleration"), lambda x: [0.0, x]),
    (("obstacles", 0, "stop", "value"), lambda x: x),
    (("snapshot_times",), lambda x: [0.0, x]),
]


@pytest.mark.parametrize("value", NON_FINITE, ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("path, build", SCENARIO_NUMBERS, ids=[_dotted(p) for p, _ in SCENARIO_NUMBERS])
def test_non_finite_number_in_scenario(path, build, value):
    data = copy.deepcopy(scenario_mapping())
    set_in(data, path, build(value))
    with pytest.raises(ScenarioError) as info:
        scenario_from_mapping(data, file="mine.toml")
    assert_names(info.value, "mine.toml", _dotted(path), build(value))


#: A circle added to the unicycle file as obstacles[2], and its numbers with one entry replaced by x.
EXTRA_CIRCLE = {"name": "c", "shape": "circle", "center": [20.0, -5.0], "radius": 0.5}
CIRCLE_NUMBERS = [
    (("obstacles", 2, "center"), lambda x: [x, -5.0]),
    (("obstacles", 2, "radius"), lambda x: x),
]


@pytest.mark.parametrize("value", NON_FINITE, ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("path, build", CIRCLE_NUMBERS, ids=["center", "radius"])
def test_non_finite_circle(path, build, value):
    data = copy.deepcopy(scenario_mapping())
    data["obstacles"].append(copy.deepcopy(EXTRA_CIRCLE))
    set_in(data, path, build(value))
    with pytest.raises(ScenarioError) as info:
        scenario_from_mapping(data, file="mine.toml")
    assert_names(info.value, "mine.toml", _dotted(path), build(value))


#: A rectangle added to the unicycle file as obstacles[2] (its size is the bad value).
EXTRA_RECTANGLE = {"name": "r", "shape": "rectangle", "center": [20.0, -5.0]}
BAD_RECTANGLE_SIZES = [NAN, INF, [1.0, NAN], [INF, 1.0], [1.0], True, "big"]
BAD_RECTANGLE_SIZE_IDS = ["nan", "inf", "nan-entry", "inf-entry", "short", "bool", "str"]


@pytest.mark.parametrize("value", BAD_RECTANGLE_SIZES, ids=BAD_RECTANGLE_SIZE_IDS)
def test_bad_rectangle_size(value):
    data = copy.deepcopy(scenario_mapping())
    data["obstacles"].append({**EXTRA_RECTANGLE, "size": value})
    with pytest.raises(ScenarioError) as info:
        scenario_from_mapping(data, file="mine.toml")
    assert_names(info.value, "mine.toml", "obstacles[2].size", value)


#: Values of the wrong type (or shape) in the unicycle file, by their path in it.
WRONG_SCENARIO_VALUES = [
    (("robot", "heading"), True),
    (("robot", "heading"), "north"),
    (("goal", "position"), [12.0, True]),
    (("goal", "position"), "12, 10"),
    (("obstacles", 0, "velocity"), [-0.6, "0"]),
    (("obstacles", 0, "stop", "value"), False),
    (("obstacles", 0, "name"), 7),
    (("snapshot_times",), [0.0, True]),
    (("snapshot_times",), 5.4),
    (("name",), ""),
    (("dynamics",), "Unicycle"),
    (("cbf",), "Exact"),
    (("title",), 3),
    (("robot",), 3),
    (("goal",), [12.0, 10.0]),
    (("robot", "vertices"), "L"),
    (("robot", "vertices"), [[0.0, 0.0], [1.5, 0.0]]),
    (("robot", "parts"), [[0.0, 0.0, 1.5]]),
    (("robot", "parts"), [[0.0, 0.0, 1.5, False]]),
    (("obstacles",), {"name": "a"}),
    (("obstacles", 0, "shape"), 1),
    (("obstacles", 0, "vertices"), [[5.0, 3.0], [7.0, 3.0]]),
    (("obstacles", 0, "acceleration"), [0.0]),
    (("obstacles", 0, "velocity"), "fast"),
    (("obstacles", 0, "stop", "axis"), 0),
    (("obstacles", 0, "stop", "op"), True),
]


@pytest.mark.parametrize("path, value", WRONG_SCENARIO_VALUES)
def test_wrong_type_in_scenario(path, value):
    data = copy.deepcopy(scenario_mapping())
    set_in(data, path, value)
    with pytest.raises(ScenarioError) as info:
        scenario_from_mapping(data, file="mine.toml")
    assert_names(info.value, "mine.toml", _dotted(path), value)


#: The values of a user's report, by their path in the unicycle file.
REPORTED_SCENARIO_VALUES = [(("obstacles", 0, "acceleration"), [1e300, 1e300]), (("snapshot_times",), [-5, 1e9, NAN])]


def test_the_reported_acceleration_and_snapshots_are_refused():
    for path, value in REPORTED_SCENARIO_VALUES:
        data = copy.deepcopy(scenario_mapping())
        set_in(data, path, value)
        with pytest.raises(ScenarioError) as info:
            scenario_from_mapping(data, file="mine.toml")
        assert_names(info.value, "mine.toml", _dotted(path), value)


def test_nan_literal_in_a_scenario_file(tmp_path):
    text = (SCENARIOS_DIR / "unicycle.toml").read_text()
    assert "velocity = [0.55, 0.0]" in text
    path = write(tmp_path, text.replace("velocity = [0.55, 0.0]", "velocity = [nan, 0.0]", 1))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert_names(info.value, path, "obstacles[1].velocity", [NAN, 0.0])


# ---------------------------------------------------------------- simulate's own numbers
@pytest.mark.parametrize("tol", [NAN, -1e-6, "1e-6", True])
def test_feasibility_tol(tol):
    with pytest.raises(ScenarioError) as info:
        simulate(load_scenario("single_integrator"), PARAMS, feasibility_tol=tol)
    assert "feasibility_tol" in str(info.value) and repr(tol) in str(info.value)


# ---------------------------------------------------------------- the CLI
def assert_cli_refuses(capsys, argv, *names):
    assert main([str(a) for a in argv]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert "Traceback" not in captured.err + captured.out
    assert err.startswith("error: ") and "\n" not in err, err
    for name in names:
        assert name in err, err


@pytest.mark.parametrize("key, value", [("margin", NAN), ("discrete_guard", NAN), ("alpha", INF), ("dh_dt", "no"),
                                        ("exact_circles", "false"), ("M", 24.9)])
def test_cli_refuses_a_bad_parameter_file(tmp_path, capsys, key, value):
    path = params_file(tmp_path, key, value)
    out = tmp_path / "out"
    assert_cli_refuses(capsys, ["simulate", SCENARIOS_DIR / "single_integrator.toml", "--out", out, "--params", path],
                       str(path), f"common.{key}", repr(value))
    assert not out.exists()


@pytest.mark.parametrize("old, new, key, shown", [
    ("velocity = [0.55, 0.0]", "velocity = [0.55, 0.0]\nacceleration = [1e300, 1e300]", "obstacles[1].acceleration",
     "1e+300"),
    ('snapshot_times = [0.0, 5.4, 14.2, 19.8]', "snapshot_times = [-5, 1e9, nan]", "snapshot_times", "nan"),
    ("heading = 0.0", "heading = nan", "robot.heading", "nan"),
])
def test_cli_refuses_a_bad_scenario_file(tmp_path, capsys, old, new, key, shown):
    text = (SCENARIOS_DIR / "unicycle.toml").read_text()
    assert old in text
    path = write(tmp_path, text.replace(old, new, 1))
    out = tmp_path / "out"
    assert_cli_refuses(capsys, ["simulate", path, "--out", out], str(path), key, shown)
    assert not out.exists()


# ---------------------------------------------------------------- a margin that makes the QP infeasible
@pytest.mark.parametrize("key, value", [("margin", 1e20), ("margin", 1e300), ("margin", 100.0),
                                        ("discrete_guard", 1e20)])
def test_a_huge_margin_is_infeasible_not_a_solver_failure(tmp_path, capsys, key, value):
    """margin = 1e20 made HiGHS (which reads 1e20 as infinite) fail in the phase-1 LP, and the run was
    'a solver failure although the problem is feasible' (exit 4): it is infeasible, exit 3."""
    path = params_file(tmp_path, key, value)
    if key == "discrete_guard":  # the guard is the exact CBF's
        path.write_text(path.read_text().replace('cbf = "sampled"', 'cbf = "exact"'))
    src = SCENARIOS_DIR / "single_integrator.toml"
    out = tmp_path / "out"
    assert main(["simulate", str(src), "--out", str(out), "--params", str(path), "--no-figures"]) == 3
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err + captured.out
    (line,) = captured.err.splitlines()
    assert line.startswith(f"{src}: infeasible: the CLF-CBF-QP is infeasible") and "at step 0" in line, line
    assert "a smaller margin" in line and "although the problem is feasible" not in line, line
    assert (out / "single_integrator.npz").is_file()  # a recorded outcome, not bad input


def test_phase1_margin_of_rows_too_large_for_the_lp():
    from cbf_lab.controller import phase1_margin

    box = (np.array([-2.0, -2.0]), np.array([2.0, 2.0]))
    A = np.array([[1.0, 0.0], [0.0, -1.0]])
    assert phase1_margin(A, np.array([1.0, 1.0]), *box) == pytest.approx(3.0)  # u = (-2, 2): both rows 3 below
    assert phase1_margin(A, np.array([-1e20, 1.0]), *box) == pytest.approx(-1e20)  # the LP alone fails here
    assert phase1_margin(A, np.array([-INF, 1.0]), *box) == -INF
    assert math.isnan(phase1_margin(A, np.array([NAN, 1.0]), *box))  # cannot tell: not called feasible
