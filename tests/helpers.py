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


def tree_hash(root) -> dict[str, str]:
    """``{relative path: sha256}`` of every file under ``root`` (hidden ones too; folders as "dir", a FIFO
    or another special file as "special", never opened: opening a FIFO would block).

    Equal before and after a command means the command left the tree exactly as it was.
    """
    import hashlib
    import os
    from pathlib import Path

    root = Path(root)
    out: dict[str, str] = {}
    if not root.exists():
        return out
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            out[os.path.relpath(os.path.join(dirpath, d), root)] = "dir"
        for f in filenames:
            p = Path(dirpath) / f
            out[os.path.relpath(p, root)] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "special"
    return out
