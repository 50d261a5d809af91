"""tools/portability.py (make portability): which kernels it runs, which it skips and why.

The half-hour run itself is by hand (CONVENTIONS.md); these tests check its plan and that every
test module comparing floats is in it (the ``numbers`` marker).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
import portability  # noqa: E402

AVX512 = "fpu sse2 pni ssse3 sse4_1 sse4_2 popcnt avx avx2 fma avx512f avx512cd avx512bw avx512dq avx512vl"
AVX2 = "fpu sse2 pni ssse3 sse4_1 sse4_2 popcnt avx avx2 fma"


def test_cpu_flags_reads_proc_cpuinfo_text():
    text = f"processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: {AVX2}\n\nprocessor\t: 1\nflags\t\t: {AVX2}\n"
    assert portability.cpu_flags(text) == set(AVX2.split())
    assert portability.cpu_flags("Features\t: fp asimd aes\n") == {"fp", "asimd", "aes"}  # ARM's spelling
    assert portability.cpu_flags("processor : 0\n") is None


def test_plan_on_an_avx512_machine_runs_every_core_type():
    runs, notes = portability.plan("x86_64", set(AVX512.split()), None)
    assert [r.name for r in runs] == ["machine", *portability.CORE_TYPES, "numpy-baseline"]
    assert not any(r.skipped for r in runs) and notes == []
    assert {r.env.get("OPENBLAS_CORETYPE") for r in runs[1:-1]} == set(portability.CORE_TYPES)
    assert "NPY_DISABLE_CPU_FEATURES" in runs[-1].env


def test_plan_skips_a_core_type_the_cpu_cannot_run_and_says_why():
    runs, _ = portability.plan("x86_64", set(AVX2.split()), None)
    skipped = {r.name: r.skipped for r in runs if r.skipped}
    assert list(skipped) == ["SkylakeX"]
    assert "avx512f" in skipped["SkylakeX"] and "cannot run" in skipped["SkylakeX"]
    runs, _ = portability.plan("x86_64", {"sse2", "pni"}, None)
    assert [r.name for r in runs if not r.skipped] == ["machine", "Prescott", "numpy-baseline"]


def test_plan_off_x86_runs_once_and_says_it_cannot_vary_the_kernel():
    runs, notes = portability.plan("arm64", None, None)
    assert [r.name for r in runs] == ["machine", "numpy-baseline"]
    assert any("cannot be varied" in n for n in notes)


def test_plan_names_a_pinned_core_type():
    _, notes = portability.plan("x86_64", set(AVX512.split()), "Haswell")
    assert any("pins OPENBLAS_CORETYPE=Haswell" in n for n in notes)


def test_list_prints_the_plan_and_refuses_an_unknown_run():
    done = subprocess.run([sys.executable, str(ROOT / "tools" / "portability.py"), "--list"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert re.search(r"^portability: machine\s", done.stdout, re.M)
    assert re.search(r"^portability: numpy-baseline\s", done.stdout, re.M)
    bad = subprocess.run([sys.executable, str(ROOT / "tools" / "portability.py"), "--only", "Pentium4"],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "Pentium4" in bad.stderr


FLOAT_COMPARISON = re.compile(r"assert_allclose|np\.allclose|np\.isclose|pytest\.approx|assert_array_almost_equal")


@pytest.mark.parametrize("path", sorted(p for p in (ROOT / "tests").glob("test_*.py") if p.name != Path(__file__).name),
                         ids=lambda p: p.name)
def test_every_module_that_compares_floats_is_marked_numbers(path):
    """A module with a float comparison that make portability would not run is a hole in its proof."""
    text = path.read_text()
    if FLOAT_COMPARISON.search(text):
        assert re.search(r"^pytestmark = .*pytest\.mark\.numbers", text, re.M), f"{path.name}: add pytestmark = pytest.mark.numbers"
