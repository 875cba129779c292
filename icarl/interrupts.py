"""Stopping a command: Ctrl-C, and SIGTERM and SIGHUP taken as Ctrl-C.

Every ``icarl`` command runs inside :func:`stops_as_ctrl_c` (``icarl.cli``):
SIGTERM and SIGHUP (a batch scheduler's stop, ``timeout``, a closed
terminal) raise ``KeyboardInterrupt`` as Ctrl-C does, so that a command
saves what it has finished (a run's checkpoint, a sweep's cells) before it
exits, with status 128 + the signal's number (:func:`stop_signal`): 130
for Ctrl-C, 143 for SIGTERM, 129 for SIGHUP. By default they would end the
process at once, losing what was not yet saved. They stop a command even
where Ctrl-C is ignored: a background job of a non-interactive shell
inherits SIGINT ignored.

:func:`ctrl_c_deferred` holds any of them back to the end of a block.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator

STOPS = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None)
"""The signals :func:`stops_as_ctrl_c` takes as Ctrl-C."""

_stopped_by: int | None = None
_held: list[int] | None = None  # inside ctrl_c_deferred: the stop signals it holds back


def stop_signal() -> int:
    """The signal that stopped the command: the last SIGTERM or SIGHUP
    since :func:`stops_as_ctrl_c` began, else SIGINT (Ctrl-C)."""
    return signal.SIGINT if _stopped_by is None else _stopped_by


def _as_ctrl_c(number: int, frame: object) -> None:
    global _stopped_by
    _stopped_by = number
    if _held is not None:
        _held.append(number)
        return
    raise KeyboardInterrupt


@contextlib.contextmanager
def stops_as_ctrl_c() -> Iterator[None]:
    """SIGTERM and SIGHUP raise ``KeyboardInterrupt`` while the block runs
    (in the main thread; elsewhere, where no signal handler can be set,
    nothing changes)."""
    global _stopped_by
    _stopped_by = None
    try:
        previous = {s: signal.signal(s, _as_ctrl_c) for s in STOPS}
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        for number, handler in previous.items():
            # None: a handler not set from Python, which cannot be put back as it was
            signal.signal(number, signal.SIG_DFL if handler is None else handler)


@contextlib.contextmanager
def ctrl_c_deferred() -> Iterator[None]:
    """A Ctrl-C, SIGTERM or SIGHUP inside the block takes effect when the
    block ends, so that what it does (a trial's booking, a message to the
    recording's writer, a checkpoint) is not cut in half. A Ctrl-C then goes
    to the SIGINT handler the block found (and so is ignored where SIGINT
    is); a SIGTERM or SIGHUP raises ``KeyboardInterrupt``. Outside the main
    thread, where no signal arrives, it does nothing."""
    global _held
    caught: list[int] = []
    try:
        previous = signal.signal(signal.SIGINT, lambda number, frame: caught.append(number))
    except ValueError:  # not the main thread
        yield
        return
    outer, _held = _held, []
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)
        held, _held = _held, outer
    # (an error leaving the block is what is reported, and stops the run anyway)
    if held:
        if outer is not None:
            outer.extend(held)
        else:
            raise KeyboardInterrupt
    if caught:
        signal.raise_signal(signal.SIGINT)  # now, to the handler it was meant for
