"""The 60-seed sampling study's wall time, this code against a baseline commit in one run (issue 12).

Runs ``python -m cbf_lab study sampling --n-jobs N --no-progress`` (every default method) with
the package of this checkout (the tree holding this script, also from a git worktree) and with
the package of ``--baseline`` (extracted with ``git archive``),
alternately for ``--rounds`` rounds, and checks that both give the same runs, bit for bit,
on every field but the wall-clock step time (``RunResult.identity``). Writes
``benchmarks/results/study_speed.json``.

    .venv/bin/python benchmarks/study_speed.py --baseline 55f2057 [--rounds 2] [--n-jobs 2]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from speed import ROOT, _baseline_tree, _env  # noqa: E402

TIMING = ("median_step_ms",)


def _runs(path: Path) -> list[tuple]:
    runs = json.loads(path.read_text())["runs"]
    return [tuple(sorted((k, v) for k, v in r.items() if k not in TIMING)) for r in runs]


def _check_package(tree: Path, cwd: Path) -> None:
    """Exit unless ``python -m cbf_lab`` run as below (PYTHONPATH=tree, in cwd) imports the package in ``tree``."""
    found = subprocess.run([sys.executable, "-c", "import cbf_lab; print(cbf_lab.__file__)"], env=_env(tree),
                           check=True, capture_output=True, text=True, cwd=cwd).stdout.strip()
    if not Path(found).resolve().is_relative_to(tree.resolve()):
        sys.exit(f"error: with PYTHONPATH={tree} the runs would import {found}, not the package in {tree}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, help="git commit to compare with")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "study_speed.json")
    args = parser.parse_args()
    walls: dict[str, list[float]] = {"current": [], "baseline": []}
    with tempfile.TemporaryDirectory() as tmp:
        # "current" is this checkout's package (PYTHONPATH=ROOT), not whatever the editable install points to;
        # the baseline goes to a subfolder: `python -m` puts the working directory (tmp) first on sys.path, so a
        # cbf_lab/ right in tmp would be imported by both runs
        base = Path(tmp) / "baseline"
        base.mkdir()
        trees = {"current": ROOT, "baseline": _baseline_tree(args.baseline, base)}
        for name, tree in trees.items():
            _check_package(tree, Path(tmp))
        outs = {}
        for r in range(args.rounds):
            for name, tree in trees.items():
                out = Path(tmp) / f"{name}{r}"
                cmd = [sys.executable, "-m", "cbf_lab", "study", "sampling", "--out", str(out), "--n-jobs",
                       str(args.n_jobs), "--no-progress"]
                t0 = time.perf_counter()
                subprocess.run(cmd, env=_env(tree), check=True, capture_output=True, cwd=tmp)
                walls[name].append(time.perf_counter() - t0)
                outs[name] = out / "study.json"
        same = _runs(outs["current"]) == _runs(outs["baseline"])
        n_runs = len(_runs(outs["current"]))
    report = {
        "command": " ".join(["benchmarks/study_speed.py"] + sys.argv[1:]), "baseline": args.baseline,
        "n_jobs": args.n_jobs, "rounds": args.rounds, "runs": n_runs,
        "wall_s": {k: statistics.median(v) for k, v in walls.items()}, "all_walls_s": walls,
        "identical_runs": same, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    report["ratio"] = report["wall_s"]["current"] / report["wall_s"]["baseline"]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = args.out.with_suffix(".json.tmp")
    tmp_out.write_text(json.dumps(report, indent=2) + "\n")
    os.replace(tmp_out, args.out)
    print(f"study ({n_runs} runs, {args.n_jobs} jobs): current {report['wall_s']['current']:.1f} s, "
          f"baseline {report['wall_s']['baseline']:.1f} s, ratio {report['ratio']:.2f}; "
          f"runs identical: {same}")
    if not same:
        sys.exit("error: the study's runs differ from the baseline's")


if __name__ == "__main__":
    main()
