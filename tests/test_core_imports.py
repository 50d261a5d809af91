"""The core stays small: ``import cbf_lab`` and a simulation load no notebook or plotting library.

The core (numpy, scipy, qpsolvers, shapely) is what ``pip install cbf-lab`` needs; matplotlib is
loaded only when figures are drawn (``cbf_lab.output.plotting``), ipywidgets and IPython only by
the explorer panels (``cbf_lab.panels``) and the notebook helpers (``cbf_lab.course``). Each probe
runs in a fresh interpreter, because this pytest process has long imported matplotlib. The same
probe runs in the wheel-install test's fresh venv (tests/test_wheel_install.py).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

#: Top-level packages the core must not import (the notebooks' and the figures' libraries).
NOT_IN_CORE = ("matplotlib", "ipywidgets", "jupyterlab", "IPython")

#: Run by ``python -c``: import the core, simulate 2 s of S1 and S2, print what got imported.
#: The last line of its stdout is a JSON object {"file": cbf_lab.__file__, "loaded": [...]}.
CORE_PROBE = f"""
import dataclasses, json, sys
import cbf_lab, cbf_lab.cli, cbf_lab.study.runner, cbf_lab.output.report
from cbf_lab import load_params, load_scenario, simulate
for name in ("single_integrator", "unicycle"):
    params = dataclasses.replace(load_params("paper", name), t_max=2.0)
    rec = simulate(load_scenario(name), params)
    assert rec.t.shape == (21,), rec.t.shape
loaded = sorted({{m.split(".")[0] for m in sys.modules}} & set({NOT_IN_CORE!r}))
print(json.dumps({{"file": cbf_lab.__file__, "loaded": loaded}}))
"""

#: Imports that must load a given library: they show that the probe sees what it looks for.
POSITIVE_CONTROLS = {"cbf_lab.output.plotting": "matplotlib", "cbf_lab.panels.scenario": "ipywidgets"}


def run_probe(python: str, code: str, cwd: str | None = None, env: dict[str, str] | None = None) -> dict:
    """Run ``python -c code`` and parse the JSON object on the last line of its stdout."""
    proc = subprocess.run([python, "-c", code], capture_output=True, text=True, cwd=cwd, env=env, timeout=300)
    assert proc.returncode == 0, f"probe failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_core_import_and_simulate_load_no_notebook_or_plotting_library() -> None:
    result = run_probe(sys.executable, CORE_PROBE)
    assert result["loaded"] == [], f"the core imported {result['loaded']}"


@pytest.mark.parametrize("module, library", POSITIVE_CONTROLS.items())
def test_probe_sees_a_library_that_is_imported(module: str, library: str) -> None:
    code = (f"import json, sys, {module}\n"
            f"print(json.dumps({{'loaded': sorted({{m.split('.')[0] for m in sys.modules}} & set({NOT_IN_CORE!r}))}}))")
    assert library in run_probe(sys.executable, code)["loaded"]


# --------------------------------------------------------------------------- start-up
#: Libraries a plain ``import cbf_lab`` must not load: the notebooks' and figures' ones, scipy
#: (the deadlock detector's NNLS and qpsolvers' sparse matrices), shapely (exact clearance,
#: outlines, some input checks), qpsolvers (every backend but daqp) and daqp (the first solve).
NOT_AT_IMPORT = (*NOT_IN_CORE, "scipy", "shapely", "qpsolvers", "daqp")

#: cbf_lab modules that a paper simulation (sampled CBF, no escape, no figures) never uses.
NOT_ON_SIMULATE_PATH = (
    "cbf_lab.cli", "cbf_lab.course", "cbf_lab.panels", "cbf_lab.output", "cbf_lab.study", "cbf_lab.errata",
    "cbf_lab.barriers.exact_cbf", "cbf_lab.liveness.tangent", "cbf_lab.liveness.perturb",
    "cbf_lab.liveness.planner", "cbf_lab.study.bakeoff", "cbf_lab.study.deadlock_scenarios",
)

#: Modules (standard library and numpy's own) that `import cbf_lab` must not add to what
#: `import numpy` loads: only saving, reading, writing results or an error message needs them.
NOT_AT_IMPORT_STDLIB = ("importlib.resources", "zipfile", "json", "difflib", "shutil", "tempfile", "signal",
                        "numpy.typing")

#: Run by ``python -c`` after the statements in ``{code}``: the modules really executed (a lazy
#: stand-in of :func:`cbf_lab.lazy.lazy_import` that nothing has touched yet is left out).
MODULES_PROBE = """
import json, sys
{code}
modules = sorted(n for n, m in list(sys.modules.items()) if type(m).__name__ != "_LazyModule")
print(json.dumps({{"modules": modules}}))
"""

FROM_LINE = "from cbf_lab import simulate, load_scenario, load_params"


def modules_after(code: str) -> set[str]:
    """The modules loaded in a fresh interpreter (this one's environment) after running ``code``."""
    return set(run_probe(sys.executable, MODULES_PROBE.format(code=code))["modules"])


def _under(modules: set[str], prefixes: tuple[str, ...]) -> list[str]:
    """Which of ``prefixes`` (packages or modules) have a module in ``modules``."""
    return sorted(p for p in prefixes if any(m == p or m.startswith(p + ".") for m in modules))


@pytest.fixture(scope="module")
def numpy_modules() -> set[str]:
    return modules_after("import numpy")


@pytest.mark.parametrize("code", ["import cbf_lab", FROM_LINE])
def test_import_loads_no_optional_library_and_no_module_a_simulation_does_not_use(code: str, numpy_modules) -> None:
    loaded = modules_after(code)
    assert "cbf_lab.simulation" in loaded and "cbf_lab.liveness.detector" in loaded  # the probe sees cbf_lab's
    assert _under(loaded, NOT_AT_IMPORT) == [], f"{code!r} loaded {_under(loaded, NOT_AT_IMPORT)}"
    assert _under(loaded, NOT_ON_SIMULATE_PATH) == [], f"{code!r} loaded {_under(loaded, NOT_ON_SIMULATE_PATH)}"
    extra = sorted((loaded - numpy_modules) & set(NOT_AT_IMPORT_STDLIB))
    assert extra == [], f"{code!r} loaded {extra} beyond what `import numpy` loads"


def _cli_probe(scenario: str, out: str, *flags: str) -> str:
    path = f"cbf_lab/data/scenarios/{scenario}.toml"
    return (f"import cbf_lab, pathlib\n"
            f"from cbf_lab.cli import main\n"
            f"scenario = pathlib.Path(cbf_lab.__file__).parent.parent / {path!r}\n"
            f"assert main(['simulate', str(scenario), '--out', {out!r}, *{list(flags)!r}]) == 0")


@pytest.mark.parametrize("scenario", ["single_integrator", "unicycle"])
def test_cli_simulate_without_figures_loads_no_plotting_no_qpsolvers(scenario: str, tmp_path) -> None:
    """``python -m cbf_lab simulate S --no-figures`` with daqp: no matplotlib, no qpsolvers, no escape.

    shapely is loaded (the check that the L's two rectangles make up its polygon, on loading
    either scenario); scipy only on S2, whose deadlock detector runs an NNLS
    (:func:`cbf_lab.liveness.detector.in_kkt_cone`) when the robot stalls with an active slack.
    """
    loaded = modules_after(_cli_probe(scenario, str(tmp_path / "out"), "--no-figures"))
    assert (tmp_path / "out" / f"{scenario}.npz").is_file()
    libraries = (*NOT_IN_CORE, "qpsolvers") + (("scipy",) if scenario == "single_integrator" else ())
    assert _under(loaded, libraries) == [], f"the CLI loaded {_under(loaded, libraries)}"
    assert "daqp" in loaded and "cbf_lab.cli" in loaded
    assert _under(loaded, tuple(p for p in NOT_ON_SIMULATE_PATH if p != "cbf_lab.cli")) == []


@pytest.mark.parametrize("code, module", [
    ("from cbf_lab.liveness import make_escape, ESCAPES", "cbf_lab.liveness.planner"),
    ("import cbf_lab, dataclasses\n"
     "p = dataclasses.replace(cbf_lab.load_params('paper', 'single_integrator'), t_max=0.3)\n"
     "cbf_lab.simulate(cbf_lab.load_scenario('single_integrator'), p, cbf='exact')", "cbf_lab.barriers.exact_cbf"),
])
def test_probe_sees_a_module_loaded_on_first_use(code: str, module: str) -> None:
    assert module in modules_after(code)
