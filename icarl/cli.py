"""The ``icarl`` command. Each subcommand lives in its own module, which
provides ``add_parser(subparsers)`` and sets a ``handler`` returning the exit
status."""

from __future__ import annotations

import argparse
import importlib
import sys

from icarl import __version__
from icarl.config import ConfigError
from icarl.errors import UserError

COMMANDS = (
    "icarl.train", "icarl.reproduce", "icarl.calibrate", "icarl.fidelity", "icarl.robot_analog",
    "icarl.render", "hardware.emulator", "hardware.budget",
)


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error on one line, exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="icarl", description="ICARL truck-and-trailer testbed")
    parser.add_argument("--version", action="version", version=f"icarl {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    ns = parser.parse_args(argv)
    try:
        return int(ns.handler(ns) or 0)
    except (UserError, ConfigError) as err:
        print(f"icarl {ns.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"icarl {ns.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
