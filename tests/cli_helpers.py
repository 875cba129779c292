"""Helpers shared by the tests of the ``icarl`` commands."""

from icarl.cli import main


def one_line_error(capsys, argv: list[str]) -> str:
    """Run ``icarl ARGV``, which must fail on bad input: exit status 2 and
    one line on stderr, no traceback. Returns that line."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err
