"""``icarl reproduce``: outputs, determinism, resume after a kill, bad input."""

import csv
import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from icarl.cli import main
from icarl.config import Config
from icarl.sweep import Cell, Settings, SweepStore, default_workers, run_one, sweep
from cli_helpers import killed_mid_write

SMALL = ["--cases", "1", "--systems", "baseline,indexed", "--sizes", "2,3", "--runs", "3", "--trials", "30"]


def icarl(*args):
    return subprocess.run([sys.executable, "-m", "icarl.cli", *args], capture_output=True, text=True)


def test_reproduce_writes_tables_figures_and_raw_results(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(["reproduce", *SMALL, "--out", str(out), "--no-progress", "--workers", "1"]) == 0
    assert capsys.readouterr().out.endswith(
        "(no learning curves: they plot sizes 5 and 8, which the sweep lacks)\n")
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert list(rows[0]) == ["case", "system", "size", "runs", "trials", "ultimate_success_rate",
                             "ci95_low", "ci95_high"]
    assert [(r["system"], r["size"]) for r in rows] == [("baseline", "2"), ("baseline", "3"),
                                                          ("indexed", "2"), ("indexed", "3")]
    store = SweepStore(out)
    for r in rows:
        cell = Cell(1, r["system"], int(r["size"]))
        raw = store.load(cell)
        assert raw.successes.shape == raw.lengths.shape == (3, 30)
        rate = raw.successes[:, -50:].mean(axis=1).mean()
        assert float(r["ultimate_success_rate"]) == pytest.approx(rate, abs=1e-6)
        assert float(r["ci95_low"]) <= float(r["ultimate_success_rate"]) <= float(r["ci95_high"])
        # The raw outcomes are the runs themselves, reproducible one by one.
        successes, lengths = run_one(cell, Config.defaults(cell.system), 30, 0, 2)
        np.testing.assert_array_equal(raw.successes[2], successes)
        np.testing.assert_array_equal(raw.lengths[2], lengths)
    md = (out / "results.md").read_text()
    assert "### Case 1" in md and "paper indexed" in md and "| 2 |" in md
    # Sizes 5 and 8 are not in this sweep: no learning-curve figure.
    assert not (out / "learning_curves_case1.png").exists()

    # The report is remade from disk alone, identically.
    before = (out / "results.csv").read_text()
    (out / "results.csv").unlink()
    (out / "results.md").unlink()
    r = icarl("reproduce", "--from", str(out))
    assert r.returncode == 0, r.stderr
    assert (out / "results.csv").read_text() == before


def test_learning_curve_figure_for_sizes_5_and_8(tmp_path):
    out = tmp_path / "sweep"
    assert main(["reproduce", "--cases", "2", "--sizes", "5,8", "--runs", "2", "--trials", "10",
                 "--out", str(out), "--no-progress"]) == 0
    png = out / "learning_curves_case2.png"
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_results_do_not_depend_on_workers(tmp_path):
    cells = [Cell(1, "direct", 3), Cell(2, "baseline", 4)]
    settings = Settings(7, 25, 5, {"direct": Config.defaults("direct"), "baseline": Config.defaults("baseline")})
    one = sweep(SweepStore(tmp_path / "one"), cells, settings, workers=1, progress=False)
    two = sweep(SweepStore(tmp_path / "two"), cells, settings, workers=2, progress=False)
    for a, b in zip(one, two):
        np.testing.assert_array_equal(a.successes, b.successes)
        np.testing.assert_array_equal(a.lengths, b.lengths)
    # Different cells and different runs do get different seeds.
    assert not np.array_equal(one[0].lengths[0], one[0].lengths[1])


def test_the_committed_results_are_what_the_sweep_computes(tmp_path, capsys):
    """Size 2 of case 1, every system, at the full default 100 runs of 500
    trials: the rows of docs/results/results.csv, to the last digit. This
    ties the published tables to the code and to each run's seed, which
    depends on its case, system, size and index (a seed of the run index
    alone passed every other test)."""
    committed = Path(__file__).resolve().parents[1] / "docs" / "results" / "results.csv"
    want = [line for line in committed.read_text().splitlines() if line.startswith("1,") and ",2,100," in line]
    assert len(want) == 3
    out = tmp_path / "sweep"
    assert main(["reproduce", "--cases", "1", "--sizes", "2", "--out", str(out), "--no-progress"]) == 0
    assert (out / "results.csv").read_text().splitlines()[1:] == want


def test_killed_sweep_resumes_to_identical_results(tmp_path):
    args = ["--cases", "1,2", "--systems", "baseline,direct,indexed", "--sizes", "2-3", "--runs", "20",
            "--trials", "150", "--workers", "1", "--no-progress"]
    whole = tmp_path / "whole"
    assert icarl("reproduce", *args, "--out", str(whole)).returncode == 0

    part = tmp_path / "part"
    proc = subprocess.Popen([sys.executable, "-m", "icarl.cli", "reproduce", *args, "--out", str(part)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cells = part / "cells"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not (cells.exists() and list(cells.glob("*.npz"))):
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = {p.name: p.stat().st_mtime_ns for p in cells.glob("*.npz")}
    assert 1 <= len(done) < 12, "the kill should land mid-sweep"
    assert not (part / "results.csv").exists()

    assert icarl("reproduce", *args, "--out", str(part)).returncode == 0
    # Only the missing cells were computed: the finished ones were not rewritten.
    for name, mtime in done.items():
        assert (cells / name).stat().st_mtime_ns == mtime
    assert len(list(cells.glob("*.npz"))) == 12
    assert (part / "results.csv").read_text() == (whole / "results.csv").read_text()
    for path in (whole / "cells").glob("*.npz"):
        with np.load(path) as a, np.load(cells / path.name) as b:
            np.testing.assert_array_equal(a["successes"], b["successes"])
            np.testing.assert_array_equal(a["lengths"], b["lengths"])


@pytest.mark.parametrize("args,match", [
    (["--sizes", "1-4"], "--sizes must lie in 2..100, got 1"),
    (["--sizes", "101"], "--sizes must lie in 2..100, got 101"),
    (["--sizes", "2-1000000000"], "--sizes must lie in 2..100, got 1000000000"),  # not spelled out first
    (["--sizes", "2-100000000000000000000"], "--sizes must lie in 2..100, got 100000000000000000000"),
    (["--sizes", "two"], "--sizes must look like 2-10 or 5,8"),
    (["--systems", "baseline,fancy"], "unknown system 'fancy'"),
    (["--cases", "3"], "unknown case '3'"),
    (["--runs", "0"], "--runs must be at least 1"),
    (["--trials", "0"], "--trials must be at least 1"),
    (["--seed", "-1"], "--seed must be non-negative, got -1"),
    (["--sizes", "2--5"], "--sizes must look like 2-10 or 5,8, got '2--5'"),  # not "reversed: write -5-2"
    (["--runs", "10000000000000000000"], "--runs must be at most 100,000, got 10000000000000000000"),
    (["--trials", "10000000000000000000"], "--trials must be at most 1,000,000, got 10000000000000000000"),
    (["--runs", "1000", "--trials", "1000000"],
     "--runs x --trials must be at most 100,000,000 (a cell's results are held in memory), got 1000 x 1000000"),
    (["--workers", "0"], "--workers must be at least 1, got 0"),
    (["--workers", str(8 * default_workers() + 1)],
     f"--workers must be at most {8 * default_workers()} (8 per CPU; this machine has {default_workers()}), got"),
])
def test_bad_input(tmp_path, args, match):
    r = icarl("reproduce", *SMALL, "--out", str(tmp_path / "x"), "--no-progress", *args)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and match in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "x").exists()  # refused before a sweep.json is written


def test_refuses_to_mix_sweeps(tmp_path):
    out = tmp_path / "sweep"
    assert icarl("reproduce", *SMALL, "--out", str(out), "--no-progress").returncode == 0
    other = tmp_path / "other.toml"
    other.write_text("[learner]\neligibility_decay = 0.5\n")
    r = icarl("reproduce", *SMALL, "--config", str(other), "--out", str(out), "--no-progress")
    assert r.returncode == 2 and "different baseline config" in r.stderr and "use another --out" in r.stderr
    longer = [*SMALL[:-1], "31"]  # --trials 31
    r = icarl("reproduce", *longer, "--out", str(out), "--no-progress")
    assert r.returncode == 2 and "trials=30, not 31" in r.stderr and "use another --out" in r.stderr
    # a sweep made before the numbers changed (its sweep.json has no or an older numerics version)
    settings = json.loads((out / "sweep.json").read_text())
    del settings["numerics"]
    (out / "sweep.json").write_text(json.dumps(settings))
    r = icarl("reproduce", *SMALL, "--out", str(out), "--no-progress")
    assert r.returncode == 2 and "numerics version 1" in r.stderr and "use another --out" in r.stderr


def test_a_sweep_json_without_cells_does_not_block_other_settings(tmp_path):
    """A first attempt stopped before any cell was saved leaves only its
    sweep.json: nothing to protect, so a corrected command goes ahead."""
    out = tmp_path / "sweep"
    assert icarl("reproduce", *SMALL, "--out", str(out), "--no-progress").returncode == 0
    for cell in (out / "cells").glob("*.npz"):
        cell.unlink()
    longer = [*SMALL[:-1], "31"]  # --trials 31
    r = icarl("reproduce", *longer, "--out", str(out), "--no-progress")
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "sweep.json").read_text())["trials"] == 31


def test_a_directory_in_a_report_files_place_is_refused_before_the_sweep(tiny_sweep, tmp_path):
    out = copy_of(tiny_sweep, tmp_path)
    (out / "results.csv").unlink()
    (out / "results.csv").mkdir()
    for argv in (["reproduce", "--from", str(out)], ["reproduce", *TINY, "--out", str(out), "--no-progress"]):
        err = one_line_error(icarl(*argv))
        assert f"{out / 'results.csv'} is a directory, where the report writes a file" in err
    fresh = tmp_path / "fresh"
    (fresh / "results.md").mkdir(parents=True)
    err = one_line_error(icarl("reproduce", *TINY, "--out", str(fresh), "--no-progress"))
    assert "results.md is a directory" in err and not (fresh / "cells").exists()  # nothing computed
    (fresh / "results.md").rmdir()
    (fresh / "learning_curves_case1.png").mkdir()
    err = one_line_error(icarl("reproduce", *TINY, "--out", str(fresh), "--no-progress"))
    assert "learning_curves_case1.png is a directory" in err and not (fresh / "cells").exists()


def test_a_sweep_refused_by_the_lock_leaves_the_running_sweeps_json_alone(tmp_path):
    """A sweep that has saved no cell yet holds its directory's lock: a
    second one of other settings is refused before it reads, let alone
    replaces, that sweep.json."""
    from icarl.io import directory_lock

    out = tmp_path / "sweep"
    assert icarl("reproduce", *SMALL, "--out", str(out), "--no-progress").returncode == 0
    for cell in (out / "cells").glob("*.npz"):
        cell.unlink()  # as if the first sweep had saved none yet
    before = (out / "sweep.json").read_text()
    with directory_lock(out):  # the first sweep, running
        r = icarl("reproduce", *SMALL[:-1], "31", "--out", str(out), "--no-progress")
    assert r.returncode == 2 and "is in use by another icarl process" in r.stderr
    assert (out / "sweep.json").read_text() == before


def test_corrupt_cell_file_is_named(tmp_path):
    out = tmp_path / "sweep"
    assert icarl("reproduce", *SMALL, "--out", str(out), "--no-progress").returncode == 0
    victim = out / "cells" / "case1-indexed-size03.npz"
    victim.write_bytes(b"garbage")
    r = icarl("reproduce", "--from", str(out))
    assert r.returncode == 2 and "corrupt cell file" in r.stderr and victim.name in r.stderr


def test_from_a_directory_without_a_sweep(tmp_path):
    r = icarl("reproduce", "--from", str(tmp_path))
    assert r.returncode == 2 and "holds no sweep" in r.stderr


TINY = ["--cases", "1", "--systems", "baseline", "--sizes", "2", "--runs", "2", "--trials", "5", "--workers", "1"]


def one_line_error(r):
    """The stderr of a command that must have failed on bad input."""
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    return r.stderr


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    """A one-cell sweep, copied by each test that damages it."""
    out = tmp_path_factory.mktemp("tiny") / "sweep"
    assert main(["reproduce", *TINY, "--out", str(out), "--no-progress"]) == 0
    return out


def copy_of(sweep_dir, tmp_path):
    import shutil

    return Path(shutil.copytree(sweep_dir, tmp_path / "sweep"))


@pytest.mark.parametrize("damage,problem", [
    (lambda p: p.write_bytes(p.read_bytes()[:100]), "not a valid .npz file"),  # cut short
    (lambda p: p.write_bytes(b""), "the file is empty"),
    (lambda p: p.write_bytes(b"garbage, not a zip"), "not a valid .npz file"),
    (lambda p: np.savez(p.with_suffix(""), successes=np.zeros((2, 5), np.uint8)), "it has no array 'lengths'"),
    (lambda p: np.savez(p.with_suffix(""), successes=np.zeros((2, 5)), lengths=np.zeros((2, 4)), cell_key="k"),
     "successes (2, 5) and lengths (2, 4) are not one (runs, trials) table"),
    # values no run can give: they reported a rate of 7 (with its interval's low end above its high end)
    (lambda p: np.savez(p.with_suffix(""), successes=np.full((2, 5), 7, np.uint8),
                        lengths=np.ones((2, 5), np.int16), cell_key="k"), "successes are not all 0 or 1"),
    (lambda p: np.savez(p.with_suffix(""), successes=np.full((2, 5), np.nan), lengths=np.ones((2, 5), np.int16),
                        cell_key="k"), "successes are not all 0 or 1"),
    (lambda p: np.savez(p.with_suffix(""), successes=np.ones((2, 5), np.uint8), lengths=np.full((2, 5), -3),
                        cell_key="k"), "lengths are not all whole numbers of steps in [0, 32767]"),
    (lambda p: np.savez(p.with_suffix(""), successes=np.ones((2, 5), np.uint8), lengths=np.full((2, 5), 5000),
                        cell_key="k"), "lengths past the sweep's task.max_steps (1000)"),
    (lambda p: np.savez(p.with_suffix(""), successes=np.ones((2, 5), np.uint8), lengths=np.zeros((2, 5)),
                        cell_key="k"), "lengths are not all whole numbers of steps in [0, 32767]"),  # floats
])
def test_damaged_cell_file_is_a_one_line_error_when_resuming_and_from(tiny_sweep, tmp_path, damage, problem):
    out = copy_of(tiny_sweep, tmp_path)
    victim = out / "cells" / "case1-baseline-size02.npz"
    damage(victim)
    damaged = victim.read_bytes()
    for argv in (["reproduce", "--from", str(out)], ["reproduce", *TINY, "--out", str(out), "--no-progress"]):
        err = one_line_error(icarl(*argv))
        assert f"corrupt cell file {victim} ({problem}); delete it and rerun the sweep to recompute that cell" in err
        assert "allow_pickle" not in err
    assert victim.read_bytes() == damaged  # reported, not replaced


def test_a_cell_file_that_may_not_be_read_is_not_called_corrupt(tiny_sweep, tmp_path):
    """Unreadable (its permissions; here a directory in its place, which
    root meets too) is no damage: the advice to delete it could lose a
    good file. So for the sweep description."""
    out = copy_of(tiny_sweep, tmp_path)
    victim = out / "cells" / "case1-baseline-size02.npz"
    victim.unlink()
    victim.mkdir()
    for argv in (["reproduce", "--from", str(out)], ["reproduce", *TINY, "--out", str(out), "--no-progress"]):
        assert one_line_error(icarl(*argv)) == f"icarl reproduce: error: cannot read {victim}: Is a directory\n"
    out = copy_of(tiny_sweep, tmp_path / "b")
    (out / "sweep.json").unlink()
    (out / "sweep.json").mkdir()
    assert one_line_error(icarl("reproduce", "--from", str(out))) == (
        f"icarl reproduce: error: cannot read {out / 'sweep.json'}: Is a directory\n")


def test_a_cell_of_another_sweep_is_refused_not_mixed(tiny_sweep, tmp_path):
    """A cell file copied in from a sweep of another config or seed, or left
    from a sweep of other runs whose sweep.json was lost."""
    out = copy_of(tiny_sweep, tmp_path)
    victim = out / "cells" / "case1-baseline-size02.npz"
    own = victim.read_bytes()
    other = tmp_path / "other.toml"
    other.write_text("[learner]\neligibility_decay = 0.5\n")
    for flags in (["--config", str(other)], ["--seed", "7"]):
        foreign = tmp_path / f"foreign{flags[0]}"
        assert main(["reproduce", *TINY, *flags, "--out", str(foreign), "--no-progress"]) == 0
        victim.write_bytes((foreign / "cells" / victim.name).read_bytes())
        for argv in (["reproduce", "--from", str(out)], ["reproduce", *TINY, "--out", str(out), "--no-progress"]):
            err = one_line_error(icarl(*argv))
            assert f"cell file {victim} is of another sweep (another config, seed or numerics version)" in err
    victim.write_bytes(own)
    (out / "sweep.json").unlink()
    more_runs = [*TINY[:6], "--runs", "3", *TINY[8:]]
    err = one_line_error(icarl("reproduce", *more_runs, "--out", str(out), "--no-progress"))
    assert f"cell file {victim} is of another sweep (2 runs of 5 trials, not 3 of 5)" in err
    assert victim.read_bytes() == own  # reported, not replaced
    assert not (out / "sweep.json").exists()  # nor claimed for the refused sweep


def test_a_cell_made_by_an_earlier_version_is_still_read(tiny_sweep, tmp_path):
    """Cells before the cell key carried a hash of the config alone
    (``config_hash``); their seed and numerics are sweep.json's."""
    out = copy_of(tiny_sweep, tmp_path)
    victim = out / "cells" / "case1-baseline-size02.npz"
    with np.load(victim) as cell:
        successes, lengths = cell["successes"], cell["lengths"]
    settings = SweepStore(out).load_settings()
    before = (out / "results.csv").read_text()
    np.savez_compressed(victim, successes=successes, lengths=lengths,
                        config_hash=np.array(settings.earlier_cell_key("baseline")))
    assert icarl("reproduce", "--from", str(out)).returncode == 0
    assert icarl("reproduce", *TINY, "--out", str(out), "--no-progress").returncode == 0
    assert (out / "results.csv").read_text() == before
    np.savez_compressed(victim, successes=successes, lengths=lengths, config_hash=np.array("0123456789abcdef"))
    err = one_line_error(icarl("reproduce", "--from", str(out)))
    assert f"cell file {victim} is of another sweep (another config)" in err


def test_a_cell_whose_system_sweep_json_lost_is_named_before_any_work(tmp_path):
    """sweep.json lost, then rewritten by a sweep of fewer systems: the
    other system's cells cannot be checked, and the sweep says so first."""
    out = tmp_path / "sweep"
    both = [*TINY[:2], "--systems", "baseline,indexed", *TINY[4:]]
    assert main(["reproduce", *both, "--out", str(out), "--no-progress"]) == 0
    (out / "sweep.json").unlink()
    (out / "cells" / "case1-baseline-size02.npz").unlink()
    err = one_line_error(icarl("reproduce", *TINY, "--out", str(out), "--no-progress"))
    # (said to be missing, not to hold no indexed config)
    assert (f"{out} has no sweep.json, so no indexed config to check cell file "
            f"{out / 'cells' / 'case1-indexed-size02.npz'} against") in err
    assert not (out / "cells" / "case1-baseline-size02.npz").exists()  # nothing computed
    assert main(["reproduce", *both, "--out", str(out), "--no-progress"]) == 0  # with it, it is checked


def test_a_damaged_cell_stops_a_resumed_sweep_before_it_computes(tiny_sweep, tmp_path):
    out = copy_of(tiny_sweep, tmp_path)
    (out / "cells" / "case1-baseline-size02.npz").write_bytes(b"")
    err = one_line_error(icarl("reproduce", *TINY[:4], "--sizes", "2,3", *TINY[6:], "--out", str(out),
                               "--no-progress"))
    assert "corrupt cell file" in err
    assert not (out / "cells" / "case1-baseline-size03.npz").exists()


def test_a_sweep_removes_the_temporary_files_of_a_sweep_killed_mid_write(tiny_sweep, tmp_path):
    out = copy_of(tiny_sweep, tmp_path)
    for path in (out / "cells" / "case1-baseline-size03.npz", out / "sweep.json", out / "results.csv",
                 out / "learning_curves_case1.png", out / "notes.txt", out / "cells" / "checkpoint-learner-0.npz"):
        killed_mid_write(path)
    temporaries = lambda: sorted(p.relative_to(out).as_posix() for p in out.rglob("*.tmp"))  # noqa: E731
    assert len(temporaries()) == 6
    r = icarl("reproduce", *TINY, "--out", str(out), "--no-progress")
    assert r.returncode == 0, r.stderr
    # the report's are removed by the report's writer (a report may be written
    # beside a running sweep, so they are not the sweep's); a file in cells/ of
    # another name is not a cell's, and notes.txt is no one's
    left = temporaries()
    assert len(left) == 2 and left[0].startswith(".notes.txt.") and left[1].startswith(
        "cells/.checkpoint-learner-0.npz."), left


def test_a_report_removes_the_temporary_files_of_a_report_killed_mid_write(tiny_sweep, tmp_path):
    """A report killed while writing (``reproduce --from``, or a sweep's
    report after its last cell) left its temporary files for good: neither
    a sweep nor a later report removed them."""
    out = copy_of(tiny_sweep, tmp_path)
    elsewhere = tmp_path / "report"
    elsewhere.mkdir()
    for directory in (out, elsewhere):
        for name in ("results.csv", "results.md", "learning_curves_case1.png", "notes.txt"):
            killed_mid_write(directory / name)
    for args in (["--from", str(out)], ["--from", str(out), "--out", str(elsewhere)]):
        r = icarl("reproduce", *args)
        assert r.returncode == 0, r.stderr
    for directory in (out, elsewhere):
        left = [p.name for p in directory.glob("*.tmp")]
        assert len(left) == 1 and left[0].startswith(".notes.txt."), left


def test_a_report_waits_for_another_and_says_so(tiny_sweep, tmp_path):
    import fcntl

    out = copy_of(tiny_sweep, tmp_path)
    with open(out / ".report.lock", "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX)  # another process's report under way
        proc = subprocess.Popen([sys.executable, "-m", "icarl.cli", "reproduce", "--from", str(out)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            ready, _, _ = select.select([proc.stderr], [], [], 60)
            assert ready, "no word in 60 s"
            line = proc.stderr.readline()  # the command waits: it has said so, and not yet written
            assert line == f"waiting for another icarl process to release {out / '.report.lock'}\n"
            assert proc.poll() is None
        except AssertionError:
            proc.kill()
            raise
    assert proc.wait(timeout=120) == 0 and proc.stdout.read().startswith("wrote ")


def test_a_report_into_a_new_directory_stopped_before_it_wrote_leaves_none(tiny_sweep, tmp_path, monkeypatch):
    import icarl.report

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(icarl.report, "_write_report", stopped)
    new = tmp_path / "new" / "report"
    assert main(["reproduce", "--from", str(tiny_sweep), "--out", str(new)]) == 130
    assert not (tmp_path / "new").exists()


def test_a_full_disk_as_the_cells_folder_is_made_is_the_machines_failure(tmp_path, capsys, monkeypatch):
    import errno
    import pathlib

    made = pathlib.Path.mkdir

    def full(self, *args, **kwargs):
        if self.name == "cells":
            raise OSError(errno.ENOSPC, "No space left on device", str(self))
        return made(self, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "mkdir", full)
    out = tmp_path / "sweep"
    assert main(["reproduce", *TINY, "--out", str(out), "--no-progress"]) == 1
    assert capsys.readouterr().err == (f"icarl reproduce: error: [Errno 28] No space left on device: "
                                       f"'{out / 'cells'}'\n")


def test_a_stop_while_the_report_is_written_says_every_cell_is_saved(tiny_sweep, tmp_path, capsys, monkeypatch):
    """A stop after the last cell, in the report, said only "interrupted"."""
    import icarl.report

    out = copy_of(tiny_sweep, tmp_path)

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(icarl.report, "write_report", stopped)
    assert main(["reproduce", *TINY, "--out", str(out), "--no-progress"]) == 130
    assert capsys.readouterr().err == (f"icarl reproduce: interrupted: 1 of 1 cells saved in {out}, the report not "
                                       "wholly written; rerun the same command to write it\n")


def test_a_stop_while_the_saved_cells_are_read_counts_them_as_saved(tiny_sweep, tmp_path, capsys, monkeypatch):
    """They were counted from memory, which holds none until all are read."""
    out = copy_of(tiny_sweep, tmp_path)

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(SweepStore, "load", stopped)
    assert main(["reproduce", *TINY, "--out", str(out), "--no-progress"]) == 130
    assert capsys.readouterr().err == (f"icarl reproduce: interrupted: 1 of 1 cells saved in {out}; "
                                       "rerun the same command to resume\n")


def test_files_that_are_not_cell_names_are_passed_over(tiny_sweep, tmp_path):
    out = copy_of(tiny_sweep, tmp_path)
    before = (out / "results.csv").read_text()
    cell = (out / "cells" / "case1-baseline-size02.npz").read_bytes()
    for name in ("case1-foo-size02", "case1-base-line-size02", "case1-baseline-size02x", "case01-baseline-size02",
                 "case1-baseline-size2", "caseX-baseline-size02"):
        (out / "cells" / f"{name}.npz").write_bytes(cell)
    (out / "cells" / "case1-direct-size03.npz").write_bytes(b"")  # a real cell name: it is read, and reported
    assert "case1-direct-size03.npz" in one_line_error(icarl("reproduce", "--from", str(out)))
    (out / "cells" / "case1-direct-size03.npz").unlink()
    r = icarl("reproduce", "--from", str(out))
    assert r.returncode == 0, r.stderr
    assert (out / "results.csv").read_text() == before
    assert SweepStore(out).stored_cells() == [Cell(1, "baseline", 2)]


@pytest.mark.parametrize("text,problem", [
    ('{"runs": 2, "trials": 5, "seed": 0, "configs": [1]}', "configs must be an object of system: config, got list"),
    ('{"runs": "2", "trials": 5, "seed": 0, "configs": {}}', 'runs must be a whole number (0 or more), got "2"'),
    ('{"runs": 2, "trials": 5.5, "seed": 0, "configs": {}}', "trials must be a whole number (0 or more), got 5.5"),
    ('{"runs": 2, "trials": 5, "seed": true, "configs": {}}', "seed must be a whole number (0 or more), got true"),
    ('{"runs": 2, "trials": 5, "seed": 0, "numerics": "2", "configs": {}}', 'numerics must be a whole number (0 or more)'),
    ('{"runs": 2, "trials": 5, "seed": 0, "configs": {"baseline": 3}}', "configs.baseline must be an object, got int"),
    ('{"runs": 2, "trials": 5, "seed": 0, "configs": {"fancy": {}}}', "configs names an unknown system 'fancy'"),
    ('{"runs": 2, "trials": 5, "seed": 0}', "it has no 'configs'"),
    ('[2, 5, 0]', "not a JSON object but list"),
    # a config value out of its range: a damaged file, not a sweep of another config
    ('{"runs": 2, "trials": 5, "seed": 0, "configs": {"baseline": {"learner": {"eligibility_decay": 7.0}}}}',
     "learner.eligibility_decay must be in [0, 1]"),
])
def test_sweep_json_of_the_wrong_shape_is_a_one_line_error(tiny_sweep, tmp_path, text, problem):
    out = copy_of(tiny_sweep, tmp_path)
    (out / "sweep.json").write_text(text)
    for argv in (["reproduce", "--from", str(out)], ["reproduce", *TINY, "--out", str(out), "--no-progress"]):
        err = one_line_error(icarl(*argv))
        assert f"{out / 'sweep.json'} is not a sweep description: {problem}" in err
    assert (out / "sweep.json").read_text() == text  # not rewritten


def test_a_resumed_sweep_says_how_many_cells_it_computed_and_loaded(tiny_sweep, tmp_path):
    out = copy_of(tiny_sweep, tmp_path)
    more = [*TINY[:4], "--sizes", "2,3", *TINY[6:], "--out", str(out), "--no-progress"]
    r = icarl("reproduce", *more)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"1 cell computed, 1 loaded from {out}, in "), r.stdout
    r = icarl("reproduce", *more)
    assert r.stdout.startswith(f"0 cells computed, 2 loaded from {out}, in "), r.stdout
    r = icarl("reproduce", *[*TINY[:4], "--sizes", "2,3", *TINY[6:]], "--out", str(tmp_path / "new"), "--no-progress")
    assert r.stdout.startswith("2 cells computed in "), r.stdout


@pytest.mark.parametrize("flags", [["--runs", "3"], ["--trials", "5"], ["--sizes", "2"], ["--cases", "1"],
                                   ["--systems", "baseline"], ["--seed", "0"], ["--config", "x.toml"],
                                   ["--workers", "1"], ["--runs", "3", "--seed", "1"]])
def test_from_takes_no_sweep_flags(tiny_sweep, flags):
    err = one_line_error(icarl("reproduce", "--from", str(tiny_sweep), *flags))
    given = ", ".join(f for f in flags if f.startswith("--"))
    assert f"--from remakes the report of {tiny_sweep} as it is; it takes no {given}" in err


def test_from_with_out_writes_the_report_there_and_leaves_the_sweep_alone(tiny_sweep, tmp_path):
    out = copy_of(tiny_sweep, tmp_path)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    r = icarl("reproduce", "--from", str(out), "--out", str(tmp_path / "report"))
    assert r.returncode == 0, r.stderr
    for name in ("results.csv", "results.md"):
        assert (tmp_path / "report" / name).read_bytes() == (out / name).read_bytes()
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    # with --out, the other sweep flags are still refused
    err = one_line_error(icarl("reproduce", "--from", str(out), "--out", str(tmp_path / "report"), "--runs", "3"))
    assert "it takes no --runs\n" in err


def test_from_into_another_sweeps_directory_is_refused(tiny_sweep, tmp_path):
    source, other = copy_of(tiny_sweep, tmp_path), tmp_path / "other"
    assert icarl("reproduce", "--cases", "1", "--systems", "baseline", "--sizes", "3", "--runs", "1", "--trials", "2",
                 "--workers", "1", "--out", str(other), "--no-progress").returncode == 0
    before = (other / "results.md").read_bytes()
    err = one_line_error(icarl("reproduce", "--from", str(source), "--out", str(other)))
    assert f"{other} holds a sweep of its own (sweep.json), which the report of {source} would not describe" in err
    assert (other / "results.md").read_bytes() == before
    # into the sweep itself, by another spelling of its path, is its own report
    assert icarl("reproduce", "--from", str(source), "--out", str(source / "cells" / "..")).returncode == 0
    # into a directory another icarl process works in (a run before its first checkpoint)
    from icarl.io import directory_lock

    busy = tmp_path / "busy"
    busy.mkdir()
    with directory_lock(busy):
        err = one_line_error(icarl("reproduce", "--from", str(source), "--out", str(busy)))
    assert f"{busy} is in use by another icarl process" in err
    assert sorted(p.name for p in busy.iterdir()) == [".lock"]


def test_a_report_into_a_folder_that_cannot_be_written_is_a_one_line_error(tiny_sweep, tmp_path):
    (tmp_path / "file").write_text("")
    err = one_line_error(icarl("reproduce", "--from", str(tiny_sweep), "--out", str(tmp_path / "file" / "report")))
    assert err == f"icarl reproduce: error: cannot write to output directory {tmp_path / 'file' / 'report'}: " \
                  "Not a directory\n"


def test_a_report_with_a_hole_names_the_missing_cell(tmp_path):
    out = tmp_path / "sweep"
    r = icarl("reproduce", *TINY[:2], "--systems", "baseline,indexed", "--sizes", "2,3", *TINY[6:], "--out", str(out),
              "--no-progress")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    (out / "cells" / "case1-indexed-size03.npz").unlink()
    r = icarl("reproduce", "--from", str(out))
    assert r.returncode == 0, r.stderr
    assert r.stderr == (f"icarl reproduce: warning: the report has no result for case1-indexed-size03 "
                        f"({out / 'cells'} holds no file for it: blank in results.md, absent from results.csv)\n")
    assert "indexed,3," not in (out / "results.csv").read_text()


def test_a_sweep_into_a_directory_with_other_cells_says_what_its_report_covers(tiny_sweep, tmp_path):
    out = copy_of(tiny_sweep, tmp_path)  # baseline at size 2
    r = icarl("reproduce", *TINY[:2], "--systems", "indexed", *TINY[4:], "--out", str(out), "--no-progress")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("1 cell computed in "), r.stdout
    assert f"; the report covers all 2 cells in {out}; wrote " in r.stdout, r.stdout
    assert "warning" not in r.stderr


def test_from_alone_and_with_no_progress_still_work(tiny_sweep):
    for extra in ([], ["--no-progress"]):
        r = icarl("reproduce", "--from", str(tiny_sweep), *extra)
        assert r.returncode == 0 and r.stdout.startswith("wrote "), r.stderr


def test_reversed_size_range_is_named(tmp_path):
    err = one_line_error(icarl("reproduce", "--sizes", "5-2", "--out", str(tmp_path / "x")))
    assert "--sizes range 5-2 is reversed: write 2-5" in err


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(word) for word in path.read_text().split()] if path.exists() else []


def _cpu_seconds(pid: int) -> float:
    """The CPU time a process has used (user and system), from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _sweep_with_workers(args: list[str]) -> subprocess.Popen:
    """A sweep in a process group of its own, once its pool's two workers run."""
    proc = subprocess.Popen([sys.executable, "-m", "icarl.cli", "reproduce", *args],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    while len(_children(proc.pid)) < 2:
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.01)
    return proc


def test_ctrl_c_is_the_sweeps_to_handle_not_its_workers(tmp_path):
    """Ctrl-C reaches every process of the terminal's group: a worker that
    took it would die with a traceback (and its job with it); workers ignore
    it and the sweep, which stops them itself, reports one line."""
    from icarl.sweep import RUNS_PER_JOB

    args = ["--cases", "1", "--systems", "direct", "--sizes", "8", "--runs", str(RUNS_PER_JOB + 10),
            "--trials", "1500", "--workers", "2", "--no-progress"]  # (two jobs, one a worker)
    proc = _sweep_with_workers([*args, "--out", str(tmp_path / "a")])
    try:
        for worker in _children(proc.pid):
            os.kill(worker, signal.SIGINT)
        _, err = proc.communicate(timeout=300)  # had a worker taken it, its job was lost: a hang
        assert proc.returncode == 0 and "Traceback" not in err, err

        proc = _sweep_with_workers([*args, "--runs", "100", "--out", str(tmp_path / "b")])
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        # one cell, interrupted before it finished: what was kept, and how to go on
        assert proc.returncode == 130 and err == (f"icarl reproduce: interrupted: 0 of 1 cells saved in "
                                                  f"{tmp_path / 'b'}; rerun the same command to resume\n"), err
    finally:
        if proc.poll() is None:  # a hang: leave no sweep running on the machine's cores
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_a_sweep_directory_in_use_is_refused(tmp_path, capsys):
    # Two identical sweeps into one directory each computed every cell.
    from icarl.io import directory_lock

    out = tmp_path / "sweep"
    assert main(["reproduce", *SMALL, "--out", str(out), "--no-progress", "--workers", "1", "--sizes", "2"]) == 0
    capsys.readouterr()
    with directory_lock(out):  # as a sweep under way holds it
        assert main(["reproduce", *SMALL, "--out", str(out), "--no-progress", "--workers", "1"]) == 2
    assert capsys.readouterr().err == (f"icarl reproduce: error: {out} is in use by another icarl process "
                                       f"(it holds {out / '.lock'}): wait for it to finish, or choose another --out\n")
    assert not (out / "cells" / "case1-baseline-size03.npz").exists()


def test_a_sweep_too_big_for_memory_is_refused_before_it_allocates(tmp_path):
    """2e9 trials a run would need 6 GB a cell; 1e19 runs grew the job list
    by 100 MB/s. Under a 6 GB address-space limit each is refused in one
    line, before anything is allocated."""
    import resource

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (6 * 2**30, 6 * 2**30))

    for flags, message in ((["--runs", "1", "--trials", "2000000000"], "--trials must be at most 1,000,000"),
                           (["--runs", "10000000000000000000", "--trials", "10"], "--runs must be at most 100,000")):
        r = subprocess.run([sys.executable, "-m", "icarl.cli", "reproduce", *flags, "--sizes", "2", "--systems",
                            "baseline", "--cases", "1", "--workers", "1", "--no-progress", "--out", str(tmp_path / "big")],
                           capture_output=True, text=True, preexec_fn=limit, timeout=120)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and message in r.stderr, r.stderr
    assert not (tmp_path / "big").exists()


def test_a_worker_that_dies_stops_the_sweep_with_one_line(tmp_path):
    """A pool replaces a worker that dies (the OOM killer's choice), but the
    jobs it held never come back: the sweep waited for ever. It now stops,
    keeps the cells it saved, and says how to resume."""
    out = tmp_path / "sweep"
    args = ["--cases", "1", "--systems", "direct", "--sizes", "8-10", "--runs", "20", "--trials", "1500",
            "--workers", "2", "--no-progress", "--out", str(out)]
    proc = _sweep_with_workers(args)
    try:
        victim = _children(proc.pid)[0]
        deadline = time.monotonic() + 120
        while _cpu_seconds(victim) < 0.5:  # at work on a job, which its death loses
            assert time.monotonic() < deadline, "the worker took no job in 120 s"
            time.sleep(0.05)
        os.kill(victim, signal.SIGKILL)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 1 and err.count("\n") == 1, err  # the machine's failure, not the input's
        saved = len(list((out / "cells").glob("*.npz")))
        assert saved < 3
        assert err == (f"icarl reproduce: error: a worker process died (killed, or out of memory?); {saved} of 3 "
                       f"cells saved in {out}; rerun the same command to resume\n")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def test_a_sweep_killed_outright_takes_its_workers_with_it_and_resumes(tmp_path):
    """SIGKILL to the sweep alone (the out-of-memory killer's way): its
    workers, which would otherwise wait for jobs for ever holding the lock
    on --out, die with it, and the same command resumes."""
    out = tmp_path / "sweep"
    args = ["--cases", "1", "--systems", "direct", "--sizes", "8-10", "--runs", "20", "--trials", "1500",
            "--workers", "2", "--no-progress", "--out", str(out)]
    proc = _sweep_with_workers(args)
    workers = _children(proc.pid)
    try:
        while _cpu_seconds(workers[0]) < 0.5:  # at work
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 30
        while any(Path(f"/proc/{pid}").exists() and "Z" not in Path(f"/proc/{pid}/stat").read_text().split()[2]
                  for pid in workers):
            assert time.monotonic() < deadline, "the workers outlived the sweep by 30 s"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
    resumed = icarl("reproduce", *args)
    assert resumed.returncode == 0, resumed.stderr
    assert len(list((out / "cells").glob("*.npz"))) == 3


def test_no_more_workers_than_jobs_are_started():
    """``--workers 64`` for two jobs forked 64 processes."""
    import multiprocessing

    from icarl.sweep import RUNS_PER_JOB, run_cells

    pool_sizes = []
    run_cells([Cell(1, "baseline", 2)], Settings(RUNS_PER_JOB + 1, 10, 0, {"baseline": Config.defaults("baseline")}), 64,
              lambda result: pool_sizes.append(len(multiprocessing.active_children())), progress=False)
    assert pool_sizes == [2]


def test_a_cell_file_under_another_cell_s_name_is_refused(tiny_sweep, tmp_path):
    """The cell key covers the config, seed and numerics; the file also
    names its cell, so a copy under another cell's name is not read as it."""
    out = copy_of(tiny_sweep, tmp_path)
    source = out / "cells" / "case1-baseline-size02.npz"
    for name in ("case2-baseline-size02", "case1-baseline-size07"):
        (out / "cells" / f"{name}.npz").write_bytes(source.read_bytes())
        err = one_line_error(icarl("reproduce", "--from", str(out)))
        assert err == (f"icarl reproduce: error: cell file {out / 'cells' / name}.npz holds the runs of "
                       f"case1-baseline-size02, not {name} (copied or renamed?): delete it and rerun the sweep to "
                       "recompute that cell\n")
        (out / "cells" / f"{name}.npz").unlink()


def test_the_sweep_benchmark_runs_and_prints_each_of_its_figures():
    """scripts/bench_reproduce.py calls the kernels directly, so a change of
    their arguments would break it unseen: a short run prints every figure
    (no timing is asserted: the numbers are the machine's)."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "scripts" / "bench_reproduce.py"
    r = subprocess.run([sys.executable, str(script), "--trials", "20", "--runs", "3", "--slice-runs", "1",
                        "--workers", "1"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    for start in ("fast path:", "interface path:", "ratio:", "where a fast-path step goes",
                  "arctangent in compiled code",
                  "passing the learner's 23 constants", "slice:", "projected full default sweep"):
        assert sum(line.startswith(start) for line in lines) == 1, (start, r.stdout)
    parts = [line for line in lines if "size 8" in line and "rig and sensing" in line]
    assert len(parts) == 6 and all("learner's step" in line and "end-of-trial learning" in line for line in parts)
    assert sum(line.startswith("  the 100x target asks for") for line in lines) == 1


def test_a_first_sweep_says_it_compiles_before_its_progress_bar(tmp_path):
    (tmp_path / "cache").mkdir()  # a cache folder given, and empty
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    for k, expect_message in ((0, True), (1, False)):
        r = subprocess.run([sys.executable, "-m", "icarl.cli", "reproduce", *TINY, "--out", str(tmp_path / f"s{k}")],
                           capture_output=True, text=True, env=env)
        assert r.returncode == 0, r.stderr
        said = r.stderr.startswith("icarl: compiling the kernels (the first run only; they are cached)\n")
        assert said == expect_message, r.stderr
        assert "reproduce:" in r.stderr  # the bar follows
