"""Helpers shared by the tests of the ``icarl`` commands."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from icarl.cli import main
from icarl.train import TrainArgs, train


def one_line_error(capsys, argv: list[str]) -> str:
    """Run ``icarl ARGV``, which must fail on bad input: exit status 2 and
    one line on stderr, no traceback. Returns that line."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


def interrupted_then_resumed(tmp_path: Path, monkeypatch, args: dict, trials_done: int) -> None:
    """Run ``train`` (patched to be interrupted) into ``tmp_path/run``: its
    checkpoint holds ``trials_done`` trials; unpatched, the same command
    resumes to the outcomes of an uninterrupted run."""
    args = dict(args, out=tmp_path / "run", progress=False)
    with pytest.raises(KeyboardInterrupt):
        train(TrainArgs(**args))
    assert json.loads((tmp_path / "run" / "checkpoint.json").read_text())["trials_done"] == trials_done
    monkeypatch.undo()
    resumed = train(TrainArgs(**args))
    plain = {key: value for key, value in args.items() if key != "record"}
    whole = train(TrainArgs(**dict(plain, out=tmp_path / "whole")))
    assert (resumed["outcomes"], resumed["lengths"]) == (whole["outcomes"], whole["lengths"])


def killed_mid_write(path) -> None:
    """Leave what a writer SIGKILLed inside ``icarl.io.atomic_path`` for
    ``path`` leaves: its temporary file, half written."""
    code = ("import os, signal, sys\nfrom icarl.io import atomic_path\n"
            "with atomic_path(sys.argv[1]) as tmp:\n    tmp.write_bytes(b'half a')\n"
            "    os.kill(os.getpid(), signal.SIGKILL)\n")
    r = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True)
    assert r.returncode == -9, r.stderr


def source_copy(tmp_path: Path) -> Path:
    """The distribution's sources, copied to ``tmp_path / "src"`` to build
    from: a build in the checkout leaves ``build/`` there, whose stale
    modules (one since deleted) a later wheel would carry."""
    import shutil

    root = Path(__file__).resolve().parent.parent
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(root / name, src / name)
    for name in ("icarl", "sim", "hardware", "models"):
        shutil.copytree(root / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    return src


def ctrl_c_in_trial(monkeypatch, trial: int) -> None:
    """Patch ``icarl train``'s trial loop so that its ``trial``-th call of
    ``run_trial`` (1-based) is a Ctrl-C before the trial starts."""
    import icarl.train

    real, calls = icarl.train.run_trial, []

    def run_trial(*args, **kwargs):
        calls.append(None)
        if len(calls) == trial:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(icarl.train, "run_trial", run_trial)
