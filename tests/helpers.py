"""Small helpers shared by the tests of bad input (imported as ``helpers``)."""

from __future__ import annotations

from cbf_lab.errors import ScenarioError


def write(tmp_path, text, name="bad.toml"):
    """Write ``text`` to ``tmp_path / name`` and return the path."""
    path = tmp_path / name
    path.write_text(text)
    return path


def assert_names(err: ScenarioError, file, key, value):
    """The error names the file, the key and the value, and carries the key."""
    msg = str(err)
    assert str(file) in msg, msg
    assert key in msg, msg
    assert repr(value) in msg, msg
    assert err.key == key
