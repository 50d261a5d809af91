"""Where a submission's kernel runs: the strongest isolation this machine offers, said out loud.

The grader (:mod:`cbf_lab.course.grading`) starts one Jupyter kernel per submission with
:func:`kernel_prefix` in front of its command. The levels, strongest first:

``bwrap``
    bubblewrap: a new user, network, PID and mount namespace. The kernel sees only the system
    (``/usr``, ``/lib``, ``/etc`` ... read-only), the Python installation and the venv
    (read-only), the ``cbf_lab`` package alone (read-only, at a neutral path: not the
    repository with its instructor notebooks and hidden tests) and its own temporary directory
    (read-write). No peer's submission, no hidden test, no home directory, no network.
``unshare``
    ``unshare --user --map-root-user --net --mount``: no network; the home directory, the
    repository, the submissions folder, the hidden tests and ``/tmp`` (every peer's sandbox)
    are covered by empty in-memory file systems. Other files the user can read or write stay
    readable and writable.
``plain``
    A plain subprocess, cwd and HOME set to the temporary directory. It prevents nothing the
    same user can do: it can read (and write) every file the user can, peers' notebooks included,
    and use the network.

A Docker level (a container per submission) is the next step where a daemon answers; it is not
built yet, so a machine with Docker uses bwrap or unshare (and :func:`choose` says so).
In every level the verdict is computed outside the kernel; the level decides only what the
student's code can read or damage on the machine.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

LEVELS = ("bwrap", "unshare", "plain")

#: What each level does not prevent (the CSV and every feedback file carry it).
LIMITS = {
    "bwrap": "network off; sees only the system, Python, the package and its own folder (read-only but its folder)",
    "unshare": "network off; home, repository, submissions, hidden tests and /tmp hidden; "
               "other files of the same user stay readable and writable",
    "plain": "same user, no isolation: can read and write the user's files (peers' notebooks included) and use the network",
}


@dataclass(frozen=True)
class Sandbox:
    """The chosen level, why, and what it does not prevent."""

    level: str
    note: str = ""

    @property
    def limits(self) -> str:
        return LIMITS[self.level]

    def describe(self) -> str:
        """One line: ``sandbox: bwrap (network off; ...)``."""
        extra = f"; {self.note}" if self.note else ""
        return f"sandbox: {self.level} ({self.limits}{extra})"


def _works(cmd: list[str]) -> bool:
    try:
        return subprocess.run(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              timeout=20).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


def _docker_note() -> str:
    if shutil.which("docker") and _works(["docker", "info"]):
        return "a Docker daemon answers, but the container level is not built yet"
    return ""


def choose(wanted: str = "auto") -> Sandbox:
    """The strongest level that works here (``wanted="auto"``), or the one asked for.

    Raises
    ------
    ValueError
        If ``wanted`` is a level that does not work on this machine, or unknown.
    """
    if wanted not in ("auto", *LEVELS):
        raise ValueError(f"--sandbox must be one of auto, {', '.join(LEVELS)}; got {wanted!r}")
    note = _docker_note()
    checks = {
        "bwrap": lambda: bool(shutil.which("bwrap")) and _works(
            ["bwrap", "--unshare-all", "--ro-bind", "/", "/", "--dev", "/dev", "--proc", "/proc", "true"]),
        "unshare": lambda: bool(shutil.which("unshare")) and Path("/mnt").is_dir() and _works(
            ["unshare", "--user", "--map-root-user", "--net", "--mount", "true"]),
        "plain": lambda: True,
    }
    if wanted != "auto":
        if not checks[wanted]():
            raise ValueError(f"--sandbox {wanted} does not work on this machine")
        return Sandbox(wanted, note)
    for level in LEVELS:
        if checks[level]():
            if level != "bwrap" and not shutil.which("bwrap"):
                note = "; ".join(filter(None, [note, "install bubblewrap (apt-get install -y bubblewrap) for the bwrap level"]))
            return Sandbox(level, note)
    return Sandbox("plain", note)  # pragma: no cover  (plain always works)


def package_dir() -> Path:
    """The directory of the installed ``cbf_lab`` package (bound alone into the sandbox)."""
    import cbf_lab

    return Path(cbf_lab.__file__).resolve().parent


#: Where bwrap shows the package inside the sandbox (PYTHONPATH of the kernel).
LIB_MOUNT = "/opt/cbf-lab-lib"


def kernel_prefix(sandbox: Sandbox, workdir: Path, hide: list[Path]) -> tuple[list[str], dict[str, str]]:
    """The command prefix that puts a kernel into ``sandbox``, and the PYTHONPATH/extra env it needs.

    Parameters
    ----------
    sandbox : Sandbox
    workdir : pathlib.Path
        The submission's temporary directory (the only place the kernel may write).
    hide : list of pathlib.Path
        Directories the ``unshare`` level covers (home, repository, submissions, hidden tests).
    """
    workdir = Path(workdir).resolve()
    pkg = package_dir()
    if sandbox.level == "bwrap":
        ro = ["/usr", "/bin", "/sbin", "/lib", "/lib64", "/lib32", "/etc", sys.base_prefix, sys.prefix]
        # /tmp first: a Python (a venv) that lives under /tmp is bound on top of the empty /tmp
        cmd = ["bwrap", "--unshare-all", "--die-with-parent", "--new-session",
               "--dev", "/dev", "--proc", "/proc", "--tmpfs", "/tmp"]
        for path in dict.fromkeys(str(Path(p)) for p in ro):
            if Path(path).exists():
                cmd += ["--ro-bind", path, path]
        cmd += ["--ro-bind", str(pkg), f"{LIB_MOUNT}/cbf_lab",
                "--bind", str(workdir), str(workdir), "--chdir", str(workdir)]
        return cmd, {"PYTHONPATH": LIB_MOUNT}
    lib = workdir / ".lib"
    if sandbox.level == "unshare":
        # bind the work dir aside, cover the hidden paths and /tmp, then move it back in place
        # the work dir and Python's prefixes are bound aside (under a private tmpfs on /mnt), the hidden
        # paths and /tmp covered, then each is moved back in place: a venv under /tmp or inside the
        # repository stays usable while the rest of those folders is hidden
        stash = "/mnt"  # the namespace's own tmpfs goes on it; the host's /mnt is untouched
        keep = {str(workdir): f"{stash}/w"}
        for i, prefix in enumerate(dict.fromkeys((sys.prefix, sys.base_prefix))):
            keep.setdefault(str(Path(prefix).resolve()), f"{stash}/p{i}")
        lines = ["set -e", f"mount -t tmpfs tmpfs {stash}"]
        lines += [f"mkdir -p '{aside}' && mount --bind '{path}' '{aside}'" for path, aside in keep.items()]
        lines += [f"[ -d '{p}' ] && mount -t tmpfs tmpfs '{p}' || true" for p in dict.fromkeys(map(str, hide))]
        lines += ["mount -t tmpfs tmpfs /tmp"]
        lines += [f"mkdir -p '{path}' && mount --move '{aside}' '{path}'" for path, aside in keep.items()]
        lines += [f"cd '{workdir}'", 'exec "$@"']
        script = "\n".join(lines)
        return ["unshare", "--user", "--map-root-user", "--net", "--mount", "sh", "-c", script, "sandbox"], \
            {"PYTHONPATH": str(lib)}
    return [], {"PYTHONPATH": str(lib)}


def stage_package(sandbox: Sandbox, workdir: Path) -> None:
    """Copy the package into ``workdir/.lib`` for the levels that cannot bind it (unshare, plain).

    The copy holds the package only (no instructor notebook, no hidden test); bwrap binds the
    installed package read-only instead.
    """
    if sandbox.level == "bwrap":
        return
    target = Path(workdir) / ".lib" / "cbf_lab"
    if not target.exists():
        shutil.copytree(package_dir(), target, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
