"""Every notebook ends the same way (issue 23, item 5): a time under the title, a recap mapped to the
learning goals, a three-question self-check quiz, a common-pitfalls box and a pointer to the next notebook,
then the author's asserts under their own heading, last, in a cell tagged ``author-checks``."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))


def _source(cell: dict) -> str:
    return "".join(cell["source"])


def _first_index(cells: list[dict], head: str) -> int:
    found = [i for i, c in enumerate(cells) if c["cell_type"] == "markdown" and _source(c).startswith(head)]
    assert found, f"no markdown cell starts with {head!r}"
    return found[0]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_every_notebook_has_its_ending(path: Path) -> None:
    cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
    title = _source(cells[0]).split("\n")
    assert any(re.fullmatch(r"\*About \d+ min\.\*", line.strip()) for line in title[1:4]), \
        f"{path.name}: no '*About N min.*' line under the title"
    order = [_first_index(cells, head) for head in
             ("## Recap", "## Quiz (self-check, not graded)", "## Common pitfalls", "**Next:**", "## Author's checks")]
    assert order == sorted(order), f"{path.name}: the ending's sections are out of order: {order}"
    recap, quiz, pitfalls, nxt, heading = (_source(cells[i]) for i in order)
    assert recap.count("\n- ") >= 2, f"{path.name}: the recap has fewer than two bullets"
    assert quiz.count("<details><summary>Answer</summary>") == 3 == quiz.count("</details>"), \
        f"{path.name}: the quiz needs three questions, each with its answer in <details>"
    assert any(line.startswith(">") for line in pitfalls.split("\n")[1:]), f"{path.name}: the pitfalls are not a box (blockquote)"
    for link in re.findall(r"\]\(([^)]+\.ipynb)\)", nxt):
        assert (path.parent / link).is_file(), f"{path.name}: 'Next' links to a missing notebook {link}"
    last = cells[-1]
    assert order[-1] == len(cells) - 2 and last["cell_type"] == "code", \
        f"{path.name}: the author's checks must be the last cell, right after their heading"
    assert "author-checks" in last.get("metadata", {}).get("tags", []) and _source(last).startswith("# Checks")
