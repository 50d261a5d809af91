"""Writing results safely: plain output names, atomic files, a results folder replaced as a whole.

Three guarantees, used by :mod:`cbf_lab.cli` and :meth:`cbf_lab.record.Record.save`:

- :func:`safe_name`: a scenario ``name`` becomes a file name, never a path (no ``/``, no
  ``..``, not hidden, not empty).
- :func:`atomic_write` / :func:`write_files`: a file is written under a temporary name in
  its own folder and renamed over the old one, so a reader (or a run killed half-way) sees
  the complete old file or the complete new one.
- :func:`results_folder`: a folder of results is written into a staging folder beside it
  (``.OUT.staging-PID``) and swapped in as a whole, under a lock file ``OUT.lock`` beside it.
  A run interrupted at any moment (Ctrl-C, SIGTERM, a failure half-way) leaves the complete
  old folder; a second run into the same folder while one is writing is refused.

POSIX only for the lock (:func:`fcntl.flock`); on Linux the swap is one
``renameat2(RENAME_EXCHANGE)`` call, elsewhere two renames with SIGINT and SIGTERM held off
between them (a leftover from a SIGKILL there is repaired by the next run).
"""

from __future__ import annotations

import ctypes
import itertools
import os
import re
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import BinaryIO, Callable, Iterable, Iterator, Mapping

from cbf_lab.errors import OutputError, ScenarioError

try:  # POSIX
    import fcntl
except ImportError:  # pragma: no cover - Windows: no lock
    fcntl = None  # type: ignore[assignment]

#: A plain file name: starts with a letter or digit, then letters, digits, ``_``, ``.``, ``-``.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
#: Longest accepted name (output files append up to 17 characters, e.g. ``_cbf_controls.png``).
NAME_MAX = 100

_counter = itertools.count()


def safe_name(name: object, source: str, key: str = "name") -> str:
    """Check that a scenario name can be used as a file name inside an output folder.

    Parameters
    ----------
    name : object
        The name (a ``str`` to be accepted).
    source : str
        The file the name came from, for the error message.
    key : str
        The key the name came from (default ``"name"``).

    Returns
    -------
    str
        ``name`` unchanged.

    Raises
    ------
    ScenarioError
        When ``name`` is not a string matching :data:`NAME_PATTERN`, contains ``..``, or is
        longer than :data:`NAME_MAX`: e.g. ``"../escaped"``, ``"/tmp/x"``, ``""``, ``".hidden"``.
    """
    if (not isinstance(name, str) or not NAME_PATTERN.fullmatch(name) or ".." in name
            or len(name) > NAME_MAX):
        raise ScenarioError(source, key, name,
                            f"must be a plain file name of at most {NAME_MAX} characters: letters, digits, "
                            "'_', '.', '-', starting with a letter or digit, no '..' (it names the output files)")
    return name


@contextmanager
def hold_signals() -> Iterator[None]:
    """Hold SIGINT and SIGTERM off for the duration (they are delivered when it ends)."""
    import signal  # here, not at the top: `import cbf_lab` writes nothing (start-up, issue 12)

    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - Windows
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _temporary(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}-{next(_counter)}.tmp")


def _write_temporary(path: Path, write: Callable[[BinaryIO], object]) -> Path:
    tmp = _temporary(path)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies, as for open()
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from None  # name the file asked for
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException as exc:
        with suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:  # e.g. a full disk: say which file
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
        raise
    return tmp


def write_files(items: Mapping[str | Path, Callable[[BinaryIO], object]]) -> list[Path]:
    """Write several files, each through a temporary file renamed over the old one.

    Every file is written completely first; only then are they renamed into place, one after
    the other, with SIGINT and SIGTERM held off, so an interrupted call leaves every old file.

    Parameters
    ----------
    items : mapping
        ``{path: write}``, where ``write(fh)`` writes the content to a binary file object.

    Returns
    -------
    list of pathlib.Path
        The paths written, in the order given.
    """
    done: list[tuple[Path, Path]] = []
    try:
        for path, write in items.items():
            done.append((_write_temporary(Path(path), write), Path(path)))
        with hold_signals():
            for tmp, path in done:
                os.replace(tmp, path)
    except BaseException:
        for tmp, _ in done:
            with suppress(FileNotFoundError):
                os.unlink(tmp)
        raise
    return [path for _, path in done]


def atomic_write(path: str | Path, write: Callable[[BinaryIO], object]) -> Path:
    """Write one file atomically (see :func:`write_files`); returns its path."""
    return write_files({path: write})[0]


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write a UTF-8 text file atomically; returns its path."""
    return atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))


def check_out_dir(out: str | Path, flag: str = "--out") -> Path:
    """Check, before any work, that ``out`` is or can become a writable folder.

    Parameters
    ----------
    out : str or pathlib.Path
        The output folder (it need not exist; missing parents are fine).
    flag : str
        The option it came from, for messages.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    OutputError
        ``out`` is empty, exists and is not a folder, lies under a file, or the folder that
        would hold it is not writable.
    """
    if str(out) == "":
        raise OutputError("''", f"{flag} is empty; give a folder")
    out = Path(out)
    if out.exists() or out.is_symlink():
        if not out.is_dir():
            raise OutputError(str(out), f"exists and is not a folder; {flag} must be a folder")
        probe = out
    else:
        probe = Path(os.path.abspath(out)).parent
        while not probe.exists():
            probe = probe.parent
        if not probe.is_dir():
            raise OutputError(str(probe), f"is a file, so the folder {out} cannot be created under it")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise OutputError(str(probe), "permission denied: the folder is not writable")
    return out


def _rmtree(path: Path) -> None:
    import shutil  # only a results folder's clean-up removes trees

    shutil.rmtree(path, ignore_errors=True)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one system call (Linux ``renameat2(RENAME_EXCHANGE)``); False if unsupported."""
    libc = ctypes.CDLL(None, use_errno=True)
    fn = getattr(libc, "renameat2", None)
    if fn is None:  # pragma: no cover - not glibc
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (22, 38, 95):  # EINVAL, ENOSYS, EOPNOTSUPP: this file system or kernel cannot  # pragma: no cover
        return False
    raise OSError(err, os.strerror(err), str(a), None, str(b))


def _fsync_dir(path: Path) -> None:
    with suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _leftovers(parent: Path, name: str) -> list[Path]:
    prefixes = (f".{name}.staging-", f".{name}.old-")
    with suppress(FileNotFoundError):
        return sorted(parent / e for e in os.listdir(parent) if e.startswith(prefixes))
    return []


@contextmanager
def _lock(lock: Path, out: Path) -> Iterator[None]:
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
                raise OutputError(str(lock), f"another run (pid {holder}) is writing {out}; "
                                             "wait for it to finish, or choose another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock; the lock file stays (removing it would race)


@contextmanager
def results_folder(out: str | Path, allowed: Iterable[str]) -> Iterator[Path]:
    """Write a folder of results as a whole: ``with results_folder(out, names) as staging: ...``.

    The body writes into ``staging`` (``.OUT.staging-PID`` beside ``out``). When it returns,
    the staging folder replaces ``out`` in one step; when it raises (or is interrupted), the
    staging folder is removed and ``out`` is left as it was. While the body runs, the lock
    ``OUT.lock`` beside ``out`` is held; a second call for the same folder raises at once.
    Leftovers of a killed run (staging folders, an old folder set aside) are cleaned first.

    Parameters
    ----------
    out : str or pathlib.Path
        The results folder. If it exists it must be a folder holding only names in ``allowed``
        (so that a mistyped ``--out`` never replaces a folder of other files).
    allowed : iterable of str
        The file names a results folder may hold.

    Yields
    ------
    pathlib.Path
        The staging folder to write into.

    Raises
    ------
    OutputError
        ``out`` is not a folder, holds other files, is a symbolic link, or is being written
        by another run.
    OSError
        From the file system (permissions, a full disk, ...).
    """
    given = Path(out)
    check_out_dir(given)
    out = Path(os.path.abspath(given))
    if out.name in ("", ".", ".."):
        raise OutputError(str(given), "is not a folder that can be replaced; give a folder name")
    if out.is_symlink():
        raise OutputError(str(given), "is a symbolic link; give the folder it points to")
    allowed = set(allowed)
    parent, name = out.parent, out.name
    parent.mkdir(parents=True, exist_ok=True)
    with _lock(parent / f"{name}.lock", given):
        # Repair and clean what a killed run left (we hold the lock: no other run is writing).
        for left in _leftovers(parent, name):
            if left.name.startswith(f".{name}.old-") and not out.exists():
                os.rename(left, out)  # killed between the two renames of the fallback swap
            else:
                _rmtree(left)
        if out.exists():
            foreign = sorted(set(os.listdir(out)) - allowed)
            if foreign:
                shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
                raise OutputError(str(given), f"holds {shown}, which this command does not write; it replaces "
                                              "the whole folder, so give a new or empty folder, or move those away")
        staging = parent / f".{name}.staging-{os.getpid()}"
        try:
            staging.mkdir()
            yield staging
            for entry in os.scandir(staging):
                if entry.is_file():
                    fd = os.open(entry.path, os.O_RDONLY)
                    try:
                        os.fsync(fd)
                    finally:
                        os.close(fd)
            _fsync_dir(staging)
            # One held block from the swap to the clean-up: a signal that arrives meanwhile is
            # delivered only when the old results (now in ``staging``) are gone, so no Python
            # handler can run between the swap and the clean-up.
            with hold_signals():
                if not out.exists():
                    os.rename(staging, out)
                elif not _exchange(staging, out):  # pragma: no cover - not Linux
                    aside = parent / f".{name}.old-{os.getpid()}"
                    os.rename(out, aside)
                    os.rename(staging, out)
                    os.rename(aside, staging)
                _fsync_dir(parent)
                _rmtree(staging)  # the old results after a swap (nothing after a plain rename)
        except BaseException:
            with hold_signals():  # a Ctrl-C now waits for the clean-up (milliseconds)
                _rmtree(staging)  # the unfinished new results
            raise
