"""``icarl train --sweep-run``: one run of a sweep trained again, step by step."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from icarl import NUMERICS
from icarl.cli import main
from icarl.sweep import Cell, SweepStore
from cli_helpers import one_line_error
from test_recording import scalar_series

SWEEP = ["--cases", "1", "--systems", "direct,baseline", "--sizes", "3", "--runs", "3", "--trials", "30",
         "--workers", "1", "--seed", "4"]
CELL = Cell(1, "direct", 3)


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sweep") / "sweep"
    assert main(["reproduce", *SWEEP, "--out", str(out), "--no-progress"]) == 0
    return out


def test_a_sweep_run_trained_again_gives_its_cells_outcomes_and_a_recording(sweep_dir, tmp_path, capsys,
                                                                           monkeypatch):
    monkeypatch.chdir(tmp_path)
    rrd = tmp_path / "run.rrd"
    assert main(["train", "--sweep-run", str(sweep_dir), CELL.name, "2", "--record", str(rrd), "--no-progress"]) == 0
    out, err = capsys.readouterr()
    assert "the same successes and trial lengths as run 2 of case1-direct-size03" in err
    assert "(last 30 of 30 trials); run written to runs/case1-direct-size03-run2-sweepseed4" in out

    saved = SweepStore(sweep_dir).load(CELL)
    out = tmp_path / "runs" / "case1-direct-size03-run2-sweepseed4"
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["system"], summary["size"], summary["case"], summary["trials"]) == ("direct", 3, 1, 30)
    assert summary["seed"] is None
    assert summary["sweep_run"] == {"sweep_seed": 4, "cell": CELL.name, "run": 2}
    np.testing.assert_array_equal(summary["successes"], saved.successes[2])
    np.testing.assert_array_equal(summary["lengths"], saved.lengths[2])
    # another run of the cell is another run
    assert summary["successes"] != saved.successes[0].tolist() or summary["lengths"] != saved.lengths[0].tolist()

    [recording] = RrdReader(rrd).recordings()
    assert recording.recording_id.startswith("train-direct-size3-case1-sweepseed4-run2-kinematic-")
    assert scalar_series(rrd, "success") == summary["successes"]
    assert scalar_series(rrd, "trial_length") == summary["lengths"]


@pytest.mark.parametrize("newer", [False, True])
def test_a_sweep_run_whose_cell_file_differs_is_a_warning(sweep_dir, tmp_path, capsys, monkeypatch, newer):
    if newer:  # as if this icarl's numbers had changed since the sweep
        monkeypatch.setattr("icarl.train.NUMERICS", NUMERICS + 1)
    sweep = Path(shutil.copytree(sweep_dir, tmp_path / "sweep"))
    store = SweepStore(sweep)
    saved = store.load(CELL)
    saved.lengths[1, 0] += 1  # as if the sweep had computed another trial
    with np.load(store.path(CELL)) as cell:
        arrays = dict(cell)
    arrays["lengths"] = saved.lengths
    np.savez_compressed(store.path(CELL), **arrays)
    assert main(["train", "--sweep-run", str(sweep), CELL.name, "1", "--out", str(tmp_path / "run"),
                 "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "the successes or trial lengths differ from run 1 of case1-direct-size03" in err
    assert (tmp_path / "run" / "summary.json").exists()  # the run is kept
    why = f"(that sweep is of numerics version {NUMERICS}, this icarl's is {NUMERICS + 1})"
    assert (why in err) == newer, err


@pytest.mark.parametrize("args,match", [
    (["{sweep}", "case1-direct-size3", "0"], "'case1-direct-size3' is not a cell name (those look like "
                                             "case1-indexed-size08)"),
    (["{sweep}", "case1-indexed-size03", "0"], "ran no indexed cells"),
    (["{sweep}", CELL.name, "3"], "ran runs 0..2 of each cell, not 3"),
    (["{sweep}", CELL.name, "-1"], "ran runs 0..2 of each cell, not -1"),
    (["{sweep}", CELL.name, "two"], "--sweep-run RUN must be a run index (0, 1, ...), got 'two'"),
    (["", CELL.name, "0"], "--sweep-run DIR: "),
    (["{sweep}", "case1-direct-size101", "0"], "cell case1-direct-size101: size must be in 2..100, got 101"),
    (["{sweep}", "case3-direct-size03", "0"], "cell case3-direct-size03: unknown case 3"),
    (["{tmp}", CELL.name, "0"], "holds no sweep (no sweep.json)"),
    (["{tmp}/missing", CELL.name, "0"], "missing"),
    (["{sweep}", CELL.name, "0", "--size", "8"], "it takes no --size"),
    (["{sweep}", CELL.name, "0", "--seed", "1", "--trials", "3"], "it takes no --trials, --seed"),
    (["{sweep}", CELL.name, "0", "--config", "{tmp}/c.toml"], "it takes no --config"),
    (["{sweep}", CELL.name, "0", "--rig", "mujoco"], "trains on the kinematic rig, as the sweep did, not --rig mujoco"),
])
def test_bad_sweep_runs_are_one_line_errors(sweep_dir, tmp_path, capsys, args, match):
    args = [a.format(sweep=sweep_dir, tmp=tmp_path) for a in args]
    err = one_line_error(capsys, ["train", "--out", str(tmp_path / "run"), "--no-progress", "--sweep-run", *args])
    assert match in err
    assert not (tmp_path / "run").exists()


def test_a_sweep_run_short_of_its_three_values_is_a_usage_error(sweep_dir, capsys):
    with pytest.raises(SystemExit) as stopped:
        main(["train", "--sweep-run", str(sweep_dir), CELL.name])
    assert stopped.value.code == 2
    assert "argument --sweep-run: expected 3 arguments" in capsys.readouterr().err


@pytest.mark.parametrize("damage,problem", [
    (lambda p: p.write_bytes(p.read_bytes()[:100]), "not a valid .npz file"),
    (lambda p: (p.unlink(), p.mkdir()), "case1-direct-size03"),
])
def test_a_damaged_cell_file_is_named_before_the_run(sweep_dir, tmp_path, capsys, damage, problem):
    sweep = Path(shutil.copytree(sweep_dir, tmp_path / "sweep"))
    damage(SweepStore(sweep).path(CELL))
    err = one_line_error(capsys, ["train", "--sweep-run", str(sweep), CELL.name, "0", "--out",
                                  str(tmp_path / "run"), "--no-progress"])
    assert problem in err
    assert not (tmp_path / "run").exists()


def test_a_cell_the_sweep_has_no_file_for_is_trained_with_nothing_to_compare(sweep_dir, tmp_path, capsys):
    assert main(["train", "--sweep-run", str(sweep_dir), "case1-direct-size04", "0", "--out", str(tmp_path / "run"),
                 "--no-progress"]) == 0
    assert "holds no file for case1-direct-size04 (not computed yet, or not among that sweep's cells)" in (
        capsys.readouterr().err)
