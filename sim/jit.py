"""The one way kernels are compiled: numba ``njit`` with the on-disk cache.

numba's cache notices an edit to a function's own file but not to the
kernels it calls from other files, so a stale cached caller would silently
run old equations. The cache therefore lives in a folder named by a hash of
every module of the ``sim`` and ``icarl`` packages: any edit compiles afresh.
Set ``NUMBA_CACHE_DIR`` to move it: the hash-named folder then goes inside
that one (a bare NUMBA_CACHE_DIR would bring the stale callers back).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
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


if "NUMBA_CACHE_DIR" in os.environ:
    _BASE = Path(os.environ["NUMBA_CACHE_DIR"]) / "icarl-testbed"
else:
    _BASE = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "icarl-testbed" / "numba"
numba.config.CACHE_DIR = str(_BASE / _source_hash())

# Before any kernel of this process is compiled: no index file yet.
_COLD = not any(Path(numba.config.CACHE_DIR).rglob("*.nbi"))


def cache_is_cold() -> bool:
    """Whether no kernel of these sources was in the on-disk cache when this
    process started: the first run compiles them all (seconds), later ones
    load them."""
    return _COLD


@contextlib.contextmanager
def compiling() -> Iterator[None]:
    """Around a first call of the kernels: numba writes its cache then, and
    a write that fails (a full disk, a read-only home) names no file. Such
    an ``OSError`` is raised again naming the cache folder."""
    try:
        yield
    except OSError as err:
        if err.filename is not None or err.errno is None:
            raise
        raise OSError(err.errno, f"{err.strerror} (writing numba's kernel cache in {numba.config.CACHE_DIR}; "
                                 "set NUMBA_CACHE_DIR to put it elsewhere)") from None


kernel = njit(cache=True)
"""Decorator for every compiled kernel of the project."""

step_kernel = njit(cache=True, _nrt=False)
"""For the small kernels that run every time step and allocate nothing.
Compiled without numba's reference counting: with it, passing the learner's
arrays costs each call about 50-75 ns of atomic increments and decrements,
three times the arithmetic (measured with a loop of ``icarl.learner.act``:
85 ns with, 20 ns without)."""

inline_step_kernel = njit(cache=True, _nrt=False, inline="always")
"""A :data:`step_kernel` that numba inlines into every compiled caller, for
the per-step kernels that take many arguments (``icarl.learner.act`` takes the
learner's 23 constants and ten arrays, which a call must move every step),
and the selection it calls (``icarl.learner.select``, ``network.select_1d``,
``network.select_2d_cached``): a kernel not marked is called, not
inlined, even from the body of one that is, and ``act``'s call of
``select`` moved the 23 constants onto the stack at every step (the baseline's
``run_fast`` step went from 124-127 to 84-88 ns, bit for bit the same).
Inlining pays most in a caller compiled without reference counting too
(``icarl.fast.run_trials``): in one with it, the inlined body's arrays are
counted."""
