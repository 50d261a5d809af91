"""The committed notebooks are fresh: every code cell executed, in order, with no stale output.

nbval (run by `make test` with --nbval, strict) replays each notebook and compares outputs,
but a cell with no execution count is never compared, so an unexecuted notebook would pass
vacuously. These checks close that gap.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("[0-9][0-9]_*.ipynb"))


def test_there_are_notebooks() -> None:
    assert len(NOTEBOOKS) >= 9, [p.name for p in NOTEBOOKS]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_executed_in_order(path: Path) -> None:
    nb = json.loads(path.read_text())
    counts = [c.get("execution_count") for c in nb["cells"] if c["cell_type"] == "code"]
    assert counts, f"{path.name} has no code cells"
    assert None not in counts, f"{path.name}: unexecuted code cells; run tools/run_notebooks.py"
    assert counts == list(range(1, len(counts) + 1)), f"{path.name}: execution counts {counts} not 1..n"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_clean_outputs(path: Path) -> None:
    nb = json.loads(path.read_text())
    for i, cell in enumerate(nb["cells"]):
        if cell["cell_type"] != "code":
            continue
        for out in cell.get("outputs", []):
            blob = json.dumps(out)
            assert out.get("output_type") != "error", f"{path.name} cell {i}: stored an error"
            assert not (out.get("output_type") == "stream" and out.get("name") == "stderr"), (
                f"{path.name} cell {i}: stderr output (a warning?) {blob[:200]}"
            )
            assert not re.search(r" at 0x[0-9a-f]{6,}", blob), f"{path.name} cell {i}: memory address in output"
            assert "image/svg+xml" not in out.get("data", {}), f"{path.name} cell {i}: SVG output (use PNG)"
            assert "/work/" not in blob and "/home/" not in blob, f"{path.name} cell {i}: absolute path in output"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_structure(path: Path) -> None:
    """Learning goals first, a Checks cell last (the series' conventions)."""
    nb = json.loads(path.read_text())
    first_md = next(c for c in nb["cells"] if c["cell_type"] == "markdown")
    assert "learning goals" in "".join(first_md["source"]).lower(), f"{path.name}: no learning goals up front"
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    last = "".join(code[-1]["source"])
    assert "assert" in last and "Checks" in last, f"{path.name}: the last code cell is not a Checks cell with asserts"
