"""Execute notebooks top to bottom in a fresh kernel and store their outputs in place.

    .venv/bin/python tools/run_notebooks.py                 # every notebook in notebooks/
    .venv/bin/python tools/run_notebooks.py notebooks/02_rc_esdf.ipynb

The committed notebooks must hold the outputs of such a clean run: `make test` replays them
with nbval (strict) and fails on any difference. Each notebook's wall time is printed; the
budget is 60 s per notebook.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import nbformat
from jupyter_client.manager import KernelManager
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parent.parent


def run(path: Path) -> float:
    """Execute ``path`` in place; returns the wall time in seconds."""
    nb = nbformat.read(path, as_version=4)
    os.environ.setdefault("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    # The kernel talks over IPC sockets in a private folder, not TCP ports: on a busy machine
    # with many kernels, TCP port picks can race and leave a run waiting for ever.
    sockets = Path(tempfile.mkdtemp(prefix="cbf-lab-kernel-"))
    km = KernelManager(kernel_name="python3", transport="ipc", connection_file=str(sockets / "kernel.json"),
                       ip=str(sockets / "k"))
    client = NotebookClient(nb, km=km, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}})
    t0 = time.perf_counter()
    try:
        client.execute()
    finally:
        shutil.rmtree(sockets, ignore_errors=True)
    wall = time.perf_counter() - t0
    nb.metadata["kernelspec"] = {"display_name": "Python 3 (ipykernel)", "language": "python", "name": "python3"}
    nbformat.write(nb, path)
    return wall


def main(argv: list[str]) -> int:
    if any(a in ("-h", "--help") for a in argv):
        print(__doc__)
        return 0
    paths = [Path(a) for a in argv] or sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        print(f"run_notebooks: no such notebook: {', '.join(missing)}", file=sys.stderr)
        return 2
    for path in paths:
        wall = run(path)
        print(f"{path.name}: {wall:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
