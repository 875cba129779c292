"""The recording's writer process: its entry point and message loop.

:class:`icarl.recording.Recorder` runs :func:`main` in a fresh interpreter
with the two ends of its pipes. The process first starts an :class:`Inbox`,
a thread that reads the run's messages off the pipe into memory, and only
then imports Rerun and the :class:`icarl.recording_writer.Writer` (about half
a second). The pipe holds some two dozen trials, so without the inbox the run
would stop and wait for the writer's imports once it filled; with it the run
goes straight on. This module imports nothing heavy, for that reason.
"""

from __future__ import annotations

import gc
import os
import pickle
import queue
import re
import signal
import sys
import tempfile
import threading
from multiprocessing.connection import Connection
from typing import BinaryIO

STOPS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""The stop signals the writer leaves to the run (:func:`main`)."""


class Inbox:
    """The run's messages, read off the pipe by a thread as they come."""

    def __init__(self, read_fd: int) -> None:
        self._conn = Connection(read_fd, writable=False)
        self._messages: queue.SimpleQueue = queue.SimpleQueue()
        threading.Thread(target=self._read, name="icarl-recording-inbox", daemon=True).start()

    def _read(self) -> None:
        while True:
            try:
                self._messages.put(self._conn.recv_bytes())
            except BaseException:  # the run closed the pipe, or died (or, never yet, anything else)
                self._messages.put(None)  # so the writer closes the file rather than wait for ever
                return

    def recv(self) -> object:
        """The next message; ``EOFError`` once the run's end of the pipe is closed."""
        data = self._messages.get()
        if data is None:
            self._messages.put(None)  # and again on a later call
            raise EOFError
        return pickle.loads(data)


def capture_native_log() -> BinaryIO:
    """Send what Rerun's native logger writes (to file descriptor 2) to a
    file in memory, and keep ``sys.stderr``, where the writer's own one-line
    warnings go, on the real standard error. A failing file sink logs an
    error every flush after the first (6 to 36 lines in runs here whose file could not grow);
    the run reports the first one's cause on its one line instead. In memory,
    since the disk may be the one that is full."""
    try:
        log = os.fdopen(os.memfd_create("icarl-rerun-log"), "w+b")
    except (AttributeError, OSError):  # no memfd (not Linux): a temporary file
        log = tempfile.TemporaryFile()
    sys.stderr.flush()
    sys.stderr = open(os.dup(2), "w", buffering=1, encoding="utf-8", errors="replace")
    os.dup2(log.fileno(), 2)
    return log


_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_NATIVE_ERROR = re.compile(r"\bERROR\s+[\w:]+:\s+(.*)")


def _native_lines(log: BinaryIO) -> list[str]:
    log.seek(0)
    lines = [_ANSI.sub("", line) for line in log.read().decode("utf-8", errors="replace").splitlines()]
    log.seek(0, os.SEEK_END)
    return lines


def first_native_error(log: BinaryIO | None) -> str:
    """The message of the first error in the native log (``""`` if none)."""
    for line in _native_lines(log) if log is not None else ():
        match = _NATIVE_ERROR.search(line)
        if match:
            return match.group(1).strip()
    return ""


def relay_other_output(log: BinaryIO | None) -> None:
    """Copy to standard error what native code wrote that is not a logged
    error (a panic, a fatal error): it is not for the writer to hide."""
    for line in _native_lines(log) if log is not None else ():
        if line.strip() and not _NATIVE_ERROR.search(line):
            print(line, file=sys.stderr)


SYNC_POLL_S = 1.0
"""How long one wait for the file lasts before the native log is checked."""


def sync(writer, native_log: BinaryIO | None) -> None:
    """Flush the writer and wait until the file holds everything sent. Rerun
    reports a file sink that died meanwhile (a full disk) only in its native
    log, while the flush waits on; so it is waited for a second at a time and
    given up once that log has an error (without the log, after the writer's
    ``CLOSE_TIMEOUT_S``)."""
    from icarl.recording_writer import CLOSE_TIMEOUT_S

    waited = 0.0
    while True:
        try:
            writer.flush(wait=True, timeout_s=SYNC_POLL_S)
            return
        except Exception:
            waited += SYNC_POLL_S
            if first_native_error(native_log) or waited >= CLOSE_TIMEOUT_S:
                raise


def main(read_fd: int, write_fd: int, capture_log: bool = True) -> None:
    """Read the setup, then log each message, flush after each trial, and
    close the file on ``close`` or when the run's process is gone (EOF).
    ``capture_log``: see :func:`capture_native_log` (off when the user has
    set ``RUST_LOG``, and so asked to see that log)."""
    # Ctrl-C, and a hangup or terminate sent to the whole process group (a
    # closed terminal, `timeout`, a batch scheduler), are the run's to act on:
    # the writer finishes what it was sent and closes the file on EOF.
    for signum in STOPS:
        signal.signal(signum, signal.SIG_IGN)  # (which also drops one held back since the start)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOPS)  # the run started this process with them blocked
    inbox = Inbox(read_fd)
    native_log = capture_native_log() if capture_log else None
    replies = Connection(write_fd, readable=False)
    try:
        from icarl.recording_writer import Writer  # the heavy import, once the inbox is reading

        writer = Writer(inbox.recv())
        # what is imported and set up lives as long as the process: keep the
        # cyclic collector from walking it again and again, once per trial
        gc.freeze()
        while True:
            try:
                message = inbox.recv()
            except EOFError:
                break  # the run died: keep what we have
            kind = message[0]
            if kind == "close":
                break
            if kind == "flush":
                # started, not waited for: a trial's data reaches the file within
                # moments without the writer stalling on every trial (sync waits)
                writer.flush(wait=False)
            elif kind == "sync":
                sync(writer, native_log)
                try:
                    replies.send(("synced", ""))
                except OSError:  # BrokenPipeError: the run is gone, and the trials it sent are still to write
                    pass
            elif kind == "world":
                writer.world(*message[1:])
            elif kind == "learner":
                writer.learner(*message[1:])
        sync(writer, native_log)
        writer.close()
        relay_other_output(native_log)
        reported = first_native_error(native_log)
        if reported:  # and yet the file was written
            print(f"icarl: warning: the recording's writer reported: {reported}", file=sys.stderr)
    except Exception as err:  # reported by the run, on one line
        try:
            detail = str(err).splitlines()[0] if str(err) else ""  # Rerun's messages can run to several lines
            # the native log's first error is the cause; what the SDK raised
            # after it ("Flush timed out") says less
            cause = first_native_error(native_log)
            replies.send(("error", cause or f"{type(err).__name__}: {detail}"))
        except (BrokenPipeError, OSError):
            cause = ""
        relay_other_output(native_log)
        if cause:
            # The file sink has died. At the interpreter's exit Rerun would
            # disconnect the recording, which then hangs; the file has failed,
            # and there is nothing left to save.
            sys.stderr.flush()
            os._exit(1)
        raise SystemExit(1) from None  # Rerun finishes what the file holds
