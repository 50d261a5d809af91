"""Time ``course grade FOLDER --csv --jobs N`` on a class of N copies of notebook 02 (run by hand).

    .venv/bin/python benchmarks/grade_class.py [--copies 60] [--jobs 2] [--notebook 02]

The copies are the instructor's solution (every exercise is harvested and judged: the slowest
case), named ``studentNN__02_rc_esdf.ipynb``. Prints the wall time, the time per submission and
the sandbox level; the issue's target is 60 submissions of 02 in at most 10 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--copies", type=int, default=60)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--notebook", default="02")
    args = parser.parse_args()
    source = next((ROOT / "notebooks").glob(f"{args.notebook}_*.ipynb"))
    with tempfile.TemporaryDirectory(prefix="cbf-bench-") as tmp:
        folder = Path(tmp) / "class"
        folder.mkdir()
        for i in range(args.copies):
            shutil.copy(source, folder / f"student{i + 1:02d}__{source.name}")
        out = Path(tmp) / "grades.csv"
        started = time.monotonic()
        proc = subprocess.run([sys.executable, "-m", "cbf_lab", "course", "grade", str(folder), "--csv", str(out),
                               "--jobs", str(args.jobs)], cwd=ROOT, capture_output=True, text=True)
        wall = time.monotonic() - started
        with open(out, encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
        feedback = {p.name.split("__")[0]: p.read_text(encoding="utf-8")
                    for p in (Path(tmp) / "grades_feedback").glob("*.md")}
    for row in rows:
        if row["total"] != row["max"]:
            print(f"not full marks: {row['student']} {row['total']}/{row['max']} {row['status']} {row['reason']}")
            print("\n".join(line for line in feedback.get(row["student"], "").splitlines() if line.startswith("| 0")))
    full = sum(r["total"] == r["max"] for r in rows)
    print(proc.stdout.strip().splitlines()[0] if proc.stdout else proc.stderr[-500:])
    print(f"{args.copies} copies of notebook {args.notebook}, --jobs {args.jobs}: {wall:.0f} s wall "
          f"({wall / args.copies:.1f} s per submission), {full}/{len(rows)} with full marks, exit {proc.returncode}")
    return 0 if proc.returncode == 0 and full == len(rows) == args.copies else 1


if __name__ == "__main__":
    raise SystemExit(main())
