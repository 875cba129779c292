"""``icarl reproduce``: outputs, determinism, resume after a kill, bad input."""

import csv
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from icarl.cli import main
from icarl.config import Config
from icarl.sweep import Cell, Settings, SweepStore, run_one, sweep

SMALL = ["--cases", "1", "--systems", "baseline,indexed", "--sizes", "2,3", "--runs", "3", "--trials", "30"]


def icarl(*args):
    return subprocess.run([sys.executable, "-m", "icarl.cli", *args], capture_output=True, text=True)


def test_reproduce_writes_tables_figures_and_raw_results(tmp_path):
    out = tmp_path / "sweep"
    assert main(["reproduce", *SMALL, "--out", str(out), "--no-progress", "--workers", "1"]) == 0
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
    (["--sizes", "two"], "--sizes must look like 2-10 or 5,8"),
    (["--systems", "baseline,fancy"], "unknown system 'fancy'"),
    (["--cases", "3"], "unknown case '3'"),
    (["--runs", "0"], "--runs must be at least 1"),
    (["--trials", "0"], "--trials must be at least 1"),
])
def test_bad_input(tmp_path, args, match):
    r = icarl("reproduce", *SMALL, "--out", str(tmp_path / "x"), "--no-progress", *args)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and match in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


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
