"""The README starts with use and stays short; its quick start runs exactly as written.

- The quick start is the README's first ```python block. It is run as it stands, in a fresh
  interpreter in an empty folder (``MPLBACKEND=Agg``); it must exit 0, print exactly the lines
  its ``# It prints:`` comment shows, and write the figure file it saves.
- The README is at most 200 lines with one table, and its quick start at most 25 lines: a new
  feature adds a line and a pointer to a page in docs/ (the HTML comment at its top says so).
- The two commands of "Install and run" stay as they are (``.ci/run`` and other checks read them).
- Every ``<!-- book:NAME -->`` marker that a page of the book includes is in the file the page
  includes it from, once, and closed.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

# The quick start prints measured numbers (arrival time, smallest h, collision depth) and they are
# compared as printed: make portability runs this module under every BLAS kernel.
pytestmark = pytest.mark.numbers

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
OUTPUT_MARK = "# It prints:"
COMMANDS = (
    "make reproduce   # every figure and number of the paper into results/",
    "make test        # every test, the notebooks included (nbval, strict)",
)


def quick_start(text: str) -> tuple[str, list[str]]:
    """The first ```python block of ``text`` and the output lines its ``# It prints:`` comment shows."""
    found = re.search(r"^```python\n(.*?)^```$", text, re.DOTALL | re.MULTILINE)
    assert found, "README.md has no ```python block (the quick start)"
    code = found.group(1)
    lines = code.splitlines()
    assert lines.count(OUTPUT_MARK) == 1, f"the quick start needs one line {OUTPUT_MARK!r} before the output it shows"
    shown = lines[lines.index(OUTPUT_MARK) + 1:]
    assert shown and all(line.startswith("# ") for line in shown), \
        f"after {OUTPUT_MARK!r} every line of the quick start is '# ' and a printed line"
    return code, [line[2:] for line in shown]


def test_quick_start_parser() -> None:
    text = "intro\n```bash\nmake x\n```\n```python\nprint(1)\n# It prints:\n# 1\n```\n```python\nprint(2)\n```\n"
    assert quick_start(text) == ("print(1)\n# It prints:\n# 1\n", ["1"])
    with pytest.raises(AssertionError, match="no ```python block"):
        quick_start("```bash\nls\n```\n")
    with pytest.raises(AssertionError, match="needs one line"):
        quick_start("```python\nprint(1)\n```\n")


def test_the_quick_start_runs_as_written(tmp_path: Path) -> None:
    code, shown = quick_start(README.read_text(encoding="utf-8"))
    figures = re.findall(r"\.savefig\(\"([^\"]+)\"\)", code)
    assert figures, "the quick start saves a figure"
    script = tmp_path / "quick_start.py"
    script.write_text(code, encoding="utf-8")
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, f"the quick start failed (exit {done.returncode}):\n{done.stderr}"
    assert done.stderr == "", done.stderr
    assert done.stdout.splitlines() == shown, (
        "the README shows other output than the quick start prints:\n"
        f"shown:\n{chr(10).join(shown)}\nprinted:\n{done.stdout}")
    for name in figures:
        figure = tmp_path / name
        assert figure.is_file() and figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f"{name} not written as a PNG"


def test_the_readme_is_short_and_starts_with_use() -> None:
    text = README.read_text(encoding="utf-8")
    lines = text.splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines (at most 200: move sections to docs/)"
    tables = [i for i, line in enumerate(lines, 1) if re.match(r"^\|\s*-{3,}", line)]
    assert len(tables) <= 1, f"README.md has {len(tables)} tables (lines {tables}); at most one, of headline numbers"
    code, _ = quick_start(text)
    assert len(code.splitlines()) <= 25, f"the quick start has {len(code.splitlines())} lines (at most 25)"
    assert text.startswith("<!--") and "a line here and a pointer" in text.split("-->", 1)[0], \
        "the README opens with the comment that tells authors to add a line and a pointer, not a table"
    headings = re.findall(r"^## (.+)$", text, re.MULTILINE)
    assert headings[:2] == ["Install and run", "Quick start"], headings
    for command in COMMANDS:
        assert command in lines, f"README.md must keep the line {command!r}"


BOOK_INCLUDE = re.compile(r"```\{include\} (\S+)\n:start-after: <!-- book:(\w+) -->\n:end-before: <!-- /book:\2 -->\n"
                          r"((?::[\w-]+:.*\n)*)```")
LINK = re.compile(r"\]\(\s*<?([^)\s>]+)>?")


def test_every_book_include_finds_its_section() -> None:
    pages = sorted((ROOT / "book").glob("*.md"))
    found = [(page, src, name, options) for page in pages
             for src, name, options in BOOK_INCLUDE.findall(page.read_text())]
    names = {name for _, _, name, _ in found}
    assert {"results", "exact", "speed", "errata", "choices", "notebooks"} <= names, sorted(names)
    for page, src, name, options in found:
        # the book lays out the repository's files at the same paths (book/build.py)
        origin = ROOT / src
        assert origin.is_file(), f"{page.name} includes {src}, which does not exist"
        text = origin.read_text(encoding="utf-8")
        begin, end = f"<!-- book:{name} -->", f"<!-- /book:{name} -->"
        assert text.count(begin) == 1 and text.count(end) == 1 and text.index(begin) < text.index(end), \
            f"{src} must hold one {begin} ... {end} pair (included by book/{page.name})"
        # a section of a docs/ page links from docs/: its relative links start with ../ and the include
        # resolves them from there (:relative-docs: ../); else the book's page would look beside itself
        if Path(src).parent != Path("."):
            assert ":relative-docs: ../\n" in options, f"book/{page.name}: include of {src} needs :relative-docs: ../"
            section = text.split(begin, 1)[1].split(end, 1)[0]
            local = [t for t in LINK.findall(section) if not re.match(r"[A-Za-z][\w+.-]*:|#", t)]
            assert all(t.startswith("../") for t in local), \
                f"{src}, book:{name}: relative links must start with ../ (included by book/{page.name}): {local}"
    # and nothing else in the repository claims a section the book includes from elsewhere
    for md in [README, *sorted((ROOT / "docs").glob("*.md"))]:
        for name in re.findall(r"<!-- book:(\w+) -->", md.read_text(encoding="utf-8")):
            sources = {src for _, src, n, _ in found if n == name}
            assert sources == {md.relative_to(ROOT).as_posix()}, f"{md.name}: book:{name} is included from {sources}"
