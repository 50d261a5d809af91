"""The judge of issue 12: the controller step against its floor, simulate() against its steps.

One run measures, per scenario (S1, S2; the paper's parameter set; daqp):

* **step**: the controller step of simulate()'s loop (the CBF rows as ``run_loop`` builds
  them, ``track_rows``; the rows kept per obstacle; ``CLFCBFQP.solve``: CLF rows, packing, the
  QP, the violation check), replayed at the states of the recorded trajectory;
* **floor**: the same QPs, packed beforehand, solved by daqp's own Python API
  (``daqp.solve(H, f, A, bupper, blower, sense)``, no qpsolvers, no row building);
* their medians and **ratio = step / floor**, step and floor timed alternately, step by step;
* **simulate()**: the wall time of a whole run against the sum of its recorded step times;
* **osqp**: the median step with ``solver="osqp"``, its largest constraint violation and its
  largest distance (m) from daqp's trajectory;
* **start-up**: the wall time of ``python -c pass``, ``python -c "import numpy"``,
  ``python -c "import cbf_lab"``, ``python -c "from cbf_lab import simulate, load_scenario,
  load_params"`` and ``python -m cbf_lab simulate <S1 or S2> --out DIR --no-figures``, run in turn
  over ``--startup-runs`` rounds (medians), with the package's bytecode cached as an install
  has it, and ``import cbf_lab`` once more compiling cbf_lab's source at every start (no
  bytecode cache, e.g. ``PYTHONDONTWRITEBYTECODE=1``); and the **import cost**: the median of
  the per-round differences ``import cbf_lab`` - ``python -c pass`` (and - ``import numpy``,
  the floor of any package built on numpy). Each start's CPU time (user + system) is kept
  beside its wall time: on a busy machine it is the steadier of the two.

With ``--baseline REF`` the package at git commit REF (extracted with ``git archive``) is
measured in the same run: workers for the current code and for REF alternate, round by
round, so a slow spell of this shared machine falls on both.

    .venv/bin/python benchmarks/speed.py [--rounds N] [--baseline REF] [--out benchmarks/results/speed.json]
    .venv/bin/python benchmarks/speed.py --startup-only [--baseline REF]   # start-up only, printed
    .venv/bin/python benchmarks/readme_table.py     # the speed table of docs/speed.md from the JSON

Timings are wall clock; the JSON keeps every median, the machine and the command.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = {"S1": "single_integrator", "S2": "unicycle"}


# --------------------------------------------------------------------------- worker (in-process)
def _setup(key: str, solver: str = "daqp"):
    """Scenario, params, model, controller, row builder and obstacle tracks of one paper run."""
    from cbf_lab import load_params, load_scenario
    from cbf_lab.controller import CLFCBFQP
    from cbf_lab.simulation import make_cbf

    scenario = load_scenario(key)
    params = load_params("paper", scenario.dynamics)
    model = scenario.dynamics_model(params)
    controller = CLFCBFQP(
        model, params.R, params.slack_weight, params.gamma_d, params.gamma_theta, params.alpha, solver=solver,
        heading_clf=params.heading_clf and model.n == 3,
        drop_degenerate_heading_row=params.drop_degenerate_heading_row,
    )
    cbf = make_cbf(scenario, params, model, scenario.robot_shape(params.body_model))
    n = params.n_steps
    tracks = [o.trajectory(n, params.dt) for o in scenario.obstacles]
    pos = np.stack([p for p, _ in tracks], axis=1)
    vel = np.stack([v for _, v in tracks], axis=1)
    return scenario, params, model, controller, cbf, pos, vel


def _packed_qps(key: str, states: np.ndarray):
    """daqp's arguments (H, f, A, bupper, blower, sense) of eq. (24) at every recorded state.

    Built here from the CBF rows and the CLF values (eqs. 12-14) independently of the
    controller's own packing: z = (u, delta), box rows first, then the CLF rows, then the CBF
    rows -L_g h u <= L_f h + dh/dt + alpha h.
    """
    from ctypes import c_int

    from cbf_lab.barriers.cbf import smallest_per_obstacle
    from cbf_lab.barriers.clf import V_d, V_theta

    scenario, params, model, controller, cbf, pos, vel = _setup(key)
    goal = scenario.goal
    m, k = model.m, controller.k
    H = np.diag(np.concatenate((np.asarray(params.R, float), np.full(k, 2.0 * params.slack_weight))))
    f = np.zeros(m + k)
    out = []
    for step, x in enumerate(states):
        rows = smallest_per_obstacle(cbf.rows(x, pos[step], vel[step]), params.rows_per_obstacle)
        Vd, LfVd, LgVd = V_d(model, x, goal)
        clf_G = [np.concatenate((LgVd, [-1.0] + [0.0] * (k - 1)))]
        clf_h = [-LfVd - params.gamma_d * Vd]
        if k == 2:
            Vt, LfVt, LgVt = V_theta(model, x, goal)
            if not (params.drop_degenerate_heading_row and not LgVt.any()):
                clf_G.append(np.concatenate((LgVt, [0.0, -1.0])))
                clf_h.append(-LfVt - params.gamma_theta * Vt)
        n_cbf = len(rows)
        A = np.zeros((len(clf_G) + n_cbf, m + k))
        A[: len(clf_G)] = clf_G
        A[len(clf_G):, :m] = -rows.Lgh
        b = np.concatenate((clf_h, rows.Lfh + rows.dh_dt + params.alpha * rows.h))
        ms = m + k
        bupper = np.concatenate((model.u_max_array, np.full(k, 1e30), b))
        blower = np.concatenate((model.u_min_array, np.full(k, -1e30), np.full(len(b), -1e30)))
        out.append((H, f, A, bupper, blower, np.zeros(ms + len(b), dtype=c_int)))
    return out


def measure_steps(key: str, rounds: int) -> dict:
    """Median step and floor (us) over every step of ``rounds`` replays, timed alternately."""
    import daqp

    from cbf_lab import load_params, load_scenario, simulate
    from cbf_lab.barriers.cbf import smallest_per_obstacle

    try:
        from cbf_lab.barriers.cbf import track_rows
    except ImportError:  # a baseline from before track_rows: the loop called cbf.rows per step
        def track_rows(cbf, pos, vel):
            return lambda k, x: cbf.rows(x, pos[k], vel[k])

    scenario = load_scenario(key)
    params = load_params("paper", scenario.dynamics)
    rec = simulate(scenario, params, solver="daqp")
    states = rec.state[:-1]
    qps = _packed_qps(key, states)
    _, _, _, controller, cbf, pos, vel = _setup(key)
    rows_at = track_rows(cbf, pos, vel)
    goal, keep = scenario.goal, params.rows_per_obstacle
    steps, floors, worst = [], [], 0.0
    clock = time.perf_counter
    for _ in range(rounds):
        for k, x in enumerate(states):
            t0 = clock()
            sol = controller.solve(x, goal, smallest_per_obstacle(rows_at(k, x), keep), step=k)
            t1 = clock()
            z, _, flag, _ = daqp.solve(*qps[k])
            t2 = clock()
            steps.append(t1 - t0)
            floors.append(t2 - t1)
            if flag <= 0:
                raise RuntimeError(f"{key} step {k}: daqp exitflag {flag} on the packed QP")
            worst = max(worst, float(np.max(np.abs(z[: len(sol.u)] - sol.u))))
    step_us, floor_us = 1e6 * statistics.median(steps), 1e6 * statistics.median(floors)
    return {"steps": len(states), "step_us": step_us, "floor_us": floor_us, "ratio": step_us / floor_us,
            "max_u_difference": worst}


def measure_simulate(key: str, rounds: int) -> dict:
    """Median wall time of a whole simulate() and the median sum of its step times (ms)."""
    from cbf_lab import load_params, load_scenario, simulate

    scenario = load_scenario(key)
    params = load_params("paper", scenario.dynamics)
    walls, sums = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        rec = simulate(scenario, params, solver="daqp")
        walls.append(time.perf_counter() - t0)
        sums.append(float(rec.step_time.sum()))
    wall, total = 1e3 * statistics.median(walls), 1e3 * statistics.median(sums)
    return {"wall_ms": wall, "steps_ms": total, "ratio": wall / total}


def measure_osqp(key: str, rounds: int) -> dict:
    """OSQP on the same run: median step (ms), worst violation, distance from daqp's path (m)."""
    from cbf_lab import load_params, load_scenario, simulate

    scenario = load_scenario(key)
    params = load_params("paper", scenario.dynamics)
    ref = simulate(scenario, params, solver="daqp")
    times, viol, dist, outcome = [], 0.0, 0.0, ""
    for _ in range(rounds):
        rec = simulate(scenario, params, solver="osqp", feasibility_tol=math.inf)
        times.append(rec.step_time)
        viol = max(viol, float(np.max(rec.max_violation, initial=0.0)))
        n = min(len(rec.pose), len(ref.pose))
        d = float(np.max(np.hypot(*(rec.pose[:n, :2] - ref.pose[:n, :2]).T)))
        dist = max(dist, d if len(rec.pose) == len(ref.pose) else math.inf)
        outcome = rec.outcome
    return {"step_ms": 1e3 * float(np.median(np.concatenate(times))), "max_violation": viol,
            "max_distance_from_daqp_m": dist, "outcome": outcome}


def worker(rounds: int, osqp: bool) -> dict:
    import cbf_lab

    out: dict = {"package": str(Path(cbf_lab.__file__).parent)}
    for label, key in SCENARIOS.items():
        out[label] = {"step": measure_steps(key, rounds), "simulate": measure_simulate(key, max(rounds, 3))}
        if osqp:
            out[label]["osqp"] = measure_osqp(key, 1)
    return out


# --------------------------------------------------------------------------- driver (subprocesses)
def _baseline_tree(ref: str, where: Path) -> Path:
    """The package at git commit ``ref`` extracted into ``where`` (cbf_lab/ with its data)."""
    archive = subprocess.run(["git", "archive", ref, "cbf_lab"], cwd=ROOT, capture_output=True, check=True).stdout
    where.mkdir(parents=True, exist_ok=True)
    subprocess.run(["tar", "-x", "-C", str(where)], input=archive, check=True)
    return where


def _env(pythonpath: Path | None) -> dict:
    """Environment of a measured interpreter: ``cbf_lab`` from ``pythonpath``, or (None) from this checkout.

    "current" is always the package beside this script (``ROOT``), also when the venv has an
    editable install of another checkout.
    """
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MPLBACKEND"] = "Agg"
    env["PYTHONPATH"] = str(ROOT if pythonpath is None else pythonpath)
    return env


def _run_worker(pythonpath: Path | None, rounds: int, osqp: bool) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--rounds", str(rounds)]
    if osqp:
        cmd.append("--osqp")
    done = subprocess.run(cmd, env=_env(pythonpath), capture_output=True, text=True, cwd=tempfile.gettempdir())
    if done.returncode != 0:
        raise RuntimeError(f"worker failed ({pythonpath or 'current'}):\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _timed(cmd: list[str], env: dict, cwd: str) -> tuple[float, float]:
    """Wall time and CPU time (user + system, of the child) of one run, s."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, capture_output=True, cwd=cwd)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the runs are sequential: the delta is this one's
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


#: The import line of a user's script (the whole public entry point of a simulation).
FROM_LINE = "from cbf_lab import simulate, load_scenario, load_params"


def _startup_copy(tree: Path | None, where: Path) -> Path:
    """A copy of the package of ``tree`` (None: this checkout's ``cbf_lab/``) in ``where``, no bytecode."""
    source = ROOT if tree is None else tree
    shutil.copytree(source / "cbf_lab", where / "cbf_lab", ignore=shutil.ignore_patterns("__pycache__"))
    return where


def startup_commands(trees: dict[str, Path | None], work: Path) -> dict[str, tuple[list[str], dict, str]]:
    """The interpreter starts that :func:`measure_startup` times: label -> (argv, environment, cwd).

    Every tree's package is copied twice into ``work``: one copy keeps the bytecode its first
    (warm-up) start writes, as an installed wheel or a used checkout has it; the other is run
    with ``PYTHONDONTWRITEBYTECODE=1``, so each start compiles cbf_lab's source again (numpy and
    the other dependencies are read from the same bytecode cache in both). ``python -c pass``
    and ``import numpy`` run beside them with the same interpreter, site-packages and cache.
    """
    py = sys.executable
    cwd = str(work)
    # All bytecode goes to (and is read from) one folder inside ``work``: nothing is written
    # beside the sources or into site-packages, and the no-cache copies never get any there.
    cached_env = {k: v for k, v in _env(None).items() if k != "PYTHONDONTWRITEBYTECODE"}
    cached_env["PYTHONPYCACHEPREFIX"] = str(work / "pycache")
    cmds: dict[str, tuple[list[str], dict, str]] = {
        "python -c pass": ([py, "-c", "pass"], cached_env, cwd),
        "python -c 'import numpy'": ([py, "-c", "import numpy"], cached_env, cwd),
    }
    for name, tree in trees.items():
        cached = _startup_copy(tree, work / name / "cached")
        cold = _startup_copy(tree, work / name / "cold")
        env = {**cached_env, "PYTHONPATH": str(cached)}
        cmds[f"import cbf_lab ({name})"] = ([py, "-c", "import cbf_lab"], env, cwd)
        cmds[f"{FROM_LINE} ({name})"] = ([py, "-c", FROM_LINE], env, cwd)
        for label, key in SCENARIOS.items():
            toml = str(cached / "cbf_lab" / "data" / "scenarios" / f"{key}.toml")
            cmds[f"cli simulate {label} --no-figures ({name})"] = (
                [py, "-m", "cbf_lab", "simulate", toml, "--out", str(work / name / "cli"), "--no-figures"], env, cwd)
        cmds[f"import cbf_lab, no bytecode cache ({name})"] = (
            [py, "-c", "import cbf_lab"], {**cached_env, "PYTHONPATH": str(cold), "PYTHONDONTWRITEBYTECODE": "1"}, cwd)
    return cmds


def measure_startup(trees: dict[str, Path | None], runs: int, work: Path) -> dict[str, dict[str, float]]:
    """Medians (s) of every start of :func:`startup_commands` over ``runs`` alternated rounds.

    One warm-up round first (it writes the cached copies' bytecode). Each round runs every
    command once, in an order rotated by one from round to round, so that neither a slow spell
    of the machine nor the position in the round falls on one command only. Besides the wall
    time, each start's CPU time (user + system) is kept: on a shared machine it is far less
    disturbed by the other processes than the wall time.

    Returns
    -------
    dict
        ``"wall"`` and ``"cpu"``: label -> median, s. ``"cost_wall"`` and ``"cost_cpu"``: per
        tree, the import cost, i.e. the median over the rounds of ``import cbf_lab`` (and of the
        from-line, and of the no-cache import) minus ``python -c pass`` of the same round (and
        minus ``import numpy``, the floor of any package built on numpy), s.
    """
    cmds = startup_commands(trees, work)
    labels = list(cmds)
    for label in list(labels):  # warm-up: bytecode of the cached copies, file-system caches
        try:
            _timed(*cmds[label])
        except subprocess.CalledProcessError as exc:
            # e.g. a baseline from before --no-figures: that start is left out of the report
            print(f"speed.py: left out {label!r}: exit {exc.returncode}: "
                  f"{exc.stderr.decode(errors='replace').strip().splitlines()[-1:]}", file=sys.stderr)
            labels.remove(label)
    samples: dict[str, dict[str, list[float]]] = {"wall": {k: [] for k in labels}, "cpu": {k: [] for k in labels}}
    for r in range(runs):
        order = labels[r % len(labels):] + labels[: r % len(labels)]
        for label in order:
            wall, cpu = _timed(*cmds[label])
            samples["wall"][label].append(wall)
            samples["cpu"][label].append(cpu)
    out: dict[str, dict[str, float]] = {}
    for kind, runs_of in samples.items():
        out[kind] = {k: statistics.median(v) for k, v in runs_of.items()}
        costs: dict[str, float] = {}
        for name in trees:
            for what in (f"import cbf_lab ({name})", f"{FROM_LINE} ({name})",
                         f"import cbf_lab, no bytecode cache ({name})"):
                for floor in ("python -c pass", "python -c 'import numpy'"):
                    base = what.rsplit(" (", 1)[0]
                    paired = [a - b for a, b in zip(runs_of[what], runs_of[floor])]
                    costs[f"{base} - {floor.removeprefix('python -c ').strip(chr(39))} ({name})"] = (
                        statistics.median(paired))
        out[f"cost_{kind}"] = costs
    return out


def _median_of(results: list[dict], *path: str) -> float:
    values = []
    for r in results:
        for p in path:
            r = r[p]
        values.append(r)
    return statistics.median(values)


def aggregate(results: list[dict]) -> dict:
    """Medians over the rounds of every number a worker reports."""
    out: dict = {"package": results[0]["package"]}
    for label in SCENARIOS:
        step = {k: _median_of(results, label, "step", k) for k in ("step_us", "floor_us", "max_u_difference")}
        step["ratio"] = step["step_us"] / step["floor_us"]
        sim = {k: _median_of(results, label, "simulate", k) for k in ("wall_ms", "steps_ms")}
        sim["ratio"] = sim["wall_ms"] / sim["steps_ms"]
        out[label] = {"step": step, "simulate": sim}
        if "osqp" in results[0][label]:
            o = [r[label]["osqp"] for r in results]
            out[label]["osqp"] = {"step_ms": statistics.median(x["step_ms"] for x in o),
                                  "max_violation": max(x["max_violation"] for x in o),
                                  "max_distance_from_daqp_m": max(x["max_distance_from_daqp_m"] for x in o),
                                  "outcome": o[-1]["outcome"]}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="worker rounds per tree (default 3)")
    parser.add_argument("--replays", type=int, default=5, help="replays of each trajectory per round (default 5)")
    parser.add_argument("--baseline", default=None, help="git commit to measure beside the current code")
    parser.add_argument("--startup-runs", type=int, default=15,
                        help="alternated rounds of interpreter starts (default 15)")
    parser.add_argument("--startup-only", action="store_true",
                        help="time the interpreter starts only and print them (writes no JSON)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "speed.json")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--osqp", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.rounds, args.osqp)))
        return
    with tempfile.TemporaryDirectory() as tmp:
        trees: dict[str, Path | None] = {"current": None}
        if args.baseline:
            trees["baseline"] = _baseline_tree(args.baseline, Path(tmp) / "baseline-tree")
        if args.startup_only:
            startup = measure_startup(trees, args.startup_runs, Path(tmp) / "startup")
            print(startup_summary({"startup_runs": args.startup_runs, **_startup_keys(startup)}))
            return
        per_tree: dict[str, list[dict]] = {name: [] for name in trees}
        for _ in range(args.rounds):
            for name, tree in trees.items():  # the current tree is this checkout, whatever is installed
                per_tree[name].append(_run_worker(tree or ROOT, args.replays, osqp=True))
        startup = measure_startup(trees, args.startup_runs, Path(tmp) / "startup")
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    report = {
        "command": " ".join(["benchmarks/speed.py"] + sys.argv[1:]),
        "commit": commit, "baseline": args.baseline, "rounds": args.rounds, "replays": args.replays,
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform()},
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "trees": {name: aggregate(res) for name, res in per_tree.items()},
        "startup_runs": args.startup_runs,
        **_startup_keys(startup),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = args.out.with_suffix(".json.tmp")
    tmp_out.write_text(json.dumps(report, indent=2) + "\n")
    os.replace(tmp_out, args.out)  # atomic
    print(summary(report))
    print(f"wrote {args.out}")


def summary(report: dict) -> str:
    """Plain-text digest of a report (the table of docs/speed.md is made by readme_table.py)."""
    lines = []
    for name, tree in report["trees"].items():
        for label in SCENARIOS:
            s, sim = tree[label]["step"], tree[label]["simulate"]
            line = (f"{name:8s} {label}: step {s['step_us']:.1f} us, floor {s['floor_us']:.1f} us, "
                    f"ratio {s['ratio']:.1f}x; simulate {sim['wall_ms']:.1f} ms / steps {sim['steps_ms']:.1f} ms "
                    f"= {sim['ratio']:.2f}x")
            if "osqp" in tree[label]:
                o = tree[label]["osqp"]
                line += (f"; osqp {o['step_ms']:.3f} ms/step, violation {o['max_violation']:.1e}, "
                         f"{o['max_distance_from_daqp_m']:.1e} m from daqp")
            lines.append(line)
    lines.append(startup_summary(report))
    return "\n".join(lines)


def _startup_keys(startup: dict) -> dict:
    """The report's start-up entries (``startup_s`` holds the wall medians, as before)."""
    return {"startup_s": startup["wall"], "startup_cpu_s": startup["cpu"],
            "startup_cost_s": startup["cost_wall"], "startup_cost_cpu_s": startup["cost_cpu"]}


def startup_summary(report: dict) -> str:
    """The start-up medians (ms): wall and CPU of every start, then the import costs (paired per round)."""
    runs = report.get("startup_runs")
    cpu, cost, cost_cpu = (report.get(k, {}) for k in ("startup_cpu_s", "startup_cost_s", "startup_cost_cpu_s"))
    lines = [f"start-up, medians of {runs} alternated rounds (wall, CPU):" if runs else "start-up, median wall:"]
    for k, v in report["startup_s"].items():
        lines.append(f"  {k}: {1e3 * v:.0f} ms" + (f", CPU {1e3 * cpu[k]:.0f} ms" if k in cpu else ""))
    if cost:
        lines.append("import cost, median of the per-round differences (wall, CPU):")
        for k, v in cost.items():
            lines.append(f"  {k}: {1e3 * v:.0f} ms" + (f", CPU {1e3 * cost_cpu[k]:.0f} ms" if k in cost_cpu else ""))
    return "\n".join(lines)


if __name__ == "__main__":
    main()
