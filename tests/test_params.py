"""Parameter sets: Table I, the authors' public configuration (docs/reference.md, section 3), and bad input."""

from __future__ import annotations

import copy
import dataclasses
import tomllib

import pytest

from cbf_lab.errors import ScenarioError
from cbf_lab.params import PARAMS_DIR, Params, load_params, params_from_mapping
from cbf_lab.scenario import load_scenario
from cbf_lab.simulation import collision_points
from helpers import assert_names, write

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

MODELS = ("single_integrator", "unicycle")
U_BOUNDS = {"single_integrator": (2.0, 2.0), "unicycle": (2.0, 1.0)}  # Table I
W = {"single_integrator": (1.0, 1.0), "unicycle": (1.0, 0.1)}         # authors' u^T W u


def shipped_text(name: str) -> str:
    return (PARAMS_DIR / f"{name}.toml").read_text()


def shipped_mapping(name: str) -> dict:
    return tomllib.loads(shipped_text(name))


@pytest.mark.parametrize("pset", ["paper", "authors"])
@pytest.mark.parametrize("model", MODELS)
def test_both_sets_load(pset, model):
    params = load_params(pset, model)
    assert isinstance(params, Params)
    assert params.name == pset
    # The same set loads by path too.
    assert load_params(PARAMS_DIR / f"{pset}.toml", model) == params


@pytest.mark.parametrize("model", MODELS)
def test_paper_set_is_table_I(model):
    p = load_params("paper", model)
    assert p.alpha == 1.0
    assert p.gamma_d == 1.0
    assert p.gamma_theta == 3.0
    assert p.slack_weight == 1000.0
    assert p.M == 24
    assert p.u_max == U_BOUNDS[model]
    # Sec. IV: dt 0.1 s, horizon 20 s
    assert p.dt == 0.1 and p.t_max == 20.0 and p.n_steps == 200
    # The paper's construction: every point sampled, no margin, every row, time-varying term on.
    assert p.exact_circles is False
    assert p.margin == 0.0
    assert p.rows_per_obstacle == 0
    assert p.dh_dt is True
    assert p.drop_degenerate_heading_row is False
    assert p.cbf == "sampled"
    # R is silent in the paper; the shipped choice is the authors' W in the 1/2 u^T R u form.
    assert p.R == tuple(2.0 * w for w in W[model])


def test_authors_set_differs_as_documented():
    si_p, si_a = load_params("paper", "single_integrator"), load_params("authors", "single_integrator")
    uni_p, uni_a = load_params("paper", "unicycle"), load_params("authors", "unicycle")
    # single integrator: gamma_d 0.75 and slack weight 100
    assert si_a.gamma_d == 0.75 and si_a.slack_weight == 100.0
    # unicycle: w = 1000, gamma_d as the paper
    assert uni_a.gamma_d == 1.0 and uni_a.slack_weight == 1000.0
    # unicycle: 0.1 m margin, 6 rows per obstacle; single integrator: none of that
    assert uni_a.margin == 0.1 and uni_a.rows_per_obstacle == 6
    assert si_a.margin == 0.0 and si_a.rows_per_obstacle == 0
    for a in (si_a, uni_a):
        assert a.M == 20 and a.sampling == "per_edge"
        assert a.exact_circles is True
        assert a.drop_degenerate_heading_row is True
    # Same as the paper where the configuration agrees with Table I
    for a, p in ((si_a, si_p), (uni_a, uni_p)):
        assert a.alpha == p.alpha == 1.0
        assert a.gamma_theta == p.gamma_theta == 3.0
        assert a.u_max == p.u_max
        assert a.R == p.R
        assert a.dt == p.dt and a.t_max == p.t_max
    assert si_a.arrival_tolerance == 0.1 and uni_a.arrival_tolerance == 0.3
    # The differing fields, exactly.
    diff_si = {f.name for f in dataclasses.fields(Params) if getattr(si_a, f.name) != getattr(si_p, f.name)}
    assert diff_si == {"gamma_d", "slack_weight", "M", "sampling", "exact_circles", "drop_degenerate_heading_row", "name"}
    diff_uni = {f.name for f in dataclasses.fields(Params) if getattr(uni_a, f.name) != getattr(uni_p, f.name)}
    assert diff_uni == {"margin", "rows_per_obstacle", "M", "sampling", "exact_circles",
                        "drop_degenerate_heading_row", "name"}


def test_collision_point_counts():
    s1 = load_scenario("single_integrator")
    paper = collision_points(s1, load_params("paper", "single_integrator"))
    authors = collision_points(s1, load_params("authors", "single_integrator"))
    # paper: M = 24 points on the circle and 24 on the rectangle
    assert [int((paper.owner == i).sum()) for i in range(2)] == [24, 24]
    # authors: the circle is its centre with offset = radius; the rectangle 5 per edge = 20
    assert [int((authors.owner == i).sum()) for i in range(2)] == [1, 20]
    circle = s1.obstacles[0].shape
    assert authors.offset[authors.owner == 0][0] == pytest.approx(circle.radius)
    # Per-edge sampling of a 2 x 1 rectangle: corners once, 5 points per edge, 4 of each on the boundary
    # lines x = +-1 and y = +-0.5 plus the corners (relative to the centre).
    rect_pts = authors.local[authors.owner == 1]
    on_x = (abs(abs(rect_pts[:, 0]) - 1.0) < 1e-12)
    on_y = (abs(abs(rect_pts[:, 1]) - 0.5) < 1e-12)
    assert on_x.sum() + on_y.sum() - (on_x & on_y).sum() == 20  # every point on the boundary
    assert (on_x & on_y).sum() == 4  # the four corners, each once
    # Margin 0.1 m on every unicycle row under the authors' set.
    s2 = load_scenario("unicycle")
    cp = collision_points(s2, load_params("authors", "unicycle"))
    assert cp.offset.shape == (40,) and all(o == pytest.approx(0.1) for o in cp.offset)


# ---------------------------------------------------------------- bad input


def test_unknown_parameter_key(tmp_path):
    path = write(tmp_path, shipped_text("paper").replace("alpha = 1.0", "alhpa = 1.0", 1))
    with pytest.raises(ScenarioError) as info:
        load_params(path, "single_integrator")
    assert_names(info.value, path, "common.alhpa", 1.0)


def test_unknown_key_in_model_table(tmp_path):
    text = shipped_text("paper").replace("arrival_tolerance = 0.3", "arrival_tolerance = 0.3\nwmax = 1.0", 1)
    path = write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_params(path, "unicycle")
    assert_names(info.value, path, "unicycle.wmax", 1.0)


@pytest.mark.parametrize(
    "old, new, key, value",
    [
        ("alpha = 1.0", 'alpha = "one"', "common.alpha", "one"),
        ("M = 24", "M = 24.5", "common.M", 24.5),
        ("exact_circles = false", 'exact_circles = "no"', "common.exact_circles", "no"),
        ("u_max = [2.0, 2.0]", 'u_max = ["2", 2.0]', "single_integrator.u_max", ["2", 2.0]),
        ("gamma_d = 1.0", "gamma_d = true", "common.gamma_d", True),
    ],
)
def test_wrong_typed_parameter(tmp_path, old, new, key, value):
    text = shipped_text("paper")
    assert old in text
    path = write(tmp_path, text.replace(old, new, 1))
    with pytest.raises(ScenarioError) as info:
        load_params(path, "single_integrator")
    assert_names(info.value, path, key, value)


@pytest.mark.parametrize(
    "section, key, value",
    [
        ("common", "alpha", -1.0),
        ("common", "dt", 0.0),
        ("common", "M", 2),
        ("common", "sampling", "random"),
        ("common", "margin", -0.1),
        ("single_integrator", "u_max", [2.0, -2.0]),
        ("single_integrator", "R", [1.0, 1.0, 1.0]),
    ],
)
def test_impossible_parameter_value(section, key, value):
    data = copy.deepcopy(shipped_mapping("paper"))
    data[section][key] = value
    with pytest.raises(ScenarioError) as info:
        params_from_mapping(data, "single_integrator", file="mine.toml")
    msg = str(info.value)
    assert "mine.toml" in msg and key in msg
    assert repr(value) in msg or str(value) in msg


def test_missing_parameter():
    data = copy.deepcopy(shipped_mapping("paper"))
    del data["common"]["gamma_theta"]
    with pytest.raises(ScenarioError) as info:
        params_from_mapping(data, "unicycle", file="mine.toml")
    assert "mine.toml" in str(info.value) and "gamma_theta" in str(info.value)


def test_unknown_parameter_set_name():
    with pytest.raises(ScenarioError) as info:
        load_params("papr", "single_integrator")
    msg = str(info.value)
    assert "papr" in msg
    assert "paper" in msg and "authors" in msg  # names the known sets


def test_parameter_file_not_found(tmp_path):
    path = tmp_path / "nowhere.toml"
    with pytest.raises(ScenarioError) as info:
        load_params(path, "single_integrator")
    assert str(path) in str(info.value)


def test_invalid_toml(tmp_path):
    path = write(tmp_path, shipped_text("paper") + "\nthis is = = not toml\n")
    with pytest.raises(ScenarioError) as info:
        load_params(path, "single_integrator")
    assert str(path) in str(info.value)


def test_unknown_model():
    with pytest.raises(ScenarioError) as info:
        params_from_mapping(shipped_mapping("paper"), "double_integrator")
    assert "double_integrator" in str(info.value)


def test_replace_validates():
    p = load_params("paper", "unicycle")
    assert dataclasses.replace(p, alpha=2.0).alpha == 2.0
    with pytest.raises(ScenarioError):
        dataclasses.replace(p, alpha=0.0)
