"""Stopping a command: Ctrl-C, and SIGTERM and SIGHUP taken as Ctrl-C.

Every ``icarl`` command runs inside :func:`stops_as_ctrl_c` (``icarl.cli``):
SIGTERM and SIGHUP (a batch scheduler's stop, ``timeout``, a closed
terminal) raise ``KeyboardInterrupt`` as Ctrl-C does, so that a command
saves what it has finished (a run's checkpoint, a sweep's cells) before it
exits, with status 128 + the signal's number (:func:`stop_signal`, 130
for Ctrl-C, 143 for SIGTERM, 129 for SIGHUP). By default they would end the
process at once, losing what was not yet saved. A signal the command was
started with ignored stays ignored: ``nohup`` (SIGHUP), and Ctrl-C in a
background job of a non-interactive shell (SIGINT); SIGTERM still stops
such a job. Only the first SIGTERM or SIGHUP counts: a shell that closes
sends its jobs SIGHUP again, which must not cut the saving short. Once
the ``icarl`` command itself has ended (``stops_as_ctrl_c(then_ignore=True)``),
all three are ignored for the rest of the process: Python's shutdown
(joining a sweep's worker pool, rerun's and logging's exit handlers, a
few tenths of a second) would otherwise meet a second signal with a
traceback after the command's last line, or die of it with another status.

:func:`ctrl_c_deferred` holds any of them back to the end of a block.

One handler serves all three signals for the whole command, and the blocks
only count up and down, so that no signal arriving between two statements
can leave a handler of a block that has ended.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

STOPS = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None)
"""The signals :func:`stops_as_ctrl_c` takes as Ctrl-C."""

_active = False  # inside stops_as_ctrl_c: its handler is set
_stopped_by: int | None = None  # the first SIGTERM or SIGHUP of the command
_deferring = 0  # how many ctrl_c_deferred blocks are open
_pending = False  # a signal came while one was: raise when the last closes


def stop_signal() -> int | None:
    """The first SIGTERM or SIGHUP since :func:`stops_as_ctrl_c` began, or
    ``None``: a ``KeyboardInterrupt`` without one was Ctrl-C."""
    return _stopped_by


def _on_signal(number: int, frame: object) -> None:
    global _stopped_by, _pending
    if number != signal.SIGINT:
        if _stopped_by is not None:
            return  # the command is stopping already
        _stopped_by = number
    if _deferring:
        _pending = True
        return
    _pending = False
    raise KeyboardInterrupt


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def stops_as_ctrl_c(then_ignore: bool = False) -> Iterator[None]:
    """While the block runs, SIGTERM and SIGHUP raise ``KeyboardInterrupt``
    as Ctrl-C does, each unless it was ignored (in the main thread;
    elsewhere, where no signal handler can be set, nothing changes). After
    it, the handlers are put back as they were, or with ``then_ignore``
    (the process's own command, which exits next) all three are ignored."""
    global _active, _stopped_by, _pending
    if _active or not _main_thread():
        yield
        return
    _stopped_by, _pending = None, False
    previous = {}
    try:
        for number in (signal.SIGINT, *STOPS):
            if signal.getsignal(number) is not signal.SIG_IGN:
                previous[number] = signal.signal(number, _on_signal)
        _active = True
        yield
    finally:
        _active = False
        for number, handler in previous.items():
            # None: a handler not set from Python, which cannot be put back as it was
            signal.signal(number, signal.SIG_IGN if then_ignore else signal.SIG_DFL if handler is None else handler)


@contextlib.contextmanager
def ctrl_c_deferred() -> Iterator[None]:
    """A Ctrl-C, SIGTERM or SIGHUP inside the block takes effect when the
    block ends (the outermost, if they nest), so that what it does (a
    trial's booking, a message to the recording's writer, a cell's file) is
    not cut in half. An error leaving the block is what is reported
    instead. Outside :func:`stops_as_ctrl_c` the block sets its handler
    for its own length. Outside the main thread, where no signal arrives,
    it does nothing."""
    global _deferring, _pending
    if not _main_thread():
        yield
        return
    with contextlib.nullcontext() if _active else stops_as_ctrl_c():
        _deferring += 1
        stop = False
        try:
            yield
        finally:
            _deferring -= 1
            if not _deferring:
                stop, _pending = _pending, False
        if stop:
            raise KeyboardInterrupt
