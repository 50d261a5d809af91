"""The fleet study: its grid, its partial file (a resumed study runs nothing twice), its table and files."""

import json

import pytest

from cbf_lab.cli import main
from cbf_lab.errors import ArgumentError, RecordError
from cbf_lab.study.fleet import FleetStudy, fleet_study, fleet_tasks, parse_seeds, read_partial


def test_the_default_mode_and_the_discs_run_first():
    tasks = fleet_tasks(seeds=(0, 1), ns=(2, 4), modes=("centralized", "disc", "exact-reciprocal"))
    modes = [t[3] for t in tasks]
    assert modes[:6] == ["exact-reciprocal"] * 6  # 2 N x 2 seeds on the swap, then 2 seeds at the doorway
    assert modes.index("disc") < modes.index("centralized")
    assert len(tasks) == 3 * (2 * 2 + 2)


def test_a_study_writes_its_runs_as_they_come_and_a_resumed_one_runs_nothing_again(tmp_path, capsys):
    partial = tmp_path / "runs.jsonl"
    study = fleet_study((0,), (2,), ("exact-reciprocal", "disc"), scenes=("swap",), n_jobs=1, partial=partial,
                        t_max=20.0)
    rows = read_partial(partial)
    assert len(rows) == len(study.rows) == 2 and {r["mode"] for r in rows} == {"exact-reciprocal", "disc"}
    again = fleet_study((0,), (2,), ("exact-reciprocal", "disc"), scenes=("swap",), n_jobs=1, partial=partial,
                        t_max=20.0)
    assert again.meta["backend"] == "none" and again.rows == study.rows
    assert len(read_partial(partial)) == 2
    table = study.table()
    assert [(r["mode"], r["n"]) for r in table] == [("exact-reciprocal", 2), ("disc", 2)]
    assert all(r["safety"] == 1.0 and r["robots"] == 2 for r in table)
    paths = study.save(tmp_path / "out")
    assert {p.name for p in paths.values()} == {"fleet.json", "fleet.md", "fleet.png"}
    doc = json.loads((tmp_path / "out" / "fleet.json").read_text())
    assert doc["meta"]["runs"] == 2 and len(doc["rows"]) == 2
    assert "| swap | exact-reciprocal | 2 |" in (tmp_path / "out" / "fleet.md").read_text()
    back = FleetStudy.load(tmp_path / "out")
    assert back.rows == study.rows and back.table() == table and back.markdown() == study.markdown()


@pytest.mark.parametrize("text, why", [(None, "not found"), ("{not json", "not JSON"), ('{"meta": {}}', "rows"),
                                       ('{"meta": {}, "rows": [{"scene": "swap"}]}', "run 0 lacks")])
def test_a_broken_fleet_json_is_refused_naming_the_file(tmp_path, text, why):
    if text is not None:
        (tmp_path / "fleet.json").write_text(text, encoding="utf-8")
    with pytest.raises(RecordError, match=why) as err:
        FleetStudy.load(tmp_path)
    assert str(err.value).startswith("fleet.json: ")


def test_bad_study_flags_are_one_line_errors(tmp_path, capsys):
    assert parse_seeds("0-3") == (0, 1, 2, 3) and parse_seeds("4,2") == (4, 2)
    with pytest.raises(ArgumentError):
        parse_seeds("x")
    for flags in (["--ns", "a"], ["--modes", "nope"], ["--scenes", "maze"], ["--seeds", "3-x"]):
        assert main(["study", "fleet", "--out", str(tmp_path / "o"), *flags]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "study fleet" in err
    assert main(["study", "sampling", "--out", str(tmp_path / "o"), "--ns", "2"]) == 2
    assert not (tmp_path / "o").exists()
