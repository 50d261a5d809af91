"""Where a submission's kernel runs: the strongest isolation this machine offers, said out loud.

The grader (:mod:`cbf_lab.course.grading`) starts one Jupyter kernel per submission with
:func:`kernel_prefix` in front of its command. The levels, strongest first:

``docker``
    A container per submission, where a Docker daemon answers and shares this machine's file
    system (Linux; checked by running the kernel's Python in a probe container). The image is
    empty (``docker import`` of an empty archive: nothing is pulled); the container sees the
    same read-only system, Python and venv as bwrap, the package alone at a neutral path and its
    own folder (read-write), as an unprivileged user (nobody, or the grader's own user when it is
    not root), with no network, no capabilities, ``no-new-privileges``, a read-only root, a
    process, memory and file-size cap. Each container has a name and is removed when the kernel
    stops, killed or not.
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

In every level the verdict is computed outside the kernel; the level decides only what the
student's code can read or damage on the machine.
"""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
import tarfile
from dataclasses import dataclass
from pathlib import Path

LEVELS = ("docker", "bwrap", "unshare", "plain")

#: What each level does not prevent (the CSV and every feedback file carry it).
LIMITS = {
    "docker": "a container: network off, no capabilities, an unprivileged user; sees only the system, Python, "
              "the package and its own folder (read-only but its folder)",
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


def _works(cmd: list[str], env: dict[str, str] | None = None) -> bool:
    try:
        return subprocess.run(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              timeout=60, env=env).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


#: The container image: empty (an empty archive imported, nothing pulled); the system, Python and the
#: package are bound in read-only, as bwrap does.
IMAGE = "cbf-lab-sandbox:empty"

#: The user a container runs as when the grader is root (``nobody``); otherwise the grader's own user.
NOBODY = (65534, 65534)


def _container_user() -> tuple[int, int]:
    return NOBODY if os.getuid() == 0 else (os.getuid(), os.getgid())


def _system_paths() -> list[str]:
    """The read-only system, Python installation and venv every isolating level shows the kernel."""
    ro = ["/usr", "/bin", "/sbin", "/lib", "/lib64", "/lib32", "/etc", sys.base_prefix, sys.prefix]
    return [p for p in dict.fromkeys(str(Path(p)) for p in ro) if Path(p).exists()]


def _docker_run(name: str, workdir: Path | None, env_names: tuple[str, ...] = ()) -> list[str]:
    """``docker run ... IMAGE`` for one kernel container (the command and its arguments follow)."""
    uid, gid = _container_user()
    cmd = ["docker", "run", "--rm", "--name", name, "--init", "--network", "none", "--cap-drop", "ALL",
           "--security-opt", "no-new-privileges", "--read-only", "--tmpfs", "/tmp", "--pids-limit", "256",
           "--user", f"{uid}:{gid}", "--log-driver", "none"]
    for path in _system_paths():
        if path != "/sbin":  # --init puts its docker-init there
            cmd += ["--mount", f"type=bind,source={path},target={path},readonly"]
    cmd += ["--mount", f"type=bind,source={package_dir()},target={LIB_MOUNT}/cbf_lab,readonly"]
    if workdir is not None:
        cmd += ["--mount", f"type=bind,source={workdir},target={workdir}", "--workdir", str(workdir)]
    for key in env_names:
        cmd += ["--env", key]  # the value comes from the docker client's environment (the kernel's env)
    return [*cmd, IMAGE]


def _empty_archive() -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w"):
        pass
    return buf.getvalue()


def _docker_works() -> bool:
    """A daemon answers, the empty image exists (imported if not), and it runs this Python with the package."""
    if not sys.platform.startswith("linux") or not shutil.which("docker") or not _works(["docker", "info"]):
        return False
    if not _works(["docker", "image", "inspect", IMAGE]):
        try:
            subprocess.run(["docker", "import", "-", IMAGE], input=_empty_archive(), stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, timeout=60, check=True)
        except (OSError, subprocess.SubprocessError):
            return False
    probe = f"cbfg-probe-{os.getpid()}-{os.urandom(4).hex()}"
    # the daemon must share this machine's file system: a remote daemon or a VM (Docker Desktop) cannot
    # run this Python from its path
    return _works([*_docker_run(probe, None, ("PYTHONPATH",)), sys.executable, "-c", "import cbf_lab.course"],
                  env={**os.environ, "PYTHONPATH": LIB_MOUNT})


def choose(wanted: str = "auto") -> Sandbox:
    """The strongest level that works here (``wanted="auto"``), or the one asked for.

    Raises
    ------
    ValueError
        If ``wanted`` is a level that does not work on this machine, or unknown.
    """
    if wanted not in ("auto", *LEVELS):
        raise ValueError(f"--sandbox must be one of auto, {', '.join(LEVELS)}; got {wanted!r}")
    checks = {
        "docker": _docker_works,
        "bwrap": lambda: bool(shutil.which("bwrap")) and _works(
            ["bwrap", "--unshare-all", "--ro-bind", "/", "/", "--dev", "/dev", "--proc", "/proc", "true"]),
        "unshare": lambda: bool(shutil.which("unshare")) and Path("/mnt").is_dir() and _works(
            ["unshare", "--user", "--map-root-user", "--net", "--mount", "true"]),
        "plain": lambda: True,
    }
    if wanted != "auto":
        if not checks[wanted]():
            raise ValueError(f"--sandbox {wanted} does not work on this machine ({WHY_NOT[wanted]})")
        return Sandbox(wanted)
    for level in LEVELS:
        if checks[level]():
            # bwrap is the level most machines reach: only a weaker one says what the stronger need
            missing = [WHY_NOT[w] for w in LEVELS[:LEVELS.index(level)]] if level in ("unshare", "plain") else []
            return Sandbox(level, "; ".join(missing))
    return Sandbox("plain")  # pragma: no cover  (plain always works)


#: Why a level does not work, and how to get it (the note of a weaker level, the error of ``--sandbox``).
WHY_NOT = {
    "docker": "docker: no Docker daemon answers here, or it cannot run this Python from its path (it must share "
              "this machine's file system, as a Linux daemon does); start one with `dockerd` or `systemctl start docker`",
    "bwrap": "bwrap: install bubblewrap (apt-get install -y bubblewrap), or it is not allowed to make namespaces here",
    "unshare": "unshare: unprivileged user namespaces are not allowed here",
    "plain": "",
}


def package_dir() -> Path:
    """The directory of the installed ``cbf_lab`` package (bound alone into the sandbox)."""
    import cbf_lab

    return Path(cbf_lab.__file__).resolve().parent


#: Where docker and bwrap show the package inside the sandbox (PYTHONPATH of the kernel).
LIB_MOUNT = "/opt/cbf-lab-lib"


def kernel_prefix(sandbox: Sandbox, workdir: Path, hide: list[Path], name: str = "",
                  env_names: tuple[str, ...] = ()) -> tuple[list[str], dict[str, str]]:
    """The command prefix that puts a kernel into ``sandbox``, and the PYTHONPATH/extra env it needs.

    Parameters
    ----------
    sandbox : Sandbox
    workdir : pathlib.Path
        The submission's temporary directory (the only place the kernel may write).
    hide : list of pathlib.Path
        Directories the ``unshare`` level covers (home, repository, submissions, hidden tests).
    name : str
        The container's name (``docker`` level; :func:`release` removes it).
    env_names : tuple of str
        The environment variables the kernel needs (``docker`` passes them into the container).
    """
    workdir = Path(workdir).resolve()
    pkg = package_dir()
    if sandbox.level == "docker":
        if not name:
            raise ValueError("the docker level needs a container name")
        return _docker_run(name, workdir, tuple(dict.fromkeys((*env_names, "PYTHONPATH")))), {"PYTHONPATH": LIB_MOUNT}
    if sandbox.level == "bwrap":
        # /tmp first: a Python (a venv) that lives under /tmp is bound on top of the empty /tmp
        cmd = ["bwrap", "--unshare-all", "--die-with-parent", "--new-session",
               "--dev", "/dev", "--proc", "/proc", "--tmpfs", "/tmp"]
        for path in _system_paths():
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


def give(sandbox: Sandbox, path: Path) -> None:
    """Let the container's user read (and, for a directory, write) ``path``, a file the grader made for the kernel.

    Only the ``docker`` level under a root grader runs the kernel as another user (``nobody``);
    elsewhere the kernel is the grader's own user and this does nothing.
    """
    if sandbox.level == "docker" and os.getuid() == 0:
        os.chown(path, *NOBODY, follow_symlinks=False)


def release(sandbox: Sandbox, name: str) -> None:
    """Remove the kernel's container (``docker`` level), whether it still runs or not."""
    if sandbox.level == "docker" and name:
        try:
            subprocess.run(["docker", "rm", "--force", name], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, timeout=60)
        except (OSError, subprocess.SubprocessError):
            pass  # the daemon went away: its containers went with it


def stage_package(sandbox: Sandbox, workdir: Path) -> None:
    """Copy the package into ``workdir/.lib`` for the levels that cannot bind it (unshare, plain).

    The copy holds the package only (no instructor notebook, no hidden test); docker and bwrap bind
    the installed package read-only instead.
    """
    if sandbox.level in ("docker", "bwrap"):
        give(sandbox, workdir)
        return
    target = Path(workdir) / ".lib" / "cbf_lab"
    if not target.exists():
        shutil.copytree(package_dir(), target, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
