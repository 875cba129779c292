"""The ``icarl`` command. Each subcommand lives in its own module, which
provides ``add_parser(subparsers)`` and sets a ``handler`` returning the exit
status. Only the module of the command being run is imported: the others
bring in MuJoCo, dm_control, rerun and OpenCV, which take about 1.5 s."""

from __future__ import annotations

import argparse
import importlib
import os
import select
import signal
import sys

from icarl import __version__
from icarl.errors import USERS_ERRNOS, ConfigError, MachineError, UserError
from icarl.interrupts import stop_signal, stops_as_ctrl_c

COMMANDS: dict[str, tuple[str, str]] = {
    "train": ("icarl.train", "train one learner for one run"),
    "reproduce": ("icarl.reproduce", "run the paper's sweep"),
    "calibrate": ("icarl.calibrate", "search the default schedules on case 1"),
    "fidelity": ("icarl.fidelity", "compare the MuJoCo rig with the kinematic rig"),
    "robot-analog": ("icarl.robot_analog", "the spec's physical-robot analog on the MuJoCo rig"),
    "render": ("icarl.render", "write an MP4 of episodes of a trained learner"),
    "emulate": ("hardware.emulator", "serve a simulated robot over a pseudo-terminal"),
    "budget": ("hardware.budget", "on-board memory and operations per system and size"),
}
"""Command name -> (module, the one-line help ``icarl --help`` lists; the
module's own parser must use the same, which a test checks)."""


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error on one line, exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser with ``command``'s full subparser (every command's if
    ``None``); each other command gets a placeholder with its one-line help,
    so that its module is not imported."""
    parser = _Parser(prog="icarl", description="ICARL truck-and-trailer testbed")
    parser.add_argument("--version", action="version", version=f"icarl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for name, (module, summary) in COMMANDS.items():
        if command is None or name == command:
            importlib.import_module(module).add_parser(sub)
        else:
            sub.add_parser(name, help=summary)
    return parser


def _parse(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """Parse ``argv``; an unknown option is reported by the command it was
    given to (``icarl train: error: unrecognized arguments: ...``), not by
    ``icarl`` as a whole."""
    if not _command(argv):
        strays = [word for word in argv if word not in ("-h", "--help", "--version")]
        if strays:
            parser.error(f"unrecognized arguments: {' '.join(strays)}")
    ns, extra = parser.parse_known_args(argv)
    if extra:
        subparsers = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        subparsers.choices[ns.command].error(f"unrecognized arguments: {' '.join(extra)}")
    return ns


def _command(argv: list[str]) -> str:
    """The command named on the line: its first word that is not an option."""
    return next((word for word in argv if not word.startswith("-")), "")


def _stdout_closed() -> bool:
    """Whether standard output is a pipe whose reader has gone; if so it is
    pointed at /dev/null, so that Python's flush at exit does not complain."""
    try:
        poll = select.poll()
        poll.register(sys.stdout.fileno(), select.POLLOUT)
        closed = any(events & select.POLLERR for _, events in poll.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll (Windows), or no real stdout (tests)
        return False
    if closed:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    return closed


def _flushed(status: int) -> int:
    """``status``, once standard output is flushed: what is still in its
    buffer (a short output, ``--version``) would otherwise meet a closed
    pipe at the interpreter's exit, with a message and status 120."""
    if sys.stdout is None:  # started with it closed (`icarl budget >&-`): print wrote nothing, nothing to flush
        return status
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        if _stdout_closed():
            return 1
        raise
    return status


def main(argv: list[str] | None = None) -> int:
    """Run the ``icarl`` command ``argv``; without it, the process's own
    command line, after which stop signals are ignored until the process
    exits (``icarl.interrupts``): its last line is then the last word."""
    own = argv is None
    argv = sys.argv[1:] if own else argv
    try:
        parser = build_parser(_command(argv))  # imports the command's module: numba, rerun, MuJoCo (a second)
        ns = _parse(parser, argv)
    except SystemExit as done:  # --help, --version, a usage error
        raise SystemExit(_flushed(done.code if isinstance(done.code, int) else 2 if done.code else 0)) from None
    except KeyboardInterrupt:  # before anything was done
        _say(f"icarl{' ' + _command(argv) if _command(argv) else ''}: interrupted")
        return 130
    try:
        with stops_as_ctrl_c(then_ignore=own):  # a scheduler's stop saves what is done, as Ctrl-C does
            return _flushed(int(ns.handler(ns) or 0))
    except (UserError, ConfigError) as err:
        _say(f"icarl {ns.command}: error: {err}")
        return 2
    except BrokenPipeError as err:
        if _stdout_closed():  # its reader is gone (`icarl budget | head`): stop quietly, as `cat` does
            return 1
        _say(f"icarl {ns.command}: error: {err}")
        return 1
    except OSError as err:  # the machine's, not the input's: a full disk, a file system gone read-only
        number = stop_signal()
        if number is not None:  # a terminal that hung up fails what is written to it: the stop's doing
            _say(f"icarl {ns.command}: stopped by {signal.Signals(number).name}: {err}")
            return 128 + number
        if err.errno in USERS_ERRNOS and err.filename is not None:  # a path given that no check caught
            _say(f"icarl {ns.command}: error: cannot use {err.filename}: {err.strerror}")
            return 2
        _say(f"icarl {ns.command}: error: {err}")
        return 1
    except MachineError as err:
        _say(f"icarl {ns.command}: error: {err}")
        return 1
    except MemoryError:  # the machine's too: what was asked for does not fit
        _say(f"icarl {ns.command}: error: out of memory: ask for fewer runs or trials, or a smaller size")
        return 1
    except KeyboardInterrupt as err:  # its message, if any, says what was kept
        number = stop_signal()
        how = "interrupted" if number is None else f"stopped by {signal.Signals(number).name}"
        _say(f"icarl {ns.command}: {how}" + (f": {err}" if err.args else ""))
        return 128 + (number or signal.SIGINT)


def _say(message: str) -> None:
    """The command's last line, on standard error: not at all where that
    cannot be written (a terminal that hung up), so that the exit status
    still says how the command ended."""
    try:
        print(message, file=sys.stderr)
    except OSError:
        pass


if __name__ == "__main__":
    sys.exit(main())
