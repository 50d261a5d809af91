"""Writing results safely: plain output names, files written as one unit, a results folder replaced as a whole.

Used by :mod:`cbf_lab.cli`, :meth:`cbf_lab.record.Record.save` and the studies. The guarantees:

- :func:`safe_name`: a scenario ``name`` becomes a file name, never a path (no ``/``, no
  ``..``, not hidden, not empty).
- :func:`write_files` (and :func:`atomic_write`, one file): a set of files is written as one
  unit. Each file is first written completely under a temporary name ``.NAME.PID-N.tmp`` in
  its own folder; then, with SIGINT and SIGTERM held off, each old file is kept aside under a
  hard link ``.NAME.PID-N.bak`` and the new one renamed over it. If any step fails, every old
  file is put back and every file that did not exist before is removed: the caller sees all
  new files or all old ones, never a mix, and a reader always sees a complete file (on a file
  system without hard links the old file is renamed aside instead, so a reader may briefly
  find none). Only a SIGKILL or a power loss during the renames themselves (microseconds) can
  leave a mix of complete old and new files. Nothing but the targets and their own temporary and backup
  files is ever touched; a target that is a folder, a symbolic link or any other non-regular
  file is refused (:class:`~cbf_lab.errors.OutputError`) before anything is written
  (:func:`check_targets` does the same check up front). The temporary and backup files of a
  target left by a killed run (their PID is no live process, they are regular files owned by
  this user, their name matches exactly) are removed by the next write of that target; a
  backup whose target is missing is kept, being the only copy.
- :func:`results_folder`: a folder of results is written into a staging folder beside it
  (``.OUT.staging-PID``) and swapped in as a whole, under a lock file ``OUT.lock`` beside it.
  A run interrupted at any moment (Ctrl-C, SIGTERM, SIGKILL, a failure half-way) leaves the
  complete old folder; a second run into the same folder while one is writing is refused.
  Before anything is changed, every existing entry of ``OUT`` must be a regular file with a
  result's name: a user's file, a folder named like a result (``OUT/fig1.png/``) or a
  symbolic link is refused, never deleted. The lock is opened without following a symbolic
  link and must be a regular file with one name, empty or holding a PID; anything else is
  refused. A leftover of a killed run (``.OUT.staging-PID`` or ``.OUT.old-PID``, exactly) is
  removed (or, for a set-aside old folder with no ``OUT``, put back) only if it is a real
  folder owned by this user holding only result files and their temporaries; anything else
  with such a name is refused. Folders are never removed recursively: only result files are
  unlinked, then the empty folder is removed.

Every refusal is an :class:`~cbf_lab.errors.OutputError` naming the path, raised before
anything is written. POSIX only for the lock (:func:`fcntl.flock`); on Linux the swap is one
``renameat2(RENAME_EXCHANGE)`` call, elsewhere two renames with SIGINT and SIGTERM held off
between them (a leftover from a SIGKILL there is repaired by the next run).
"""

from __future__ import annotations

import ctypes
import itertools
import os
import re
import stat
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
    import signal  # here, not at the top: `import cbf_lab` stays quick

    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - Windows
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


#: The name of a temporary (``tmp``) or backup (``bak``) file of :func:`write_files` for ``NAME``:
#: ``.NAME.PID-N.tmp`` / ``.NAME.PID-N.bak``.
_TEMPORARY = re.compile(r"\.(?P<name>.+)\.(?P<pid>\d+)-\d+\.(?:tmp|bak)")


def _temporary(path: Path, kind: str = "tmp") -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}-{next(_counter)}.{kind}")


def _describe(mode: int) -> str:
    """What a non-regular file is, for a message."""
    if stat.S_ISLNK(mode):
        return "a symbolic link"
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a named pipe"
    return "a socket or device"


def _refuse(path: str | Path, mode: int, what: str) -> OutputError:
    return OutputError(str(path), f"is {_describe(mode)}, not {what}; it is left alone: move it away, "
                                  "or choose another --out")


def _is_file(path: Path, what: str = "a file this command writes") -> bool:
    """True if ``path`` is a regular file, False if nothing is there; OutputError for anything else."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return False
    if not stat.S_ISREG(mode):
        raise _refuse(path, mode, what)
    return True


def _owned(st: os.stat_result) -> bool:
    return not hasattr(os, "getuid") or st.st_uid == os.getuid()


def _alive(pid: int) -> bool:
    """Whether ``pid`` may be a live process (True when unsure: then nothing of it is removed)."""
    if pid == os.getpid() or os.name == "nt":  # on Windows os.kill would terminate the process
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (OSError, OverflowError):  # PermissionError: alive, another user's
        return True
    return True


def _clean_stale(path: Path) -> None:
    """Remove the temporary and backup files of ``path`` that a killed run left (best effort).

    Only regular files owned by this user, named exactly ``.NAME.PID-N.tmp`` or
    ``.NAME.PID-N.bak`` for this ``NAME``, whose PID is no live process; a backup whose target
    is missing is kept (it is the only copy of that file).
    """
    with suppress(OSError):
        with os.scandir(path.parent) as entries:
            stale = [e for e in entries if (m := _TEMPORARY.fullmatch(e.name)) and m["name"] == path.name
                     and not _alive(int(m["pid"]))]
        for entry in stale:
            with suppress(OSError):
                st = entry.stat(follow_symlinks=False)
                if (stat.S_ISREG(st.st_mode) and _owned(st)
                        and not (entry.name.endswith(".bak") and not os.path.lexists(path))):
                    os.unlink(entry.path)


def _write_temporary(path: Path, write: Callable[[BinaryIO], object]) -> Path:
    while True:
        tmp = _temporary(path)
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # never through a link; the umask applies
        except FileExistsError:  # left by an earlier process with our PID: take the next name
            continue
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(path)) from None  # name the file asked for
        break
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException as exc:
        with suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:  # e.g. a full disk: say which file
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
        raise
    return tmp


def check_targets(paths: Iterable[str | Path]) -> None:
    """Refuse, before any work, target paths that are not regular files (if they exist).

    Parameters
    ----------
    paths : iterable of str or pathlib.Path
        The files a command is about to write with :func:`write_files`.

    Raises
    ------
    OutputError
        Naming the first path that is a folder, a symbolic link or another non-regular file
        (such a path is never replaced).
    """
    for path in paths:
        _is_file(Path(path))


def _set_aside(path: Path) -> Path | None:
    """Keep the old file at ``path`` under a backup name (a hard link; a rename where links fail)."""
    if not _is_file(path):
        return None
    while True:
        backup = _temporary(path, "bak")
        try:
            os.link(path, backup)
        except FileExistsError:  # left by an earlier process with our PID: take the next name
            continue
        except OSError:  # no hard links on this file system (some network or FAT ones)
            if os.path.lexists(backup):
                continue
            os.rename(path, backup)
        return backup


def _put_back(backup: Path, path: Path) -> None:
    """Put the old file kept as ``backup`` back at ``path``."""
    with suppress(FileNotFoundError):
        if os.path.samestat(os.lstat(path), os.lstat(backup)):  # still in place (a hard link of it)
            os.unlink(backup)  # (a rename between two links of one file would do nothing)
            return
    os.replace(backup, path)


def _commit(pairs: list[tuple[Path, Path]]) -> None:
    """Rename each temporary over its target, as one unit: on any failure every old file is back."""
    done: list[tuple[Path, Path | None]] = []
    with hold_signals():
        try:
            for tmp, path in pairs:
                backup = _set_aside(path)
                try:
                    os.replace(tmp, path)
                except BaseException:
                    if backup is not None:
                        _put_back(backup, path)
                    raise
                done.append((path, backup))
        except BaseException as exc:
            stuck: OutputError | None = None
            for path, backup in reversed(done):
                try:
                    if backup is None:
                        os.unlink(path)  # it did not exist before
                    else:
                        _put_back(backup, path)
                except OSError as err:  # the promise "all old" is broken: say where the old file is
                    kept = f"; the old file is kept as {backup.name}: rename it back" if backup else ""
                    stuck = stuck or OutputError(str(path), f"could not be put back after a failure "
                                                            f"({err.strerror}){kept}")
            if stuck is not None:
                raise stuck from exc
            raise
        for _, backup in done:
            if backup is not None:
                with suppress(OSError):  # the new files are all in place: a leftover backup is cleaned next time
                    os.unlink(backup)
    for parent in {path.parent for _, path in pairs}:
        _fsync_dir(parent)


def write_files(items: Mapping[str | Path, Callable[[BinaryIO], object]],
                before_commit: Callable[[], object] | None = None) -> list[Path]:
    """Write several files as one unit: afterwards all are new, or (on any failure) all are old.

    Every file is written completely under a temporary name first; then, with SIGINT and
    SIGTERM held off, each old file is kept aside under a backup name and the new one renamed
    over it; if any of these steps fails, the old files are put back and files that did not
    exist before are removed. Other files in the folders are never touched; stale temporary and
    backup files of these targets left by a killed run are removed first (see the module).

    Parameters
    ----------
    items : mapping
        ``{path: write}``, where ``write(fh)`` writes the content to a binary file object.
    before_commit : callable or None
        Called once every file is written under its temporary name, before the first old file
        is replaced; an exception from it leaves every old file (the CLI checks there whether a
        Ctrl-C came whose exception a library swallowed).

    Returns
    -------
    list of pathlib.Path
        The paths written, in the order given.

    Raises
    ------
    OutputError
        A target is a folder, a symbolic link or another non-regular file (nothing is written),
        or, after a failure, an old file could not be put back (the message says where it is).
    OSError
        From the file system; every target is as it was.
    """
    targets = [Path(path) for path in items]
    check_targets(targets)
    for path in targets:
        _clean_stale(path)
    written: list[tuple[Path, Path]] = []
    try:
        for path, write in zip(targets, items.values()):
            written.append((_write_temporary(path, write), path))
        if before_commit is not None:
            before_commit()
        _commit(written)
    except BaseException:
        for tmp, _ in written:
            with suppress(OSError):
                os.unlink(tmp)
        raise
    return targets


def atomic_write(path: str | Path, write: Callable[[BinaryIO], object]) -> Path:
    """Write one file atomically (see :func:`write_files`); returns its path."""
    return write_files({path: write})[0]


def atomic_write_npz(path: str | Path, write: Callable[[BinaryIO], object]) -> Path:
    """Write a ``.npz`` file atomically, ``.npz`` appended when the name lacks it (as numpy does) and
    missing parent folders created; returns the path actually written."""
    path = Path(path)
    if not path.name.endswith(".npz"):
        path = path.with_name(path.name + ".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, write)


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


def _is_result(name: str, allowed: set[str], temporaries: bool = False) -> bool:
    """Whether ``name`` is a result's name (or, with ``temporaries``, that of one's temporary or backup)."""
    if name in allowed:
        return True
    m = _TEMPORARY.fullmatch(name) if temporaries else None
    return m is not None and m["name"] in allowed


def _check_results(folder: Path, allowed: set[str], shown: Path, leftover: bool = False) -> None:
    """Refuse unless every entry of ``folder`` is a regular file with a result's name.

    ``shown`` is ``folder`` as the user gave it, for the message; a ``leftover`` (a staging or
    set-aside folder) may also hold the temporaries of :func:`write_files`.
    """
    with os.scandir(folder) as entries:
        listed = sorted(entries, key=lambda e: e.name)
    foreign = [e.name for e in listed if not _is_result(e.name, allowed, leftover)]
    if foreign:
        names = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
        raise OutputError(str(shown), f"holds {names}, which no run writes, so it is not a leftover of a killed "
                                      "run; it is left alone: move it away" if leftover else
                                      f"holds {names}, which this command does not write; it replaces the whole "
                                      "folder, so give a new or empty folder, or move those away")
    for entry in listed:
        if not entry.is_file(follow_symlinks=False):
            raise _refuse(shown / entry.name, entry.stat(follow_symlinks=False).st_mode,
                          f"a result file ({shown} is replaced as a whole)")


def _check_out(out: Path, given: Path, allowed: set[str]) -> None:
    """Refuse an ``out`` that is a symbolic link or holds anything but result files."""
    if out.is_symlink():
        raise OutputError(str(given), "is a symbolic link; give the folder it points to")
    if out.is_dir():
        _check_results(out, allowed, given)
    elif os.path.lexists(out):
        raise OutputError(str(given), "exists and is not a folder; --out must be a folder")


def _leftovers(parent: Path, name: str, allowed: set[str]) -> list[Path]:
    """What a killed run left beside ``parent / name``: its staging and set-aside folders.

    Only names exactly ``.NAME.staging-PID`` and ``.NAME.old-PID`` count; each must be a real
    folder (not a symbolic link) owned by this user holding only result files and their
    temporaries, else OutputError (so nothing is removed that a run did not create).
    """
    pattern = re.compile(rf"\.{re.escape(name)}\.(?:staging|old)-\d+")
    found = []
    for entry in sorted(os.listdir(parent)):
        if not pattern.fullmatch(entry):
            continue
        path = parent / entry
        try:
            st = os.lstat(path)
            if not stat.S_ISDIR(st.st_mode):
                raise _refuse(path, st.st_mode, "the folder a run leaves under this name")
            if not _owned(st):
                raise OutputError(str(path), "belongs to another user, so it is not a leftover of your runs; "
                                             "it is left alone: move it away, or choose another --out")
            _check_results(path, allowed, path, leftover=True)
        except FileNotFoundError:  # removed meanwhile by the run that holds the lock (a check before locking)
            continue
        found.append(path)
    return found


def _remove_results(folder: Path, allowed: set[str]) -> None:
    """Remove a staging or set-aside folder: unlink its result files (and their temporaries),
    then remove the folder. Never recursive and never through a symbolic link: anything else
    in it stays, and so does the folder (``rmdir`` then fails)."""
    if os.path.islink(folder):
        return
    with os.scandir(folder) as entries:
        for entry in entries:
            if _is_result(entry.name, allowed, temporaries=True) and entry.is_file(follow_symlinks=False):
                os.unlink(entry.path)
    os.rmdir(folder)


#: What a lock file holds: nothing, or the PID of the run that holds it.
_LOCK_CONTENT = re.compile(rb"\d*\n?")


@contextmanager
def _lock(lock: Path, out: Path) -> Iterator[None]:
    """Hold ``lock``; refuse one held by another run, and anything that is not a lock file of ours."""
    flags = (os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
             | getattr(os, "O_CLOEXEC", 0))
    what = "a lock file (a run creates a plain file there)"
    try:
        fd = os.open(lock, flags, 0o666)
    except OSError:
        _is_file(lock, what)  # a symbolic link (O_NOFOLLOW), a folder, ...: say so
        raise
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise _refuse(lock, st.st_mode, what)
        if st.st_nlink != 1:
            raise OutputError(str(lock), "has other names (hard links), so it may be someone's file, not a lock "
                                         "file of a run; it is left alone: remove it, or choose another --out")
        held = os.read(fd, 64)
        if not _LOCK_CONTENT.fullmatch(held):
            raise OutputError(str(lock), "holds something other than the process id a run writes there, so it is "
                                         "not a lock file of a run; it is left alone: move it away, or choose "
                                         "another --out")
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = held.decode().strip() or "?"
                raise OutputError(str(lock), f"another run (pid {holder}) is writing {out}; "
                                             "wait for it to finish, or choose another --out") from None
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, f"{os.getpid()}\n".encode())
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
    Leftovers of a killed run (staging folders, an old folder set aside) are cleaned first,
    after every one of them is checked to be a run's (see the module for the rules).

    Parameters
    ----------
    out : str or pathlib.Path
        The results folder. If it exists it must be a folder holding only regular files with
        names in ``allowed`` (so that a mistyped ``--out`` never replaces a folder of other
        files, and a folder or link named like a result is never deleted).
    allowed : iterable of str
        The file names a results folder may hold (the body writes only these).

    Yields
    ------
    pathlib.Path
        The staging folder to write into.

    Raises
    ------
    OutputError
        Before anything is changed: ``out`` is not a folder, is a symbolic link, holds anything
        but result files, or is being written by another run; the lock file is not a lock
        file of a run; a path named like a leftover is not one.
    OSError
        From the file system (permissions, a full disk, ...); ``out`` is left as it was.
    """
    given = Path(out)
    check_out_dir(given)
    out = Path(os.path.abspath(given))
    if out.name in ("", ".", ".."):
        raise OutputError(str(given), "is not a folder that can be replaced; give a folder name")
    allowed = set(allowed)
    parent, name = out.parent, out.name
    _check_out(out, given, allowed)  # before anything, even the lock file, is created
    if parent.is_dir():
        _leftovers(parent, name, allowed)
    parent.mkdir(parents=True, exist_ok=True)
    with _lock(parent / f"{name}.lock", given):
        # Check everything first, then repair and clean what a killed run left (we hold the
        # lock: no other run is writing, whatever the PIDs in the names).
        leftovers = _leftovers(parent, name, allowed)
        _check_out(out, given, allowed)
        for left in leftovers:
            if left.name.startswith(f".{name}.old-") and not os.path.lexists(out):
                os.rename(left, out)  # killed between the two renames of the fallback swap
                _check_out(out, given, allowed)  # no temporaries in a results folder
            else:
                _remove_results(left, allowed)
        staging = parent / f".{name}.staging-{os.getpid()}"
        os.mkdir(staging)
        try:
            yield staging
            with os.scandir(staging) as entries:
                for entry in entries:
                    if entry.name not in allowed or not entry.is_file(follow_symlinks=False):
                        raise RuntimeError(f"{entry.path}: not one of the results this folder may hold")  # a bug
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
                _check_out(out, given, allowed)  # a file put there while the body ran is refused, not removed
                if not os.path.lexists(out):
                    os.rename(staging, out)
                elif not _exchange(staging, out):  # pragma: no cover - not Linux
                    aside = parent / f".{name}.old-{os.getpid()}"
                    if os.path.lexists(aside):
                        raise OutputError(str(aside), "appeared while the run was writing; move it away")
                    os.rename(out, aside)
                    try:
                        os.rename(staging, out)
                    except BaseException:
                        os.rename(aside, out)
                        raise
                    staging = aside  # the old results; removed below (or by the next run)
                _fsync_dir(parent)
                if os.path.lexists(staging):  # the old results after a swap (nothing after a plain rename)
                    with suppress(OSError):  # the new results are in place: a failure here only leaves a leftover
                        _remove_results(staging, allowed)
        except BaseException:
            # The unfinished new results, or (a signal delivered through another thread during
            # the held block, e.g. a BLAS worker's) the old ones after the swap.
            if os.path.lexists(staging):
                with hold_signals(), suppress(OSError):  # a Ctrl-C now waits for the clean-up (milliseconds)
                    _remove_results(staging, allowed)
            raise
