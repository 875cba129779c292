"""Atomic file output: a reader never sees a half-written file, and a file
written survives a crash of the machine (its data reach the disk before its
name does)."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import re
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

import numpy as np

from icarl.errors import UserError
from icarl.interrupts import ctrl_c_deferred


LOCK_NAME = ".lock"
"""The file in a run or sweep directory that a process working in it holds a lock on."""
REPORT_LOCK_NAME = ".report.lock"
"""The lock a sweep report's writer holds in its directory (``icarl.report``):
a report may be written beside a running sweep, which holds the other."""


@contextlib.contextmanager
def directory_lock(directory: str | Path, name: str = LOCK_NAME, wait: bool = False) -> Iterator[None]:
    """Hold an exclusive lock on ``directory`` (which must exist) while the
    block runs: :class:`UserError` if another process holds it, so that two
    runs never write one directory. The lock is released when its holder
    exits, however it exits; the empty lock file stays. ``name`` is the lock
    file's; with ``wait``, another holder is waited for instead, saying so
    on standard error."""
    path = Path(directory) / name
    try:
        fh = open(path, "a")
    except OSError as err:
        raise UserError(f"cannot write to output directory {directory}: {err.strerror or err}") from None
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if not wait:
                raise
            print(f"waiting for another icarl process to release {path}", file=sys.stderr)
            fcntl.flock(fh, fcntl.LOCK_EX)
    except BlockingIOError:
        fh.close()
        raise UserError(f"{directory} is in use by another icarl process (it holds {path}): "
                        "wait for it to finish, or choose another --out") from None
    try:
        yield
    finally:
        fh.close()


def _sync_file(path: str | Path) -> None:
    """Flush the data of the file at ``path`` to the disk: a failure to write
    them (EIO, ENOSPC) is raised. A file system that cannot sync (EINVAL:
    some FUSE and network mounts), or a file this process may write but not
    open again (a umask without the owner's read bit), is passed over."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except PermissionError:
        return
    try:
        os.fsync(fd)
    except OSError as err:
        if err.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EBADF):
            raise
    finally:
        os.close(fd)


def _sync_directory(path: str | Path) -> None:
    """Flush a directory's entries to the disk, as far as it can be: the file
    renamed into it is in place whatever this gives (a directory this process
    may write but not read cannot be opened to sync), so no error is raised."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (ending in ``suffix``, for
    writers that choose a format by it); on success sync it to the disk and
    rename it over ``path`` with the permissions a plain new file would get,
    then sync the directory (so that after a crash of the machine ``path``
    holds the old file or the whole new one, never a cut-short or empty
    one); on error remove it."""
    path = Path(path)
    tmp = ""
    try:
        with ctrl_c_deferred():  # a stop between the two would leave the file with no one to remove it
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
            os.close(fd)
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it private to its owner
        _sync_file(tmp)
        os.replace(tmp, path)
        _sync_directory(path.parent)
    except OSError as err:
        if tmp:
            Path(tmp).unlink(missing_ok=True)
        if tmp and err.filename not in (None, tmp):
            raise
        # a failed write (a full disk) names no file, or the hidden temporary one (made or not)
        raise OSError(err.errno, err.strerror or str(err), str(path)) from None
    except BaseException:
        if tmp:
            Path(tmp).unlink(missing_ok=True)
        raise


_TEMPORARY = re.compile(r"\.(?P<name>.+)\.[a-z0-9_]{8}\.tmp")
"""The name :func:`atomic_path` gives its temporary file for ``name`` (the
eight characters are :func:`tempfile.mkstemp`'s)."""


def remove_stale_temporaries(directory: str | Path, owned: Callable[[str], bool]) -> None:
    """Remove from ``directory`` the temporary files of :func:`atomic_path`
    for the names that ``owned`` accepts, which a writer killed mid-write (a
    SIGKILL, a crash of the machine) left behind. Only for a directory whose
    lock (:func:`directory_lock`) this process holds, and names only its
    holder writes: then no live writer owns one of them."""
    try:
        entries = list(os.scandir(directory))
    except OSError:
        return
    for entry in entries:
        match = _TEMPORARY.fullmatch(entry.name)
        if match and owned(match["name"]) and entry.is_file(follow_symlinks=False):
            with contextlib.suppress(OSError):  # left for later: nothing depends on it
                os.unlink(entry.path)


def write_json(path: str | Path, data: Any) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2) + "\n")


def path_arg(text: str) -> Path:
    """argparse's type for a path flag: ``Path("")`` is the current
    directory, which no one means by an empty argument (an unset shell
    variable, most likely)."""
    if text == "":  # (" " is a name, if an odd one)
        import argparse

        raise argparse.ArgumentTypeError(f"an empty path ({text!r})")
    return Path(text)


def unused_name(path: Path) -> Path:
    """``path``, or if something is there, ``PATH.1``, ``PATH.2``, ...: the
    first free name, for a file kept aside that must not replace one kept
    before it."""
    candidate, n = path, 0
    while candidate.exists() or candidate.is_symlink():
        n += 1
        candidate = path.with_name(f"{path.name}.{n}")
    return candidate


def unreadable(path: str | Path, err: OSError) -> UserError:
    """The error of a file that is there but may not be read (its
    permissions, a directory in its place): not a damaged file, which the
    readers' callers advise deleting, and which this may well not be."""
    return UserError(f"cannot read {path}: {err.strerror or err}")


def read_npz(path: str | Path, names: Iterable[str], optional: Iterable[str] = ()) -> dict[str, np.ndarray]:
    """The arrays ``names`` of the ``.npz`` file at ``path``, and those of
    ``optional`` that it has. Raises
    ``FileNotFoundError`` if there is no file, :func:`unreadable`'s error
    if it may not be read, and ``ValueError`` saying what
    is wrong (empty, not a valid .npz file, an array missing) otherwise:
    numpy's own message for a file that is not a zip archive advises
    ``allow_pickle=``, which is the wrong advice for a damaged file."""
    path, names = Path(path), tuple(names)
    try:
        if path.stat().st_size == 0:
            raise ValueError("the file is empty")
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):  # a bare .npy array
            raise ValueError("not a valid .npz file")
        with loaded as data:
            missing = [name for name in names if name not in data.files]
            if missing:
                raise ValueError(f"it has no array {missing[0]!r}")
            return {name: data[name] for name in (*names, *optional) if name in data.files}
    except FileNotFoundError:
        raise
    except (PermissionError, IsADirectoryError) as err:
        raise unreadable(path, err) from None
    except ValueError as err:
        if "allow_pickle" in str(err):  # numpy's word for "not a zip file", or an object array
            raise ValueError("not a valid .npz file") from None
        raise
    except OSError as err:
        raise ValueError(f"cannot read it: {err.strerror or err}") from None
    except MemoryError:  # a valid file too big for this machine is not damage
        raise
    # A file cut short fails in the zip directory, one damaged inside in zlib or
    # a CRC check; a flipped bit elsewhere in zipfile's flags ("encrypted",
    # "compression method not supported") or in an array's header (numpy
    # parses it as a Python literal) in as many other ways.
    except Exception:
        raise ValueError("not a valid .npz file") from None


def read_json_object(path: Path) -> dict[str, Any]:
    """The JSON object in the file at ``path``. Raises :func:`unreadable`'s
    error if it may not be read, and ``ValueError`` saying what is wrong
    (missing, not JSON, not an object) otherwise."""
    try:
        data = json.loads(path.read_text())
    except (PermissionError, IsADirectoryError) as err:
        raise unreadable(path, err) from None
    except (OSError, UnicodeDecodeError, ValueError) as err:  # json's errors are ValueErrors
        raise ValueError(f"not readable JSON ({err})") from None
    except RecursionError:  # arrays or objects nested thousands deep
        raise ValueError("not readable JSON (nested too deeply)") from None
    if not isinstance(data, dict):
        raise ValueError(f"not a JSON object but {type(data).__name__}")
    return data


def is_count(value: Any) -> bool:
    """Whether a value read from JSON is a whole number >= 0 (``true`` and
    ``"3"`` are not, though Python would take both)."""
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def check_output_file(path: Path, flag: str, example: str) -> None:
    """A :class:`UserError` naming ``flag`` when ``path`` is a directory or
    its folder is missing or not a folder: the checks a command makes of an
    output file before it starts the work that would fill it."""
    if path.is_dir():
        raise UserError(f"{flag} {path}: is a directory, give a file name such as {example}")
    if not path.parent.exists():
        raise UserError(f"{flag} {path}: folder {path.parent} does not exist")
    if not path.parent.is_dir():
        raise UserError(f"{flag} {path}: {path.parent} is not a folder")


def output_dir(path: str | Path) -> Path:
    """:func:`ensure_writable_dir` for a command's output directory: a
    :class:`UserError` naming the directory if it cannot be written."""
    try:
        return ensure_writable_dir(path)
    except OSError as err:
        raise UserError(f"cannot write to output directory {path}: {err.strerror or err}") from None


def check_lookup(path: str | Path, what: str = "output directory", to: str = "write to") -> Path:
    """``path``, or a :class:`UserError` naming it (as an output directory,
    or ``what``, which the command cannot ``to``) if the system cannot even
    look it up or, for a directory, look inside it (a name too long, a
    folder on the way, or the directory itself, that cannot be searched):
    ``Path.exists`` raises then."""
    path = Path(path)
    try:
        if path.is_dir():
            (path / LOCK_NAME).exists()  # the directory's own search permission
        else:
            path.exists()
    except OSError as err:
        raise UserError(f"cannot {to} {what} {path}: {err.strerror or err}") from None
    return path


@contextlib.contextmanager
def locked_output_dir(path: str | Path) -> Iterator[Path]:
    """:func:`output_dir`, then :func:`directory_lock` on it while the block
    runs. If the block fails having written nothing there, the directories
    this call created go again: a run refused before it began (a serial
    port that does not open, a Ctrl-C during the first compile) leaves no
    empty directory behind."""
    path = check_lookup(path)
    created = [p for p in (path, *path.parents) if not p.exists()]  # innermost first
    output_dir(path)
    with directory_lock(path):
        try:
            yield path
        except BaseException:
            try:
                if created and set(os.listdir(path)) <= {LOCK_NAME, REPORT_LOCK_NAME}:
                    (path / REPORT_LOCK_NAME).unlink(missing_ok=True)  # a report's, which stopped
                    (path / LOCK_NAME).unlink(missing_ok=True)  # still held: no one else can be using it
                    for directory in created:
                        directory.rmdir()
            except OSError:  # another's files are in one now, or it is gone: the failure is what to report
                pass
            raise


OUTPUT_MARKERS = {
    "train": ("summary.json", "checkpoint.json"),
    "reproduce": ("sweep.json",),
    "calibrate": ("calibrate.json",),
    "fidelity": ("fidelity.json",),
    # its runs, there from the first trial: robot_analog.json comes last
    "robot-analog": ("robot_analog.json", "baseline/run-0", "direct/run-0", "indexed/run-0"),
}
"""The files (and folders) by which each command's output directory is known."""


def whose_output(path: str | Path, besides: str) -> tuple[str, str] | None:
    """(command, marker) of the first command other than ``besides`` whose
    output the directory ``path`` holds (:data:`OUTPUT_MARKERS`), or ``None``."""
    for other, markers in OUTPUT_MARKERS.items():
        if other != besides:
            for name in markers:
                if (Path(path) / name).exists():
                    return other, name
    return None


def refuse_others_output(path: str | Path, command: str) -> None:
    """A :class:`UserError` if the directory ``path`` holds the output of
    another command (:func:`whose_output`): a sweep's files in a run's
    directory, or a run's in a sweep's, would read as one experiment."""
    found = whose_output(path, command)
    if found is not None:
        other, name = found
        # A directory written before these refusals may hold two commands'
        # output: moving the other's marker aside keeps this command's work.
        raise UserError(f"{path} holds the output of icarl {other} ({name}), not of icarl {command}: "
                        f"give another --out, or move {name} out of it if that output was left there")


@contextlib.contextmanager
def report_lock(directory: str | Path, names: Iterable[str]) -> Iterator[None]:
    """While the block writes the files ``names`` into ``directory``, hold
    its report lock (:data:`REPORT_LOCK_NAME`; another report being written
    there is waited for), having first removed the temporary files a killed
    writer of them left: for a writer that holds no lock of the directory's
    own (a sweep's report, which may be written beside the running sweep;
    a robot analog's, whose runs hold the locks)."""
    names = frozenset(names)
    with directory_lock(directory, REPORT_LOCK_NAME, wait=True):
        remove_stale_temporaries(directory, names.__contains__)
        yield


def ensure_writable_dir(path: str | Path) -> Path:
    """Create ``path`` if needed and prove a file can be written in it;
    raises ``OSError`` naming the problem."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(f"{path} exists and is not a directory")
    path.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=path, prefix=".write-test-"):
        pass
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
