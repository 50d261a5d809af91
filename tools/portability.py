"""Run the notebooks (strict nbval) and the tests that compare numbers under several CPU kernels.

    .venv/bin/python tools/portability.py            # every kernel this CPU can run (make portability)
    .venv/bin/python tools/portability.py --list     # what would run, and why the rest is skipped
    .venv/bin/python tools/portability.py --only Haswell,numpy-baseline

Students run the course on Intel, AMD and Apple machines. Which BLAS kernel OpenBLAS picks
depends on the CPU, and so does which SIMD loops numpy dispatches to; both change the last
bits of a float result. What is stored (notebook outputs, test references) must not depend on
them (see CONVENTIONS.md, "Numbers across machines"). This script proves it on one machine by
forcing the other kernels:

- ``machine``: the machine's own settings, as ``make test`` runs;
- one run per OpenBLAS core type (``OPENBLAS_CORETYPE``: Prescott, Nehalem, Sandybridge, Haswell,
  Zen, SkylakeX), skipped, with a line saying why, when the CPU lacks its instructions, when
  OpenBLAS would load a kernel already run under another name (this build runs Zen on its
  Haswell kernel), or when numpy's BLAS is not OpenBLAS (Apple's Accelerate, MKL);
- ``numpy-baseline``: numpy's optional SIMD loops switched off (``NPY_DISABLE_CPU_FEATURES``).

Off x86 (Apple silicon, ARM) there is no kernel to choose: it says so and runs once. Each run is
``pytest --nbval`` over ``notebooks/`` plus ``pytest -m numbers`` over ``tests/``. It takes about
half an hour. It is not part of ``make test`` (CI keeps the machine's own OpenBLAS settings,
which some machines pin for correctness; a pinned ``OPENBLAS_CORETYPE`` is reported).
Each pytest run's whole output goes to ``.portability/RUN-PART.log``.
Exit status: 0 when every run passed, 1 when one failed, 2 for a bad argument.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: Each pytest run's whole output, one file per (run, part); overwritten by the next call.
LOGS = ROOT / ".portability"

#: OpenBLAS core types to force, with the /proc/cpuinfo flags each kernel needs (Linux names:
#: SSE3 is "pni"). Prescott is the oldest x86-64 kernel, SkylakeX the AVX-512 one.
CORE_TYPES: dict[str, tuple[str, ...]] = {
    "Prescott": ("sse2", "pni"),
    "Nehalem": ("sse4_2", "popcnt"),
    "Sandybridge": ("avx",),
    "Haswell": ("avx2", "fma"),
    "Zen": ("avx2", "fma"),
    "SkylakeX": ("avx512f", "avx512cd", "avx512bw", "avx512dq", "avx512vl"),
}

#: What a child process prints about the kernels it runs on (one line, ``|``-separated).
PROBE = r"""
import ctypes, glob, os, sys
import numpy as np
try:
    from numpy._core._multiarray_umath import __cpu_baseline__ as base, __cpu_dispatch__ as disp, __cpu_features__ as feat
except ImportError:
    base, disp, feat = [], [], {}
here = os.path.dirname(np.__file__)
libs = glob.glob(os.path.join(here, os.pardir, "numpy.libs", "*openblas*")) + glob.glob(os.path.join(here, ".dylibs", "*openblas*"))
core = "not-openblas"
for lib in libs:
    for sym in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename64_", "openblas_get_corename"):
        fn = getattr(ctypes.CDLL(lib), sym, None)
        if fn is not None:
            fn.restype = ctypes.c_char_p
            core = fn().decode()
            break
    if core != "not-openblas":
        break
a = np.random.default_rng(0).random((200, 200))
np.linalg.solve(a, a @ a)  # exercises the gemm and getrf kernels: an unsupported instruction dies here
print(core, " ".join(d for d in disp if feat.get(d)), " ".join(disp), sep="|")
"""


@dataclass
class Run:
    """One configuration: its name, the environment it adds, and what became of it."""

    name: str
    env: dict[str, str]
    kernel: str = "?"
    skipped: str = ""
    results: list[str] = field(default_factory=list)
    failed: bool = False
    seconds: float = 0.0


def cpu_flags(cpuinfo: str) -> set[str] | None:
    """The CPU's feature flags from the text of ``/proc/cpuinfo`` (None when it lists none)."""
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("flags", "Features"):
            return set(value.split())
    return None


def probe(env: dict[str, str]) -> tuple[str, list[str], list[str]] | str:
    """Start a Python with ``env`` added; ``(openblas kernel, numpy SIMD targets on, all targets)``,
    or a string saying why it could not run (e.g. killed by SIGILL: the CPU lacks an instruction)."""
    done = subprocess.run([sys.executable, "-c", PROBE], env={**os.environ, **env}, capture_output=True, text=True,
                          timeout=120)
    if done.returncode != 0:
        why = f"signal {-done.returncode}" if done.returncode < 0 else f"exit {done.returncode}"
        tail = (done.stderr.strip().splitlines() or [""])[-1]
        return f"a Python with {env} does not start ({why}{': ' + tail if tail else ''})"
    core, on, targets = done.stdout.strip().split("|")
    return core, on.split(), targets.split()


def plan(machine: str, flags: set[str] | None, pinned: str | None) -> tuple[list[Run], list[str]]:
    """The runs for this machine, and the lines to print before them.

    Parameters
    ----------
    machine : str
        ``platform.machine()``, e.g. ``"x86_64"``, ``"arm64"``.
    flags : set of str or None
        The CPU's flags (:func:`cpu_flags`); None when unknown (not Linux): each core type is then
        tried, and one that does not start is skipped.
    pinned : str or None
        ``OPENBLAS_CORETYPE`` as the machine sets it.

    Returns
    -------
    runs : list of Run
        ``machine`` first, then the core types, then ``numpy-baseline``.
    notes : list of str
    """
    notes = []
    if pinned:
        notes.append(f"this machine pins OPENBLAS_CORETYPE={pinned} (kept in the 'machine' run, replaced in the others)")
    runs = [Run("machine", {})]
    if machine.lower() not in ("x86_64", "amd64", "i686", "x86"):
        notes.append(f"{machine}: OpenBLAS has no kernel to choose here (and on macOS numpy may use Accelerate); "
                     "the OpenBLAS core types cannot be varied, so they are not run")
    else:
        for core, needs in CORE_TYPES.items():
            run = Run(core, {"OPENBLAS_CORETYPE": core})
            lacking = [f for f in needs if flags is not None and f not in flags]
            if lacking:
                run.skipped = f"this CPU cannot run it (no {', '.join(lacking)})"
            runs.append(run)
    runs.append(Run("numpy-baseline", {"NPY_DISABLE_CPU_FEATURES": ""}))
    return runs, notes


def pytest_commands() -> list[tuple[str, list[str]]]:
    """The two pytest runs of each configuration: the notebooks (strict nbval) and ``-m numbers``
    (without the ``slow`` wheel build, whose numbers are those of the same code installed)."""
    base = [sys.executable, "-m", "pytest", "-W", "error", "-q", "-p", "no:cacheprovider"]
    return [("notebooks", [*base, "--nbval", "--nbval-current-env", "--nbval-sanitize-with",
                           "tests/nbval_sanitize.cfg", "notebooks"]),
            ("tests -m numbers", [*base, "-m", "numbers and not slow", "tests"])]


def last_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1].strip("= ") if lines else "(no output)"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="tools/portability.py", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("--list", action="store_true", help="print the plan and exit")
    parser.add_argument("--only", default=None, help="comma-separated run names (machine, Haswell, numpy-baseline, ...)")
    args = parser.parse_args(argv)

    flags = None
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        flags = cpu_flags(cpuinfo.read_text(errors="replace"))
    runs, notes = plan(platform.machine(), flags, os.environ.get("OPENBLAS_CORETYPE"))
    if args.only is not None:
        wanted = [w.strip() for w in args.only.split(",") if w.strip()]
        unknown = sorted(set(wanted) - {r.name for r in runs})
        if unknown:
            print(f"error: --only: no run named {', '.join(unknown)} here; choose from "
                  f"{', '.join(r.name for r in runs)}", file=sys.stderr)
            return 2
        runs = [r for r in runs if r.name in wanted]
    for line in notes:
        print(f"portability: {line}")

    seen: dict[str, str] = {}
    for run in runs:
        if run.skipped:
            continue
        if "NPY_DISABLE_CPU_FEATURES" in run.env:
            found = probe({})
            if isinstance(found, str):
                run.skipped = found
                continue
            run.env["NPY_DISABLE_CPU_FEATURES"] = " ".join(found[1])
            if not found[1]:
                run.skipped = "numpy dispatches to no optional SIMD loop on this CPU (already the 'machine' run)"
                continue
        found = probe(run.env)
        if isinstance(found, str):
            run.skipped = f"this CPU cannot run it: {found}"
            continue
        run.kernel = found[0]
        key = f"{run.kernel}|{' '.join(found[1])}"
        if run.name != "machine" and "OPENBLAS_CORETYPE" in run.env and run.kernel == "not-openblas":
            run.skipped = "numpy's BLAS is not OpenBLAS here, so OPENBLAS_CORETYPE changes nothing"
        elif key in seen:
            run.skipped = f"loads the same kernels as '{seen[key]}' (OpenBLAS {run.kernel}), already run"
        else:
            seen[key] = run.name

    for run in runs:
        shown = " ".join(f"{k}={v}" for k, v in run.env.items()) or "(own settings)"
        print(f"portability: {run.name:15s} {shown}: "
              + (f"skipped: {run.skipped}" if run.skipped else f"OpenBLAS kernel {run.kernel}"), flush=True)
    if args.list:
        return 0

    for run in runs:
        if run.skipped:
            continue
        t0 = time.perf_counter()
        for label, cmd in pytest_commands():
            print(f"portability: {run.name}: {label} ...", flush=True)
            done = subprocess.run(cmd, cwd=ROOT, env={**os.environ, "MPLBACKEND": "Agg", **run.env},
                                  capture_output=True, text=True)
            summary = last_line(done.stdout)
            run.results.append(f"{label}: {summary}")
            log = LOGS / f"{run.name}-{label.split()[0]}.log"
            LOGS.mkdir(exist_ok=True)
            log.write_text(f"$ {' '.join(f'{k}={v}' for k, v in run.env.items())} {' '.join(cmd)}\n\n"
                           f"{done.stdout}\n{done.stderr}")
            if done.returncode != 0:
                run.failed = True
                failures = [ln for ln in done.stdout.splitlines() if ln.startswith(("FAILED", "ERROR"))]
                print("\n".join(failures[:20]) or done.stdout[-3000:] + done.stderr[-2000:], flush=True)
                print(f"portability: the whole output is in {log.relative_to(ROOT)}", flush=True)
        run.seconds = time.perf_counter() - t0

    print("\nportability: summary")
    for run in runs:
        what = f"skipped ({run.skipped})" if run.skipped else (
            f"{'FAILED' if run.failed else 'passed'} on OpenBLAS {run.kernel}, {run.seconds:.0f} s: " + "; ".join(run.results))
        print(f"  {run.name:15s} {what}")
    ran = [r for r in runs if not r.skipped]
    print(f"portability: {sum(not r.failed for r in ran)} of {len(ran)} runs passed")
    return 1 if any(r.failed for r in ran) else 0


if __name__ == "__main__":
    sys.exit(main())
