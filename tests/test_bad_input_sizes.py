"""Bad input, class 2: sizes are bounded before memory is spent.

``dt = 1e-9``, ``t_max = 1e7``, ``M = 10000000``, ``spacing = 1e-9``, many obstacles over a long
horizon and huge polygons are refused with the numbers and the key, by
:class:`~cbf_lab.params.Params` or :func:`cbf_lab.preflight.check_run`, before :func:`simulate`
builds a row builder or an obstacle track (both are replaced by a trap here to prove it).

The study's flags (``--t-max``, ``--methods``, ``--n-jobs``) are checked with every run
in the parent before a run starts (runs are a trap here); more snapshot times than the figure's
panels, deep TOML, long strings and files over the size limit are refused at load; a record's
declared sizes are checked before an array is allocated (tracemalloc's peak is asserted).
"""

from __future__ import annotations

import dataclasses
import importlib
import io
import subprocess
import sys
import tracemalloc
import warnings
import zipfile

import numpy as np
import pytest

from cbf_lab.cli import main
from cbf_lab.config import (
    MAX_MEMORY_BYTES, MAX_POLYGON_VERTICES, MAX_ROWS_PER_STEP, MAX_SNAPSHOT_TIMES, MAX_STEPS, MAX_STRING_CHARS,
    MAX_TOML_BYTES, MAX_TOML_DEPTH,
)
from cbf_lab.dynamics import MovingObstacle
from cbf_lab.errors import MAX_SHOWN_CHARS, RecordError, ScenarioError
from cbf_lab.record import Record
from cbf_lab.params import PARAMS_DIR, SCENARIOS_DIR, load_params
from cbf_lab.preflight import STEP_OVERHEAD_BYTES, check_run, estimate_run, obstacle_track
from cbf_lab.scenario import load_scenario, scenario_from_mapping
from cbf_lab.simulation import collision_points, simulate
from helpers import tree_hash, write
from test_bad_input_numbers import assert_cli_refuses, params_file, scenario_mapping

pytestmark = pytest.mark.numbers  # compares computed floats: tools/portability.py runs it under every kernel

S1 = load_scenario("single_integrator")
PARAMS = load_params("paper", "single_integrator")


@pytest.fixture
def no_allocation(monkeypatch):
    """simulate() must refuse before it builds the CBF or the obstacle tracks."""
    def trap(*args, **kwargs):
        raise AssertionError("simulate allocated before refusing")

    monkeypatch.setattr(importlib.import_module("cbf_lab.simulation"), "make_cbf", trap)
    monkeypatch.setattr(MovingObstacle, "trajectory", trap)


@pytest.mark.parametrize("changes, shown", [
    ({"dt": 1e-9}, ["dt", "1e-09", "2e+10 steps"]),
    ({"t_max": 1e7}, ["t_max", "10000000.0", "1e+08 steps"]),
    ({"dt": 1e-5, "t_max": 1e3}, ["dt", "1e-05", "1e+08 steps"]),
])
def test_too_many_steps_in_replace(changes, shown):
    with pytest.raises(ScenarioError) as info:
        dataclasses.replace(PARAMS, **changes)
    msg = str(info.value)
    assert all(s in msg for s in shown), msg
    assert str(MAX_STEPS) in msg and "MAX_STEPS" in msg


@pytest.mark.parametrize("key, value, shown", [("dt", 1e-9, "1e-09"), ("t_max", 1e7, "10000000.0")])
def test_too_many_steps_in_a_file(tmp_path, key, value, shown):
    path = params_file(tmp_path, key, value)
    with pytest.raises(ScenarioError) as info:
        load_params(path, "single_integrator")
    msg = str(info.value)
    assert str(path) in msg and f"common.{key}" in msg and shown in msg, msg


def test_the_limit_itself_is_allowed():
    p = dataclasses.replace(PARAMS, dt=PARAMS.t_max / MAX_STEPS)
    assert p.n_steps == MAX_STEPS
    with pytest.raises(ScenarioError):
        dataclasses.replace(PARAMS, dt=PARAMS.t_max / (MAX_STEPS + 1))


@pytest.mark.parametrize("key, value", [("M", 10_000_000), ("M", MAX_ROWS_PER_STEP + 1),
                                        ("rows_per_obstacle", 10**30)])
def test_too_many_points_in_params(key, value):
    with pytest.raises(ScenarioError) as info:
        dataclasses.replace(PARAMS, **{key: value})
    assert key in str(info.value) and repr(value) in str(info.value) and str(MAX_ROWS_PER_STEP) in str(info.value)


@pytest.mark.parametrize("changes, key, shown", [
    ({"spacing": 1e-9}, "spacing", "1e-09"),
    ({"spacing": 1e-4}, "spacing", "0.0001"),
    ({"spacing": 5e-5, "sampling": "per_edge", "exact_circles": True}, "spacing", "5e-05"),
    ({"M": 60_000}, "M", "60000"),  # under the per-obstacle cap, over the per-step limit with two obstacles
])
def test_too_many_rows_per_step_refused_before_allocating(no_allocation, changes, key, shown):
    with pytest.raises(ScenarioError) as info:
        simulate(S1, dataclasses.replace(PARAMS, **changes))
    msg = str(info.value)
    assert f"key '{key}'" in msg and shown in msg and "rows per step" in msg and str(MAX_ROWS_PER_STEP) in msg, msg


def test_many_obstacles_over_a_long_horizon_refused_before_allocating(no_allocation):
    data = scenario_mapping("single_integrator")
    data["obstacles"] = [{"name": f"c{i}", "shape": "circle", "center": [40.0 + 3 * i, -30.0], "radius": 0.5}
                         for i in range(60)]
    scenario = scenario_from_mapping(data, file="many.toml")
    long = dataclasses.replace(PARAMS, dt=PARAMS.t_max / MAX_STEPS)  # the most steps allowed
    size = estimate_run(scenario, long)
    assert size.memory_bytes > MAX_MEMORY_BYTES
    with pytest.raises(ScenarioError) as info:
        simulate(scenario, long)
    msg = str(info.value)
    assert "GiB" in msg and f"{size.steps} steps" in msg and "60 obstacles" in msg and "MAX_MEMORY_BYTES" in msg, msg


def test_huge_polygon_refused_at_load():
    n = MAX_POLYGON_VERTICES + 1
    angle = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = np.column_stack((20 + np.cos(angle), 20 + np.sin(angle))).tolist()
    data = scenario_mapping("single_integrator")
    data["obstacles"].append({"name": "blob", "shape": "polygon", "vertices": ring})
    with pytest.raises(ScenarioError) as info:
        scenario_from_mapping(data, file="mine.toml")
    msg = str(info.value)
    assert "obstacles[2].vertices" in msg and f"<{n} entries>" in msg and str(MAX_POLYGON_VERTICES) in msg, msg


@pytest.mark.parametrize("velocity, acceleration", [([1e5, 0.0], [0.0, 0.0]), ([0.0, 0.0], [0.0, 1e4])])
def test_obstacle_leaving_every_bound_is_refused(no_allocation, velocity, acceleration):
    data = scenario_mapping("single_integrator")
    data["obstacles"][1]["velocity"] = velocity
    data["obstacles"][1]["acceleration"] = acceleration
    scenario = scenario_from_mapping(data, file="fast.toml")  # each number is within bounds
    with pytest.raises(ScenarioError) as info:
        simulate(scenario, PARAMS)
    msg = str(info.value)
    assert "fast.toml" in msg and "obstacles[1]" in msg and "MAX_COORDINATE" in msg and repr(velocity) in msg, msg


# ---------------------------------------------------------------- the estimate is the real size
@pytest.mark.parametrize("changes", [{}, {"M": 7}, {"spacing": 0.1}, {"exact_circles": True},
                                     {"exact_circles": True, "spacing": 0.37, "sampling": "per_edge"},
                                     {"exact_circles": True, "spacing": 0.2}])
@pytest.mark.parametrize("name", ["single_integrator", "unicycle", "large_obstacle"])
def test_estimated_rows_are_the_built_rows(name, changes):
    scenario = load_scenario(name)
    params = dataclasses.replace(load_params("paper", scenario.dynamics), **changes)
    built = collision_points(scenario, params)
    estimate = estimate_run(scenario, params)
    assert estimate.rows_per_obstacle == tuple(int((built.owner == i).sum()) for i in range(len(scenario.obstacles)))


def test_estimated_memory_covers_the_record():
    params = dataclasses.replace(PARAMS, t_max=2.0)
    rec = simulate(S1, params)
    arrays = sum(v.nbytes for v in vars(rec).values() if isinstance(v, np.ndarray))
    assert len(rec.t) == params.n_steps + 1  # the run used its whole horizon
    size = estimate_run(S1, params)
    assert arrays <= size.memory_bytes - (size.steps + 1) * STEP_OVERHEAD_BYTES


def test_closed_form_track_is_the_simulated_motion():
    # The check's copy of eq. (3) (with the stop rules of S2) against the stepped trajectory.
    for scenario in (load_scenario("unicycle"), S1):
        for obs in scenario.obstacles:
            stepped, _ = obs.trajectory(400, 0.1)
            np.testing.assert_allclose(obstacle_track(obs, 400, 0.1), stepped, atol=1e-9, rtol=0)
    accelerating = MovingObstacle(S1.obstacles[1].shape, np.array([8.5, 10.5]), np.array([0.3, -0.7]),
                                  np.array([0.05, 0.02]))
    np.testing.assert_allclose(obstacle_track(accelerating, 200, 0.1), accelerating.trajectory(200, 0.1)[0],
                               atol=1e-9, rtol=0)


def test_check_run_passes_the_shipped_runs():
    for name in ("single_integrator", "unicycle", "crossing", "large_obstacle"):
        scenario = load_scenario(name)
        for pset in ("paper", "authors"):
            size = check_run(scenario, load_params(pset, scenario.dynamics))
            assert size.steps == 200 and size.memory_bytes < MAX_MEMORY_BYTES


# ---------------------------------------------------------------- the CLI
@pytest.mark.parametrize("key, value, shown", [("dt", 1e-9, "1e-09"), ("t_max", 1e7, "10000000.0"),
                                               ("M", 10_000_000, "10000000"), ("spacing", 1e-9, "1e-09")])
def test_cli_refuses_sizes(tmp_path, capsys, key, value, shown):
    path = params_file(tmp_path, key, value)
    out = tmp_path / "out"
    assert_cli_refuses(capsys, ["simulate", SCENARIOS_DIR / "single_integrator.toml", "--out", out, "--params", path],
                       key, shown)
    assert not out.exists()


def test_cli_reproduce_refuses_sizes_before_writing(tmp_path, capsys):
    text = (PARAMS_DIR / "paper.toml").read_text()
    path = write(tmp_path, text.replace("dt = 0.1 ", "dt = 1e-9 ", 1), name="tiny_dt.toml")
    out = tmp_path / "out"
    assert_cli_refuses(capsys, ["reproduce", "--out", out, "--params", path], "dt", "1e-09")
    assert not out.exists() or not any(out.iterdir())


# ---------------------------------------------------------------- study flags, checked before any run
@pytest.fixture
def no_study_run(monkeypatch):
    """A study must refuse in this process before it runs anything: a run is a trap."""
    def trap(*args, **kwargs):
        raise AssertionError("a study run started before the flags were checked")

    monkeypatch.setattr(importlib.import_module("cbf_lab.study.runner"), "run_one", trap)
    monkeypatch.setattr(importlib.import_module("cbf_lab.study.bakeoff"), "run_pair", trap)


STUDY_FLAG_CASES = [
    (["--t-max", "200000"], "--t-max 200000.0", "MAX_STEPS"),
    (["--t-max", "1e-9"], "--t-max 1e-09", "less than one step"),
    (["--t-max", "nan"], "--t-max nan", "NaN"),
    (["--t-max", "inf"], "--t-max inf", "infinity"),
    (["--t-max", "-1"], "--t-max -1.0", "positive"),
    (["--t-max", "0"], "--t-max 0.0", "positive"),
    (["--n-jobs", "0"], "--n-jobs 0", "positive integer"),
    (["--n-jobs", "-3"], "--n-jobs -3", "positive integer"),
    (["--methods", "M1000000"], "--methods 'M1000000'", "100000"),
    (["--methods", "M60000"], "--methods 'M60000'", "MAX_ROWS_PER_STEP"),   # M is allowed, the rows are not
    (["--methods", "spacing0.00001"], "--methods 'spacing0.00001'", "rows per step"),
    (["--methods", ""], "--methods ''", "no methods given"),
    (["--methods", "M8,,exact"], "--methods 'M8,,exact'", "empty name"),
    (["--methods", "M8,bogus"], "--methods 'bogus'", "unknown method"),
    (["--methods", "M8,M8"], "--methods 'M8,M8'", "listed twice"),
]


@pytest.mark.parametrize("kind", ["sampling", "bakeoff"])
@pytest.mark.parametrize("flags, shown, why", STUDY_FLAG_CASES, ids=[" ".join(c[0]) or "empty" for c in STUDY_FLAG_CASES])
def test_study_flags_are_checked_before_any_run(tmp_path, capsys, no_study_run, kind, flags, shown, why):
    seeds = write(tmp_path, "single_integrator = [0]\nunicycle = [1]\n", "seeds.toml")
    out = tmp_path / "out"
    jobs = [] if "--n-jobs" in flags else ["--n-jobs", "1"]  # one process: the trap would fire here
    sets = ["--sets", "study,paper"] if kind == "bakeoff" else []
    before = tree_hash(tmp_path)
    assert main(["study", kind, "--out", str(out), "--seeds", str(seeds), "--no-progress", *sets, *jobs, *flags]) == 2
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err + captured.out
    (line,) = captured.err.splitlines()
    assert line.startswith(f"error: study {kind}: {shown}: "), line
    assert why in line, line
    assert tree_hash(tmp_path) == before


@pytest.mark.parametrize("argv, shown", [
    (["bakeoff", "--escape", ""], "--escape ''"),
    (["bakeoff", "--escape", "none,bogus"], "--escape 'bogus'"),
    (["bakeoff", "--sets", ""], "--sets ''"),
    (["bakeoff", "--sets", "paper,paper"], "--sets 'paper,paper'"),
    (["bakeoff", "--sets", "paper"], "--seeds"),  # a seed set without the study set would be ignored
    (["sampling", "--escape", ""], "--escape ''"),
    (["sampling", "--sets", "paper"], "--sets 'paper'"),
    (["sampling", "--scheduler", "tcp://127.0.0.1:9", "--n-jobs", "2"], "--n-jobs 2"),
])
def test_study_names_are_not_defaulted_or_ignored(tmp_path, capsys, no_study_run, argv, shown):
    seeds = write(tmp_path, "single_integrator = [0]\n", "seeds.toml")
    before = tree_hash(tmp_path)
    kind, *flags = argv
    assert main(["study", kind, "--out", str(tmp_path / "out"), "--seeds", str(seeds), "--no-progress", *flags]) == 2
    captured = capsys.readouterr()
    (line,) = captured.err.splitlines()
    assert line.startswith(f"error: study {kind}: {shown}"), line
    assert tree_hash(tmp_path) == before


def test_study_check_in_a_real_process_is_one_line(tmp_path):
    """The issue's command through ``python -m cbf_lab`` on all cores: exit 2 in the parent, no worker traceback."""
    seeds = write(tmp_path, "single_integrator = [0, 2]\nunicycle = [1]\n", "seeds.toml")
    before = tree_hash(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "cbf_lab", "study", "sampling", "--out", str(tmp_path / "o"),
                           "--seeds", str(seeds), "--no-progress", "--t-max", "200000"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    (line,) = proc.stderr.splitlines()
    assert line.startswith("error: study sampling: --t-max 200000.0: is 2e+06 steps") and "at most 100000 s" in line
    assert tree_hash(tmp_path) == before


# ---------------------------------------------------------------- snapshot times: what the figure can draw
def test_nine_snapshot_times_refused_at_load(tmp_path, capsys):
    text = (SCENARIOS_DIR / "single_integrator.toml").read_text()
    old = "snapshot_times = [0.0, 2.3, 4.5, 12.2]"
    assert old in text
    nine = "[0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]"
    path = write(tmp_path, text.replace(old, f"snapshot_times = {nine}", 1))
    out = tmp_path / "out"
    assert_cli_refuses(capsys, ["simulate", path, "--out", out], str(path), "snapshot_times", nine,
                       f"at most {MAX_SNAPSHOT_TIMES}", "MAX_SNAPSHOT_TIMES")
    assert not out.exists()


def test_the_snapshot_limit_is_what_the_figure_draws(tmp_path):
    from cbf_lab.output.plotting import PANEL_LETTERS, fig_snapshots

    data = scenario_mapping("single_integrator")
    data["snapshot_times"] = [0.1 * i for i in range(MAX_SNAPSHOT_TIMES)]
    scenario = scenario_from_mapping(data, file="eight.toml")
    rec = simulate(scenario, dataclasses.replace(PARAMS, t_max=1.0))
    fig = fig_snapshots(rec)  # eight panels: (a) to (h)
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert len(titles) == MAX_SNAPSHOT_TIMES == len(PANEL_LETTERS) and titles[-1].startswith("(h)")
    with pytest.raises(ValueError, match="MAX_SNAPSHOT_TIMES"):
        fig_snapshots(rec, times=[0.0] * (MAX_SNAPSHOT_TIMES + 1))
    data["snapshot_times"].append(0.9)
    with pytest.raises(ScenarioError) as info:
        scenario_from_mapping(data, file="nine.toml")
    assert info.value.key == "snapshot_times"


# ---------------------------------------------------------------- TOML files: size, depth, string length
@pytest.mark.parametrize("text, key", [
    ("a = " + "[" * 1000 + "]" * 1000 + "\n", "<file>"),                      # RecursionError in tomllib
    ("a = " + "{b = " * 1000 + "1" + "}" * 1000 + "\n", "<file>"),            # nested inline tables
    ("a = " + "[" * (MAX_TOML_DEPTH + 1) + "]" * (MAX_TOML_DEPTH + 1) + "\n", "a"),  # parsed, one too deep
    ('name = "x"\n' + "[" + ".".join(["t"] * (MAX_TOML_DEPTH + 1)) + "]\nv = 1\n", "t"),  # dotted table headers
], ids=["array-1000", "inline-1000", "array-65", "headers-65"])
def test_deeply_nested_toml_refused(tmp_path, capsys, text, key):
    path = write(tmp_path, text, "deep.toml")
    out = tmp_path / "out"
    assert_cli_refuses(capsys, ["simulate", path, "--out", out], f"{path}: key '{key}'", f"{MAX_TOML_DEPTH} deep",
                       "MAX_TOML_DEPTH")
    assert not out.exists()


def test_nesting_up_to_the_limit_is_parsed(tmp_path):
    from cbf_lab.config import read_toml_file

    depth = MAX_TOML_DEPTH
    data = read_toml_file(write(tmp_path, "a = " + "[" * depth + "]" * depth + "\n", "ok.toml"), "scenario")
    node, levels = data["a"], 1
    while node:
        node, levels = node[0], levels + 1
    assert levels == depth


@pytest.mark.parametrize("key, old, new", [
    ("title", 'title = "S1', 'title = "' + "x" * 10_000_000 + ' S1'),
    ("obstacles[0].name", 'name = "circle"', 'name = "' + "c" * (MAX_STRING_CHARS + 1) + '"'),
])
def test_long_strings_refused_at_load(tmp_path, capsys, key, old, new):
    text = (SCENARIOS_DIR / "single_integrator.toml").read_text()
    assert old in text
    path = write(tmp_path, text.replace(old, new, 1))
    out = tmp_path / "out"
    assert_cli_refuses(capsys, ["simulate", path, "--out", out], f"key '{key}'", "characters>",
                       f"limit of {MAX_STRING_CHARS}", "MAX_STRING_CHARS")
    assert not out.exists()


def test_long_description_of_a_parameter_set_refused(tmp_path, capsys):
    text = (PARAMS_DIR / "paper.toml").read_text()
    path = write(tmp_path, text.replace('description = "', 'description = "' + "d" * (MAX_STRING_CHARS + 1), 1),
                 "long.toml")
    assert_cli_refuses(capsys, ["reproduce", "--out", tmp_path / "out", "--params", path], str(path),
                       "key 'description'", "MAX_STRING_CHARS")
    assert not (tmp_path / "out").exists()


def test_a_message_quotes_a_long_value_cut(tmp_path):
    data = scenario_mapping("single_integrator")
    data["surprise"] = list(range(100_000))  # an unknown key whose value the message quotes
    with pytest.raises(ScenarioError) as info:
        scenario_from_mapping(data, file="mine.toml")
    msg = str(info.value)
    assert "key 'surprise'" in msg and "characters)" in msg and len(msg) < MAX_SHOWN_CHARS + 400, len(msg)


def test_a_file_over_the_size_limit_is_refused_before_reading(tmp_path, capsys):
    path = tmp_path / "huge.toml"
    with open(path, "wb") as fh:  # sparse: no 16 MB written
        fh.truncate(MAX_TOML_BYTES + 1)
    assert_cli_refuses(capsys, ["simulate", path, "--out", tmp_path / "out"], str(path),
                       f"<{MAX_TOML_BYTES + 1} bytes>", "MAX_TOML_BYTES")
    assert_cli_refuses(capsys, ["reproduce", "--out", tmp_path / "out", "--params", path], str(path), "MAX_TOML_BYTES")
    assert_cli_refuses(capsys, ["study", "sampling", "--out", tmp_path / "out", "--seeds", path], str(path),
                       "MAX_TOML_BYTES")
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------- records: sizes checked before allocating
@pytest.fixture(scope="module")
def saved_record(tmp_path_factory):
    rec = simulate(S1, dataclasses.replace(PARAMS, t_max=1.0))
    path = rec.save(tmp_path_factory.mktemp("rec") / "good.npz")
    with zipfile.ZipFile(path) as zf:
        members = [(info.filename, zf.read(info)) for info in zf.infolist()]
    return rec, path, members


def npy_header(shape, descr="<f8") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return buf.getvalue()


def zip_members(path, members, method=zipfile.ZIP_DEFLATED):
    with zipfile.ZipFile(path, "w", method) as zf:
        for name, data in members:
            zf.writestr(name, data)
    return path


def load_refused(path) -> str:
    """Record.load refuses ``path`` with one line naming it, having allocated little memory."""
    tracemalloc.start()
    try:
        with pytest.raises(RecordError) as info:
            Record.load(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    msg = str(info.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg, msg
    assert peak < 20 * 2**20, f"{peak / 2**20:.0f} MiB allocated before refusing"
    return info.value.problem


def replaced(members, name, data):
    assert name in [n for n, _ in members]
    return [(n, data if n == name else d) for n, d in members]


def test_the_checked_load_reads_a_saved_record_back(saved_record):
    rec, path, _ = saved_record
    back = Record.load(path)
    np.testing.assert_array_equal(back.state, rec.state)
    assert back.snapshot_times == rec.snapshot_times


def test_record_header_declaring_1e9_rows(tmp_path, saved_record):
    _, _, members = saved_record
    path = zip_members(tmp_path / "rows.npz", replaced(members, "state.npy", npy_header((10**9, 2))))
    problem = load_refused(path)
    assert "member 'state.npy' declares an array of shape (1000000000, 2) float64 (16000000000 bytes)" in problem


def test_record_zip_bomb_with_shapes_that_do_not_agree(tmp_path, saved_record):
    """160 MB of zeros in 160 kB: a valid member whose shape disagrees with the record's t, refused unread."""
    _, _, members = saved_record
    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members:
            if name != "state.npy":
                zf.writestr(name, data)
        with zf.open("state.npy", "w") as member:
            member.write(npy_header((10**7, 2)))
            for _ in range(10):
                member.write(bytes(16 * 10**6))
    assert path.stat().st_size < 2**20
    problem = load_refused(path)
    assert "array 'state' has shape (10000000, 2); expected (11, 2)" in problem


def test_record_over_the_total_size_limit(tmp_path, saved_record, monkeypatch):
    import cbf_lab.record

    _, path, _ = saved_record
    monkeypatch.setattr(cbf_lab.record, "MAX_RECORD_BYTES", 4096)  # the good record is larger
    problem = load_refused(path)
    assert "uncompressed, over the limit of 4096 (MAX_RECORD_BYTES in cbf_lab/record.py)" in problem


def test_record_over_the_compression_ratio(tmp_path, saved_record, monkeypatch):
    import cbf_lab.record

    _, path, _ = saved_record
    monkeypatch.setattr(cbf_lab.record, "MAX_COMPRESSION_RATIO", 1.5)  # some members compress better
    assert "MAX_COMPRESSION_RATIO" in load_refused(path)
    assert cbf_lab.record.MAX_RECORD_BYTES >= MAX_MEMORY_BYTES // 3  # every run's record fits the real limits


def test_record_with_a_duplicated_member(tmp_path, saved_record):
    _, _, members = saved_record
    state = dict(members)["state.npy"]
    path = tmp_path / "dup.npz"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # zipfile: "Duplicate name"
        zip_members(path, [*members, ("state.npy", state)])
    assert "member 'state.npy' appears twice" in load_refused(path)


@pytest.mark.parametrize("name, data, method, words", [
    ("state.npy", None, zipfile.ZIP_BZIP2, "compression method 12"),
    ("notes.txt", b"hello", zipfile.ZIP_DEFLATED, "member 'notes.txt' is not an array"),
    ("state.npy", npy_header((11, 2), "|O") + bytes(8 * 22), zipfile.ZIP_DEFLATED, "holds Python objects"),
])
def test_record_with_a_foreign_member(tmp_path, saved_record, name, data, method, words):
    _, _, members = saved_record
    items = list(members) if data is None else [m for m in members if m[0] != name] + [(name, data)]
    assert words in load_refused(zip_members(tmp_path / "foreign.npz", items, method))


def test_record_declaring_more_steps_than_its_horizon(tmp_path, saved_record):
    rec, _, _ = saved_record
    assert rec.steps == rec.params.n_steps == 10
    short = dataclasses.replace(rec, params=dataclasses.replace(rec.params, t_max=0.5))
    path = short.save(tmp_path / "short.npz")
    assert "10 steps, more than the horizon of its parameters allows (t_max / dt = 5 steps)" in load_refused(path)
