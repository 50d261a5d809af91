"""Rewrite the speed table of docs/speed.md from benchmarks/results/speed.json (written by benchmarks/speed.py).

The table sits between the lines ``<!-- speed-table:begin -->`` and ``<!-- speed-table:end -->``;
everything else on the page is left as it is. (The table lived in README.md before the README was
shortened, hence this file's name; ``--readme`` is kept as another name of ``--page``.)

    .venv/bin/python benchmarks/readme_table.py [--json benchmarks/results/speed.json] [--page docs/speed.md]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BEGIN, END = "<!-- speed-table:begin -->", "<!-- speed-table:end -->"


def _tree_rows(name: str, tree: dict) -> list[str]:
    rows = []
    for label in ("S1", "S2"):
        s, sim = tree[label]["step"], tree[label]["simulate"]
        o = tree[label].get("osqp")
        osqp = (f"{o['step_ms']:.3f} ms, {o['max_violation']:.1e}, {o['max_distance_from_daqp_m']:.1e} m"
                if o else "-")
        rows.append(f"| {name} | {label} | {s['step_us']:.1f} | {s['floor_us']:.1f} | **{s['ratio']:.1f}x** | "
                    f"{sim['wall_ms']:.1f} / {sim['steps_ms']:.1f} = {sim['ratio']:.2f}x | {osqp} |")
    return rows


def _startup_rows(title: str, wall: dict, cpu: dict) -> list[str]:
    """A start-up table: wall seconds, and CPU seconds (user + system) when the report has them."""
    if not cpu:
        return [f"| {title} | s |", "|---|---|", *(f"| `{k}` | {v:.3f} |" for k, v in wall.items())]
    return [f"| {title} | wall (s) | CPU (s) |", "|---|---|---|",
            *(f"| `{k}` | {v:.3f} | {cpu[k]:.3f} |" for k, v in wall.items())]


def table(report: dict) -> str:
    """The markdown between the markers, from one benchmark report."""
    names = {"current": f"this code ({report['commit']})", "baseline": f"before ({report['baseline']})"}
    lines = [
        f"Measured by `{report['command']}` on {report['date']} ({report['machine']['cpus']} CPUs, "
        f"Python {report['machine']['python']}); medians over {report['rounds']} rounds x "
        f"{report['replays']} replays of every step, step and floor timed alternately.",
        "",
        "| code | scenario | step (us) | floor (us) | step / floor | simulate() wall / sum of steps (ms) "
        "| osqp: median step, max violation, distance from daqp |",
        "|---|---|---|---|---|---|---|",
    ]
    for key in ("baseline", "current"):
        if key in report["trees"]:
            lines.extend(_tree_rows(names[key], report["trees"][key]))
    lines.append("")
    runs = f" of {report['startup_runs']} alternated rounds" if "startup_runs" in report else ""
    cpu = report.get("startup_cpu_s", {})
    lines.extend(_startup_rows(f"start-up (medians{runs})" if cpu else "start-up (median wall)", report["startup_s"], cpu))
    if report.get("startup_cost_s"):
        lines.append("")
        lines.extend(_startup_rows("import cost (median of the per-round differences)", report["startup_cost_s"],
                                   report.get("startup_cost_cpu_s", {})))
    return "\n".join(lines)


def rewrite(page: Path, report: dict) -> None:
    """Replace the text between the markers of ``page`` (atomically)."""
    text = page.read_text()
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        raise SystemExit(f"error: {page} must hold one {BEGIN} line followed by one {END} line")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    tmp = page.with_suffix(".md.tmp")
    tmp.write_text(f"{head}{BEGIN}\n{table(report)}\n{END}{tail}")
    os.replace(tmp, page)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "speed.json")
    parser.add_argument("--page", "--readme", dest="page", type=Path, default=ROOT / "docs" / "speed.md",
                        help="the Markdown page whose table is rewritten (default: docs/speed.md)")
    args = parser.parse_args()
    try:
        report = json.loads(args.json.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        sys.exit(f"error: cannot read benchmark results {args.json}: {exc}")
    rewrite(args.page, report)
    print(f"rewrote the speed table of {args.page} from {args.json}")


if __name__ == "__main__":
    main()
