"""The one way kernels are compiled: numba ``njit`` with the on-disk cache.

numba's cache notices an edit to a function's own file but not to the
kernels it calls from other files, so a stale cached caller would silently
run old equations. The cache therefore lives in a folder named by a hash of
every module of the ``sim`` and ``icarl`` packages: any edit compiles afresh.
Set ``NUMBA_CACHE_DIR`` to move it: the hash-named folder then goes inside
that one (a bare NUMBA_CACHE_DIR would bring the stale callers back).
Where it cannot be written, the temporary folder holds it
(:func:`_cache_folder`).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import stat
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numba
from numba import njit

_ROOT = Path(__file__).resolve().parent.parent


def _source_hash(root: Path = _ROOT) -> str:
    """The cache folder's name: numba's version and every module of the
    ``sim`` and ``icarl`` packages under ``root``, names and contents."""
    digest = hashlib.sha256(numba.__version__.encode())
    for package in ("sim", "icarl"):
        for path in sorted((root / package).glob("*.py")):
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _writable(folder: Path) -> str | None:
    """Why numba could not keep its cache in ``folder`` (made if missing), or
    ``None``: it needs to write there, even to load what is cached."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as err:
        return err.strerror or str(err)
    return None


def _cache_folder() -> Path | None:
    """The cache folder: ``$NUMBA_CACHE_DIR/icarl-testbed/<hash>`` or the
    user's cache (``$XDG_CACHE_HOME`` or ``~/.cache``); where that cannot be
    written (a read-only or missing home, an unwritable NUMBA_CACHE_DIR),
    a private one in the temporary folder, with a line on standard error;
    ``None`` (no disk cache: each process compiles, seconds) where neither
    can be. numba would otherwise refuse every kernel as its module is
    imported, ``icarl --help`` included."""
    name = _source_hash()
    inherited, _, folder = os.environ.get(_CHOSEN, "").partition(":")
    if inherited == name:  # a process of these sources, such as the run's recording writer
        return Path(folder) if folder else None
    if os.environ.get("NUMBA_CACHE_DIR"):  # (numba too takes an empty one for none)
        wanted = Path(os.environ["NUMBA_CACHE_DIR"]) / "icarl-testbed" / name
    elif os.environ.get("XDG_CACHE_HOME"):
        wanted = Path(os.environ["XDG_CACHE_HOME"]) / "icarl-testbed" / "numba" / name
    else:
        home = os.path.expanduser("~")  # ("~" itself when there is no home at all)
        wanted = Path(home) / ".cache" / "icarl-testbed" / "numba" / name if home != "~" else None
    problem = "no home folder" if wanted is None else _writable(wanted)
    if problem is None:
        return wanted
    where = "a home folder" if wanted is None else wanted
    fallback = _private_temporary_folder()
    if fallback is not None and _writable(fallback / name) is None:
        print(f"icarl: cannot keep numba's kernel cache in {where} ({problem}); using {fallback / name} "
              "(set NUMBA_CACHE_DIR to choose)", file=sys.stderr)
        os.environ[_CHOSEN] = f"{name}:{fallback / name}"
        return fallback / name
    print(f"icarl: cannot keep numba's kernel cache in {where} ({problem}), nor in the temporary folder: "
          "compiling without one, seconds at each start (set NUMBA_CACHE_DIR to a folder that can be "
          "written)", file=sys.stderr)
    os.environ[_CHOSEN] = f"{name}:"
    return None


_CHOSEN = "ICARL_KERNEL_CACHE_CHOSEN"
"""Where :func:`_cache_folder` moved the cache, as ``<hash>:<folder>``
(no folder: none), for the processes this one starts: they take it, and
say nothing more, if they run the same sources."""


def _private_temporary_folder() -> Path | None:
    """``<tmp>/icarl-testbed-<uid>``, made for this user alone, or ``None``
    if it is another's or others may write it: numba loads what it finds
    there, and a shared temporary folder is anyone's to fill."""
    folder = Path(tempfile.gettempdir()) / f"icarl-testbed-{os.getuid()}"
    try:
        folder.mkdir(mode=0o700, exist_ok=True)
        info = os.lstat(folder)
    except OSError:
        return None
    if not stat.S_ISDIR(info.st_mode) or info.st_uid != os.getuid() or info.st_mode & 0o022:
        return None
    return folder


_FOLDER = _cache_folder()
_CACHE = _FOLDER is not None
if _CACHE:
    numba.config.CACHE_DIR = str(_FOLDER)

# Before any kernel of this process is compiled: no index file yet.
_COLD = not _CACHE or not any(_FOLDER.rglob("*.nbi"))


def cache_is_cold() -> bool:
    """Whether no kernel of these sources was in the on-disk cache when this
    process started: the first run compiles them all (seconds), later ones
    load them."""
    return _COLD


@contextlib.contextmanager
def compiling() -> Iterator[None]:
    """Around a first call of the kernels: numba writes its cache then, and
    a write that fails (a full disk; an unwritable folder is found before,
    :func:`_cache_folder`) names no file. Such an ``OSError`` is raised
    again naming the cache folder."""
    try:
        yield
    except OSError as err:
        if err.filename is not None or err.errno is None:
            raise
        raise OSError(err.errno, f"{err.strerror} (writing numba's kernel cache in {numba.config.CACHE_DIR}; "
                                 "set NUMBA_CACHE_DIR to put it elsewhere)") from None


kernel = njit(cache=_CACHE)
"""Decorator for every compiled kernel of the project."""

step_kernel = njit(cache=_CACHE, _nrt=False)
"""For the small kernels that run every time step and allocate nothing.
Compiled without numba's reference counting: with it, passing the learner's
arrays costs each call about 50-75 ns of atomic increments and decrements,
three times the arithmetic (measured with a loop of ``icarl.learner.act``:
85 ns with, 20 ns without)."""

inline_step_kernel = njit(cache=_CACHE, _nrt=False, inline="always")
"""A :data:`step_kernel` that numba inlines into every compiled caller, for
the per-step kernels that take many arguments (``icarl.learner.act`` takes the
learner's 23 constants and ten arrays, which a call must move every step),
and the selection it calls (``icarl.learner.select``, ``network.select_1d``,
``network.select_2d_cached``): a kernel not marked is called, not
inlined, even from the body of one that is, and ``act``'s call of
``select`` moved the 23 constants onto the stack at every step (the baseline's
``run_fast`` step went from 124-127 to 84-88 ns, bit for bit the same).
Inlining pays most in a caller compiled without reference counting too
(``icarl.fast.run_lanes``): in one with it, the inlined body's arrays are
counted."""

rig_kernel = njit(cache=_CACHE, _nrt=False, error_model="numpy")
"""For the rig's equations (``sim.kinematics``): a :data:`step_kernel` with
numpy's error model, so a float division by zero gives inf or NaN, as the
hardware does, rather than raising. Under Python's model every division
carries a test and a branch to raise ``ZeroDivisionError``, and LLVM does not
vectorize a loop with such a branch: the loops over lanes of the fast path
(``sim.kinematics.step_lanes``) need none. No division of the equations can
be by zero on finite states, so the two models give the same numbers."""

inline_rig_kernel = njit(cache=_CACHE, _nrt=False, error_model="numpy", inline="always")
"""A :data:`rig_kernel` that numba inlines into every compiled caller: the
rig's equations as functions of numbers, which the one-rig kernels and the
loops over lanes call (see :data:`inline_step_kernel`). Inlined, a body takes
the caller's error model, so a caller's division test stays out of a loop
over lanes only if that loop is a :data:`rig_kernel`."""
