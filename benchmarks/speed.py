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
* **import**: ``python -c "import cbf_lab"`` beside ``python -c pass`` (median wall of several
  alternated runs), and ``python -m cbf_lab simulate <S2> --no-figures`` wall time.

With ``--baseline REF`` the package at git commit REF (extracted with ``git archive``) is
measured in the same run: workers for the current code and for REF alternate, round by
round, so a slow spell of this shared machine falls on both.

    .venv/bin/python benchmarks/speed.py [--rounds N] [--baseline REF] [--out benchmarks/results/speed.json]
    .venv/bin/python benchmarks/readme_table.py     # README's speed table from the JSON

Timings are wall clock; the JSON keeps every median, the machine and the command.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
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
    from cbf_lab.simulate import make_cbf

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


def _wall(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, capture_output=True, cwd=tempfile.gettempdir())
    return time.perf_counter() - t0


def measure_startup(trees: dict[str, Path | None], runs: int, out_dir: Path) -> dict:
    """Median wall (s) of ``python -c pass``, ``import cbf_lab`` per tree and the --no-figures CLI."""
    py = sys.executable
    s2 = str(ROOT / "cbf_lab" / "data" / "scenarios" / "unicycle.toml")
    walls: dict[str, list[float]] = {"python -c pass": []}
    for _ in range(runs):
        walls["python -c pass"].append(_wall([py, "-c", "pass"], _env(None)))
        walls.setdefault("python -c 'import numpy'", []).append(_wall([py, "-c", "import numpy"], _env(None)))
        for name, tree in trees.items():
            walls.setdefault(f"import cbf_lab ({name})", []).append(_wall([py, "-c", "import cbf_lab"], _env(tree)))
        walls.setdefault("cli simulate S2 --no-figures (current)", []).append(
            _wall([py, "-m", "cbf_lab", "simulate", s2, "--out", str(out_dir), "--no-figures"], _env(None)))
    return {k: statistics.median(v) for k, v in walls.items()}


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
    parser.add_argument("--startup-runs", type=int, default=9, help="alternated interpreter starts (default 9)")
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
            trees["baseline"] = _baseline_tree(args.baseline, Path(tmp))
        per_tree: dict[str, list[dict]] = {name: [] for name in trees}
        for _ in range(args.rounds):
            for name, tree in trees.items():
                per_tree[name].append(_run_worker(tree, args.replays, osqp=True))
        startup = measure_startup(trees, args.startup_runs, Path(tmp) / "cli")
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    report = {
        "command": " ".join(["benchmarks/speed.py"] + sys.argv[1:]),
        "commit": commit, "baseline": args.baseline, "rounds": args.rounds, "replays": args.replays,
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "platform": platform.platform()},
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "trees": {name: aggregate(res) for name, res in per_tree.items()},
        "startup_s": startup,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = args.out.with_suffix(".json.tmp")
    tmp_out.write_text(json.dumps(report, indent=2) + "\n")
    os.replace(tmp_out, args.out)  # atomic
    print(summary(report))
    print(f"wrote {args.out}")


def summary(report: dict) -> str:
    """Plain-text digest of a report (the README table is made by readme_table.py)."""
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
    lines.extend(f"{k}: {1e3 * v:.0f} ms" for k, v in report["startup_s"].items())
    return "\n".join(lines)


if __name__ == "__main__":
    main()
