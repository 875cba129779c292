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
import pickle
import queue
import signal
import threading
from multiprocessing.connection import Connection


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


def main(read_fd: int, write_fd: int) -> None:
    """Read the setup, then log each message, flush after each trial, and
    close the file on ``close`` or when the run's process is gone (EOF)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the run's to handle; we finish the file
    inbox = Inbox(read_fd)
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
                writer.flush(wait=True)
                replies.send(("synced", ""))
            elif kind == "world":
                writer.world(*message[1:])
            elif kind == "learner":
                writer.learner(*message[1:])
        writer.close()
    except Exception as err:  # reported by the run, on one line
        try:
            detail = str(err).splitlines()[0] if str(err) else ""  # Rerun's messages can run to several lines
            replies.send(("error", f"{type(err).__name__}: {detail}"))
        except (BrokenPipeError, OSError):
            pass
        raise SystemExit(1) from None
