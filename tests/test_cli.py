"""``icarl train`` end to end: outputs, determinism, bad input."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import icarl as icarl_package
from icarl.cli import main
from icarl.config import Config
from icarl.learner import Learner
from sim.jit import _ROOT, _source_hash
from cli_helpers import one_line_error


def icarl(*args, cwd=None, **kw):
    return subprocess.run([sys.executable, "-m", "icarl.cli", *args], capture_output=True, text=True,
                          cwd=cwd, **kw)


def test_train_writes_a_complete_run_directory(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--system", "baseline", "--size", "4", "--trials", "30", "--seed", "3",
                 "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for key in ("ultimate_success_rate", "system", "size", "case", "trials", "seed", "outcomes", "lengths"):
        assert key in summary
    assert (summary["system"], summary["size"], summary["case"], summary["trials"], summary["seed"]) == \
        ("baseline", 4, 1, 30, 3)
    assert len(summary["outcomes"]) == len(summary["lengths"]) == 30 and summary["aborted"] == 0
    assert summary["ultimate_success_rate"] == pytest.approx(np.mean(summary["successes"][-50:]))
    assert set(summary["outcomes"]) <= {"success", "failure"}
    assert summary["successes"] == [int(o == "success") for o in summary["outcomes"]]
    assert summary["rig"] == "kinematic" and "model_sha256" not in summary and "resumes" not in summary
    assert summary["version"] == icarl_package.__version__ and summary["numerics"] == icarl_package.NUMERICS
    assert summary["config"] == Config.defaults("baseline").to_dict()
    assert summary["elapsed_s"] > 0
    learner = Learner.load(out / "learner.npz")
    assert learner.trial == 30 and learner.system == "baseline"
    assert (out / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(out.glob("*.tmp")) and not list(out.glob(".*.tmp"))
    umask = os.umask(0)
    os.umask(umask)
    for name in ("summary.json", "learner.npz", "learning_curve.png"):  # as a plain new file, not private
        assert (out / name).stat().st_mode & 0o777 == 0o666 & ~umask
    printed = capsys.readouterr().out
    assert f"ultimate success rate: {summary['ultimate_success_rate']:.3f}" in printed


def test_same_seed_same_outcomes_different_seed_different(tmp_path):
    def outcomes(seed, name):
        out = tmp_path / name
        main(["train", "--size", "6", "--trials", "80", "--seed", str(seed), "--out", str(out), "--no-progress"])
        s = json.loads((out / "summary.json").read_text())
        return s["outcomes"], s["lengths"]

    a, b, c = outcomes(5, "a"), outcomes(5, "b"), outcomes(6, "c")
    assert a == b
    assert a != c


def test_default_run_learns_baseline(tmp_path):
    """The issue's check: baseline, size 8, case 1, 500 trials, seed 0 -> >= 0.85."""
    out = tmp_path / "base"
    assert main(["train", "--system", "baseline", "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trials"] == 500 and summary["size"] == 8 and summary["case"] == 1
    assert summary["ultimate_success_rate"] >= 0.85


@pytest.mark.parametrize("args,match", [
    (["--system", "fancy"], "unknown system 'fancy'"),
    (["--case", "3"], "unknown case 3"),
    (["--rig", "warp"], "unknown rig 'warp'"),
    (["--size", "1"], "--size must be in 2..100, got 1"),
    (["--size", "101"], "--size must be in 2..100, got 101"),
    (["--seed", "-1"], "--seed must be non-negative, got -1"),
    (["--rig", "serial:/dev/null?timeout=0"], "serial timeouts must be positive and finite"),
    (["--rig", "serial:/dev/null?timeout=nan"], "serial timeouts must be positive and finite"),
    (["--rig", "serial:/dev/null?reset_timeout=inf"], "serial timeouts must be positive and finite"),
    (["--rig", "serial:/dev/null?reset_timeout=1e300"], "serial options let one request wait 4e+300 s for its reply"),
    (["--rig", "serial:/dev/null?retries=100000000"], "serial options let one request wait 1e+09 s for its reply "
                                                     "((retries + 1) x reset_timeout or timeout): at most 3600 s"),
    (["--rig", "serial:/dev/null?retries=360&timeout=10&reset_timeout=10"], "wait 3610 s for its reply"),
    (["--rig", "serial:/dev/null?retries=-1"], "serial option retries must be at least 0, got -1"),
    (["--rig", "serial:/dev/null?abort_limit=0"], "serial option abort_limit must be in 1..100, got 0"),
    (["--rig", "serial:/dev/null?abort_limit=101"], "serial option abort_limit must be in 1..100, got 101"),
    (["--rig", "serial:?timeout=1"], "serial rig must be named serial:PORT (e.g. serial:/dev/ttyUSB0), got "
                                     "'serial:?timeout=1'"),
    (["--trials", "0"], "--trials must be at least 1"),
    (["--trials", "-4"], "--trials must be at least 1"),
    (["--size", "many"], "invalid int value"),
    (["--bogus"], "icarl train: error: unrecognized arguments: --bogus"),
])
def test_bad_input_one_line_exit_2(tmp_path, args, match):
    r = icarl("train", "--trials", "2", "--out", str(tmp_path / "x"), "--no-progress", *args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and match in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_a_bad_rig_or_record_path_creates_nothing(tmp_path):
    """The flags are checked before the run directory or the recording file exists."""
    r = icarl("train", "--rig", "warp", "--out", str(tmp_path / "x"), "--record", str(tmp_path / "x.rrd"))
    assert r.returncode == 2 and "unknown rig 'warp'" in r.stderr
    assert not (tmp_path / "x").exists() and not (tmp_path / "x.rrd").exists()
    r = icarl("train", "--rig", "mujoco", "--out", str(tmp_path / "x"), "--config", str(_config(
        tmp_path, f'[mujoco]\nmodel = "{tmp_path / "missing.xml"}"\n')))
    assert r.returncode == 2 and f"MuJoCo model not found: {tmp_path / 'missing.xml'}" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "x").exists()


def _config(tmp_path, text):
    path = tmp_path / "c.toml"
    path.write_text(text)
    return path


def test_default_run_directories_keep_experiments_apart(tmp_path):
    """The README's quick start, then the MuJoCo and serial commands of the
    docs and a short run, each without --out: each gets its own directory,
    so none meets another's finished run."""
    from icarl.train import TrainArgs

    assert TrainArgs().run_dir().name == "indexed-size8-case1-seed0"
    assert TrainArgs(rig="mujoco").run_dir().name == "indexed-size8-case1-seed0-mujoco"
    assert TrainArgs(rig="serial:/tmp/robot?timeout=0.1").run_dir().name == "indexed-size8-case1-seed0-serial"
    assert TrainArgs(trials=5, system="baseline").run_dir().name == "baseline-size8-case1-seed0-trials5"
    assert icarl("train", "--system", "baseline", "--trials", "5", "--no-progress", cwd=tmp_path).returncode == 0
    assert icarl("train", "--system", "baseline", "--trials", "6", "--no-progress", cwd=tmp_path).returncode == 0
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == [
        "baseline-size8-case1-seed0-trials5", "baseline-size8-case1-seed0-trials6"]


def test_a_finished_run_is_not_overwritten_by_another(tmp_path):
    out = str(tmp_path / "run")
    base = ["train", "--system", "baseline", "--size", "4", "--trials", "5", "--out", out, "--no-progress"]
    assert icarl(*base).returncode == 0
    first = (tmp_path / "run" / "summary.json").read_text()
    r = icarl(*base[:-3], "--seed", "1", "--out", out, "--no-progress")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "holds a finished run of another experiment (seed differs)" in r.stderr
    (tmp_path / "run" / "summary.json").write_text("{")  # damaged: said as such
    r = icarl(*base)
    assert r.returncode == 2 and "summary.json is not a run summary (" in r.stderr
    assert "another experiment" not in r.stderr
    (tmp_path / "run" / "summary.json").write_text(first)
    assert (tmp_path / "run" / "summary.json").read_text() == first
    again = icarl(*base)  # the same run: recomputed, identical
    assert again.returncode == 0
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["outcomes"] == json.loads(first)["outcomes"]


def _files_of_at_most_200_bytes() -> None:
    import resource

    resource.setrlimit(resource.RLIMIT_FSIZE, (200, 200))  # Python ignores SIGXFSZ: writes fail with EFBIG


def test_a_failing_file_system_is_one_line_exit_1(tmp_path):
    """An OSError past the input checks (here: a file size limit, as a full
    disk) is the machine's problem: one line, exit 1."""
    out = tmp_path / "run"
    r = icarl("train", "--system", "baseline", "--size", "4", "--trials", "3", "--out", str(out), "--no-progress",
              preexec_fn=_files_of_at_most_200_bytes)
    assert r.returncode == 1, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("icarl train: error: [Errno 27] File too large"), lines
    assert "Traceback" not in r.stderr
    sweep = tmp_path / "sweep"  # sweep.json was reported as an output directory that cannot be written (exit 2)
    r = icarl("reproduce", "--cases", "1", "--systems", "baseline", "--sizes", "2", "--runs", "2", "--trials", "5",
              "--no-progress", "--out", str(sweep), preexec_fn=_files_of_at_most_200_bytes)
    assert r.returncode == 1 and r.stderr.startswith("icarl reproduce: error: [Errno 27] File too large"), r.stderr


def test_a_path_in_the_way_past_the_input_checks_is_one_line_exit_2(tmp_path):
    """The figure's place taken by a directory: the user's to fix, named."""
    out = tmp_path / "run"
    (out / "learning_curve.png").mkdir(parents=True)
    r = icarl("train", "--system", "baseline", "--size", "4", "--trials", "3", "--out", str(out), "--no-progress")
    assert r.returncode == 2, r.stderr
    assert r.stderr == f"icarl train: error: cannot use {out / 'learning_curve.png'}: Is a directory\n"


_LONG = "a" * 300  # longer than a file name may be


@pytest.mark.parametrize("args", [
    ["render", _LONG],
    ["reproduce", "--from", _LONG],
    ["train", "--trials", "3", "--record", _LONG + ".rrd"],
    ["train", "--sweep-run", _LONG, "case1-direct-size05", "0"],
])
def test_a_path_the_system_cannot_look_up_is_one_line_exit_2(tmp_path, args):
    """These exited 1 with Python's errno, as the machine's failure."""
    r = icarl(*args, "--no-progress", cwd=tmp_path) if args[0] != "render" else icarl(*args, cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "File name too long" in r.stderr, r.stderr
    assert "[Errno" not in r.stderr
    if "--sweep-run" in args:  # read, not written
        assert r.stderr.startswith(f"icarl train: error: cannot read sweep directory {_LONG}: "), r.stderr


@pytest.mark.parametrize("args", [["budget"], ["train", "--trials", "3", "--no-progress", "--out", "run"]])
def test_a_closed_standard_output_is_no_error(tmp_path, args):
    """`icarl budget >&-`: Python's sys.stdout is None, and the final flush
    raised AttributeError with a traceback, exit 1, after the work was done."""
    r = icarl(*args, cwd=tmp_path, preexec_fn=lambda: os.close(1))
    assert r.returncode == 0 and r.stderr == "", r.stderr


def test_unknown_option_before_any_command():
    r = icarl("-x")
    assert r.returncode == 2 and r.stderr.strip() == "icarl: error: unrecognized arguments: -x"


def test_unwritable_output_path(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    r = icarl("train", "--trials", "2", "--out", str(blocker / "run"), "--no-progress")
    assert r.returncode == 2 and "cannot write to output directory" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("text,match", [
    ("[learner]\nnope = 1\n", "unknown key 'learner.nope'"),
    ("[learner\n", "malformed config file"),
])
def test_bad_config_file(tmp_path, text, match):
    path = tmp_path / "c.toml"
    path.write_text(text)
    r = icarl("train", "--trials", "2", "--config", str(path), "--out", str(tmp_path / "x"), "--no-progress")
    assert r.returncode == 2 and match in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_interrupted_run_leaves_no_summary(tmp_path, stop):
    """Ctrl-C, and SIGTERM or SIGHUP (a batch scheduler, `timeout`, a closed
    terminal) as Ctrl-C: every finished trial is saved, not only those up to
    the last checkpoint."""
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "icarl.cli", "train", "--trials", "1000000",
                             "--out", str(out)], stderr=subprocess.PIPE, text=True)
    _wait_for(proc, "trial/s")  # trials are running: the progress bar shows their rate
    proc.send_signal(stop)
    proc.wait(timeout=60)
    assert proc.returncode == 128 + stop
    assert not (out / "summary.json").exists()
    done = json.loads((out / "checkpoint.json").read_text())["trials_done"]
    assert done > 0
    last = proc.stderr.read().strip().splitlines()[-1]
    how = "interrupted" if stop == signal.SIGINT else f"stopped by {signal.Signals(stop).name}"
    trials = "1 finished trial" if done == 1 else f"{done} finished trials"
    assert last == (f"icarl train: {how}: {trials} and the learner saved in {out}; "
                    "rerun the same command to resume")


def _started_with_ctrl_c_ignored() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a background job of a non-interactive shell starts


def _wait_for(proc, unit: str) -> None:
    """Until the progress bar on the command's standard error shows a rate in ``unit``."""
    deadline, seen = time.monotonic() + 120, ""
    while time.monotonic() < deadline and not re.search(rf"\d{re.escape(unit)}", seen):
        chunk = proc.stderr.read(200)
        if not chunk:
            break
        seen += chunk
    assert re.search(rf"\d{re.escape(unit)}", seen), seen


def test_sigterm_stops_a_run_that_ignores_ctrl_c(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "icarl.cli", "train", "--trials", "1000000", "--out", str(out)],
                            stderr=subprocess.PIPE, text=True, preexec_fn=_started_with_ctrl_c_ignored)
    _wait_for(proc, "trial/s")
    proc.send_signal(signal.SIGINT)  # ignored, as the shell asked
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    done = json.loads((out / "checkpoint.json").read_text())["trials_done"]
    assert proc.stderr.read().strip().splitlines()[-1].startswith(f"icarl train: stopped by SIGTERM: {done} finished")


def test_sigterm_stops_a_sweep_as_ctrl_c_does(tmp_path):
    out = tmp_path / "sweep"
    proc = subprocess.Popen([sys.executable, "-m", "icarl.cli", "reproduce", "--runs", "50", "--out", str(out)],
                            stderr=subprocess.PIPE, text=True)
    _wait_for(proc, "run/s")  # the progress bar's rate: runs are being computed
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    err = proc.stderr.read()
    saved = len(list((out / "cells").glob("*.npz")))
    assert err.strip().splitlines()[-1] == (f"icarl reproduce: stopped by SIGTERM: {saved} of 54 cells saved in "
                                            f"{out}; rerun the same command to resume")
    assert "Traceback" not in err


_LATE_SIGNALS = """
import atexit, os, signal, sys, time

def late_signals():  # in the interpreter's shutdown, after the command's last line
    for number in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        os.kill(os.getpid(), number)
        time.sleep(0.05)

atexit.register(late_signals)
from icarl import cli
sys.argv = ["icarl", *sys.argv[1:]]
sys.exit(cli.main())
"""


@pytest.mark.parametrize("stopped", [False, True])
def test_signals_after_the_commands_last_line_change_nothing(tmp_path, stopped):
    """Python's shutdown after a command (joining a sweep's workers, rerun's
    exit handler) takes tenths of a second: a second Ctrl-C or SIGTERM
    then printed a traceback after the last line, or killed the process
    with another status. They are ignored once the command has ended."""
    out = tmp_path / "run"
    trials = "1000000" if stopped else "3"
    proc = subprocess.Popen([sys.executable, "-c", _LATE_SIGNALS, "train", "--trials", trials, "--out", str(out)],
                            stderr=subprocess.PIPE, text=True)
    if stopped:
        _wait_for(proc, "trial/s")
        proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=120) == (128 + signal.SIGTERM if stopped else 0)
    err = proc.stderr.read()
    assert "Traceback" not in err and "Exception ignored" not in err and "KeyboardInterrupt" not in err, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("icarl train: stopped by SIGTERM: ") if stopped else (out / "summary.json").exists()


def test_each_command_lists_the_help_its_own_parser_uses():
    from icarl.cli import COMMANDS, build_parser

    sub = next(a for a in build_parser(None)._actions if a.dest == "command")
    listed = {action.dest: action.help for action in sub._choices_actions}
    assert listed == {name: summary for name, (_, summary) in COMMANDS.items()}


def test_help_and_usage_errors_import_no_simulator():
    """Only the named command's module is imported: ``icarl --help`` and a
    usage error of one command leave MuJoCo, rerun and OpenCV unloaded
    (``budget`` needs none of them)."""
    probe = ("import sys\nfrom icarl.cli import main\n"
             "for argv in (['--help'], ['budget', '--bogus'], []):\n"
             "    try:\n        main(argv)\n    except SystemExit as exit:\n        assert exit.code in (0, 2), exit.code\n"
             "print(sorted(m for m in ('mujoco', 'rerun', 'cv2', 'dm_control') if m in sys.modules))\n")
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"
    assert "budget" in proc.stdout and "unrecognized arguments: --bogus" in proc.stderr


@pytest.mark.parametrize("args", [["budget", "--sizes", "2-100"], ["budget", "--sizes", "8"], ["--version"]])
def test_output_into_a_closed_pipe_stops_quietly(args):
    """``icarl budget | head``: once the reader has gone, no error and no
    traceback, just a non-zero exit; for a long output, which fails as it
    is written, and a short one, which fails when the buffer is flushed."""
    env = {key: value for key, value in os.environ.items() if key != "PYTHONUNBUFFERED"}
    proc = subprocess.Popen([sys.executable, "-m", "icarl.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    proc.stdout.close()  # before it writes anything
    err = proc.stderr.read()
    assert proc.wait(timeout=120) == 1
    assert err == ""


def test_a_summary_path_that_is_a_folder_is_refused_before_the_run(tmp_path, capsys):
    out = tmp_path / "run"
    (out / "summary.json").mkdir(parents=True)
    assert main(["train", "--trials", "3", "--no-progress", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == f"icarl train: error: {out / 'summary.json'} is not a file: remove it, or give another --out\n"
    assert not (out / "checkpoint.json").exists()  # refused before any trial


def test_a_first_run_says_it_compiles_before_its_progress_bar(tmp_path):
    # numba compiles the kernels on a run's first trial: seconds that would
    # sit in the bar's first trial and its ETA. They are loaded before the bar,
    # and a run that finds the cache empty says why it waits; the next is quiet.
    (tmp_path / "cache").mkdir()  # a cache folder given, and empty
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    for k, expect_message in ((0, True), (1, False)):
        r = subprocess.run([sys.executable, "-m", "icarl.cli", "train", "--trials", "3", "--out", str(tmp_path / f"r{k}")],
                           capture_output=True, text=True, env=env)
        assert r.returncode == 0, r.stderr
        said = r.stderr.startswith("icarl train: compiling the kernels (the first run only; they are cached)\n")
        assert said is expect_message, r.stderr
        assert "3/3" in r.stderr  # the bar follows
    # inside the folder given, a folder named by the sources' hash: an edit to
    # any kernel compiles afresh, not only an edit to a cached caller's own file
    (named,) = (tmp_path / "cache" / "icarl-testbed").iterdir()
    assert named.name == _source_hash() and any(named.rglob("*.nbi"))


def test_the_cache_folder_changes_with_any_kernel_module(tmp_path):
    """numba's own cache notices an edit to a kernel's file only; the folder's
    name covers the modules of the kernels it calls, too."""
    root = _ROOT
    for package in ("sim", "icarl"):
        shutil.copytree(root / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__"))
    before = _source_hash(tmp_path)
    assert before == _source_hash(root)
    for edited in ("icarl/network.py", "sim/kinematics.py"):
        with (tmp_path / edited).open("a") as f:
            f.write("\n# an edit\n")
        after = _source_hash(tmp_path)
        assert after != before
        before = after
    (tmp_path / "icarl" / "network.py").rename(tmp_path / "icarl" / "net.py")  # a module renamed
    assert _source_hash(tmp_path) != before


@pytest.mark.parametrize("argv", [
    ["train", "--out", ""], ["train", "--record", ""], ["train", "--config", ""],
    ["reproduce", "--out", ""], ["reproduce", "--from", ""], ["calibrate", "--out", ""],
    ["fidelity", "--record", ""], ["robot-analog", "--out", ""], ["render", ""], ["budget", "--config", ""],
    ["emulate", "--link", ""],
])
def test_an_empty_path_is_refused_not_taken_for_the_current_directory(tmp_path, capsys, argv, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as done:  # argparse's usage error
        main(argv)
    assert done.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "an empty path" in err
    assert not any(tmp_path.iterdir())  # nothing written here


def test_ctrl_c_while_the_command_is_imported_is_one_line(capsys, monkeypatch):
    """The command's module brings in numba, rerun and MuJoCo (about a
    second): a Ctrl-C then is 'interrupted', exit 130, not a traceback."""
    import icarl.cli

    def slow_import(command=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(icarl.cli, "build_parser", slow_import)
    assert main(["train", "--trials", "5"]) == 130
    assert capsys.readouterr().err == "icarl train: interrupted\n"


def test_a_failed_write_of_numbas_cache_names_the_cache(tmp_path):
    """numba writes its cache on a first run; a write that fails there (a
    full disk; here a 4 KiB file-size limit) named no file."""
    import resource

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    r = subprocess.run([sys.executable, "-m", "icarl.cli", "train", "--trials", "3", "--no-progress",
                        "--out", str(tmp_path / "run")], capture_output=True, text=True, env=env, preexec_fn=limit)
    assert r.returncode == 1 and r.stderr.count("\n") == 1, r.stderr
    assert r.stderr.startswith("icarl train: error: [Errno 27] File too large (writing numba's kernel cache in "
                               f"{tmp_path / 'cache' / 'icarl-testbed'}/")


def _ignoring_hangups() -> None:
    signal.signal(signal.SIGHUP, signal.SIG_IGN)  # as nohup starts a command


def test_a_run_started_under_nohup_goes_on_after_a_hangup(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "icarl.cli", "train", "--trials", "1000000", "--out", str(out)],
                            stderr=subprocess.PIPE, text=True, preexec_fn=_ignoring_hangups)
    _wait_for(proc, "trial/s")
    proc.send_signal(signal.SIGHUP)
    _wait_for(proc, "trial/s")  # the progress bar moves on
    assert proc.poll() is None
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    assert json.loads((out / "checkpoint.json").read_text())["trials_done"] > 0


def test_a_terminal_that_hangs_up_stops_the_run_with_its_status_and_a_checkpoint(tmp_path):
    # The run's standard error is a terminal that then goes away: what the
    # run writes there fails (EIO), and a shell sends its jobs SIGHUP, twice.
    import fcntl
    import pty
    import struct
    import termios

    out = tmp_path / "run"
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))  # a size: a bar to show
    proc = subprocess.Popen([sys.executable, "-m", "icarl.cli", "train", "--trials", "1000000", "--out", str(out)],
                            stderr=slave, stdout=slave)
    os.close(slave)
    seen, deadline = b"", time.monotonic() + 120
    while not re.search(rb"\dtrial/s", seen) and time.monotonic() < deadline:
        seen += os.read(master, 1024)
    os.close(master)
    proc.send_signal(signal.SIGHUP)
    proc.send_signal(signal.SIGHUP)
    assert proc.wait(timeout=60) == 128 + signal.SIGHUP
    assert not (out / "summary.json").exists()
    assert json.loads((out / "checkpoint.json").read_text())["trials_done"] > 0


@pytest.mark.parametrize("command,marker,other", [
    (["train", "--trials", "2"], "sweep.json", "reproduce"),
    (["train", "--trials", "2"], "fidelity.json", "fidelity"),
    (["reproduce", "--cases", "1", "--systems", "baseline", "--sizes", "2", "--runs", "1", "--trials", "2"],
     "summary.json", "train"),
    (["reproduce", "--cases", "1", "--systems", "baseline", "--sizes", "2", "--runs", "1", "--trials", "2"],
     "checkpoint.json", "train"),
    (["calibrate", "--systems", "baseline", "--sizes", "2", "--candidates", "1", "--runs", "1", "--confirm-runs",
      "1", "--trials", "2"], "robot_analog.json", "robot-analog"),
    (["fidelity", "--trials", "0", "--duration", "0.1"], "calibrate.json", "calibrate"),
    (["robot-analog", "--rig", "kinematic", "--runs", "2", "--trials", "10"], "summary.json", "train"),
    # a robot analog under way: its runs, before its report
    (["reproduce", "--cases", "1", "--systems", "baseline", "--sizes", "2", "--runs", "1", "--trials", "2"],
     "direct/run-0", "robot-analog"),
])
def test_a_directory_of_another_commands_output_is_refused(tmp_path, capsys, command, marker, other):
    out = tmp_path / "out"
    if "/" in marker:
        (out / marker).mkdir(parents=True)
    else:
        out.mkdir()
        (out / marker).write_text("{}")
    err = one_line_error(capsys, [*command, "--out", str(out), "--no-progress"])
    assert err == (f"icarl {command[0]}: error: {out} holds the output of icarl {other} ({marker}), not of "
                   f"icarl {command[0]}: give another --out, or move {marker} out of it if that output was "
                   "left there\n")
    assert sorted(p.name for p in out.iterdir()) == [marker.split("/")[0]]  # nothing written beside it


def test_a_kernel_cache_that_cannot_be_written_is_moved_or_done_without(tmp_path):
    """numba refused every kernel as its module was imported (a traceback,
    `--help` too) when its cache folder could not be written: a read-only
    or missing home, an unwritable NUMBA_CACHE_DIR. The cache now goes to a
    private temporary folder, or, where that cannot be had either, the
    kernels compile each run; each says so in one line."""
    blocked = tmp_path / "a-file"
    blocked.write_text("")
    (tmp_path / "tmp").mkdir()
    command = [sys.executable, "-m", "icarl.cli", "budget", "--sizes", "2", "--systems", "baseline"]
    env = {**os.environ, "NUMBA_CACHE_DIR": str(blocked), "TMPDIR": str(tmp_path / "tmp")}
    moved = subprocess.run(command, capture_output=True, text=True, env=env)
    assert moved.returncode == 0 and "| baseline | 2 |" in moved.stdout, moved.stderr
    private = tmp_path / "tmp" / f"icarl-testbed-{os.getuid()}"
    [line] = moved.stderr.splitlines()
    assert line.startswith(f"icarl: cannot keep numba's kernel cache in {blocked}/icarl-testbed/")
    assert f"(Not a directory); using {private}/" in line and any(private.rglob("*.nbi"))
    # said once: the recording's writer, a process of its own, takes the run's choice
    recorded = subprocess.run([sys.executable, "-m", "icarl.cli", "train", "--trials", "2", "--no-progress",
                               "--out", str(tmp_path / "run"), "--record", str(tmp_path / "run.rrd")],
                              capture_output=True, text=True, env=env)
    assert recorded.returncode == 0, recorded.stderr
    assert recorded.stderr.count("cannot keep numba's kernel cache") == 1, recorded.stderr
    # a temporary folder of that name that others may write is not used: numba loads what it holds
    shutil.rmtree(private)
    private.mkdir(mode=0o777)
    private.chmod(0o777)
    none = subprocess.run(command, capture_output=True, text=True, env=env)
    assert none.returncode == 0 and "| baseline | 2 |" in none.stdout, none.stderr
    [line] = none.stderr.splitlines()
    assert line.endswith("nor in the temporary folder: compiling without one, seconds at each start "
                         "(set NUMBA_CACHE_DIR to a folder that can be written)")
    assert not any(private.rglob("*.nbi"))
