"""Prose that cannot drift from its outputs: every number a notebook's text states is accounted for.

A number in a markdown cell is one of three kinds:

* **printed by the run**: it appears in the notebook's own stored outputs (strict nbval reruns every
  notebook and compares those outputs, so a number that a run changes fails there first, and then
  here, once the prose no longer matches);
* **a fixed fact**: a parameter, a paper's value, an equation or section number, listed with its reason
  in ``tests/prose/NN.toml`` (``[numbers] "0.1" = "the paper's step dt, s"``);
* **generated**: the sentence is written by a code cell (``IPython.display.Markdown``), so it is an output.

Anything else, a run's number typed into the text, fails this test with the cell and the number.
The numbers looked at: decimals (``0.166``), and integers written with a unit or a ratio
(``147x``, ``12 ms``, ``95 %``, ``5.8 s``). Inline and display math (``$...$``) is skipped: it states
equations, whose constants are in the paper. Small integers without a unit (counts, cell numbers,
notebook numbers) are not looked at.
"""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
PROSE = Path(__file__).resolve().parent / "prose"

#: A decimal, or an integer followed by a unit or a ratio sign.
NUMBER = re.compile(r"(?<![\w.\-/#])(\d+\.\d+|\d+(?=\s?(?:x\b|×|ms\b|µs\b|%|s\b|m\b|m/s\b|rad\b)))(?![\w.]*\d)")
MATH = re.compile(r"\$\$.*?\$\$|\$[^$\n]*\$", re.S)
CODE = re.compile(r"```.*?```|`[^`\n]*`", re.S)
LINK = re.compile(r"\]\([^)]*\)|https?://\S+")


def _numbers_in(text: str) -> list[str]:
    text = LINK.sub(" ", CODE.sub(" ", MATH.sub(" ", text)))
    return [m.group(1) for m in NUMBER.finditer(text)]


def _canonical(s: str) -> str:
    """'0.50' and '0.5' are the same number; '12' and '12.0' too."""
    try:
        return repr(float(s))
    except ValueError:
        return s


def _output_text(nb: dict) -> str:
    parts: list[str] = []
    for cell in nb["cells"]:
        if cell["cell_type"] != "code":
            continue
        parts.append("".join(cell["source"]))
        for out in cell.get("outputs", []):
            if "text" in out:
                parts.append("".join(out["text"]))
            for kind in ("text/plain", "text/markdown", "text/html"):
                if kind in out.get("data", {}):
                    parts.append("".join(out["data"][kind]))
    return "\n".join(parts)


def _allowed(stem: str) -> dict[str, str]:
    path = PROSE / f"{stem[:2]}.toml"
    if not path.is_file():
        return {}
    with path.open("rb") as f:
        table = tomllib.load(f).get("numbers", {})
    for key, why in table.items():
        assert isinstance(why, str) and why.strip(), f"{path.name}: number {key!r} needs a reason"
    return {_canonical(k): v for k, v in table.items()}


def unaccounted(path: Path) -> list[tuple[int, str]]:
    """(cell index, number) of every markdown number neither printed, listed, nor generated."""
    nb = json.loads(path.read_text(encoding="utf-8"))
    printed = {_canonical(n) for n in re.findall(r"\d+\.\d+|\d+", _output_text(nb))}
    allowed = _allowed(path.stem)
    missing = []
    for i, cell in enumerate(nb["cells"]):
        if cell["cell_type"] != "markdown":
            continue
        for n in _numbers_in("".join(cell["source"])):
            c = _canonical(n)
            if c not in printed and c not in allowed:
                missing.append((i, n))
    return missing


def test_the_number_pattern_finds_what_it_should():
    text = "It took 0.166 ms, 147x faster, at t = 5.8 s; see $\\alpha = 0.5$ and `dt = 0.1`, cell 12."
    assert _numbers_in(text) == ["0.166", "147", "5.8"]


def test_a_typed_run_number_is_caught(tmp_path):
    nb = {"cells": [
        {"cell_type": "code", "source": ["print(0.215)"], "outputs": [{"output_type": "stream", "text": ["0.215\n"]}]},
        {"cell_type": "markdown", "source": ["The step takes 0.166 ms (the table: 0.215 ms)."]},
    ]}
    path = tmp_path / "99_fake.ipynb"
    path.write_text(json.dumps(nb), encoding="utf-8")
    assert unaccounted(path) == [(1, "0.166")]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_every_number_in_the_prose_is_printed_or_a_listed_fact(path):
    missing = unaccounted(path)
    assert not missing, (
        f"{path.name}: numbers in the text that no output prints and tests/prose/{path.stem[:2]}.toml does not "
        f"list (cell, number): {missing}; print them from code, or list a fixed fact with its reason")
