"""``icarl calibrate``: the search space, the score, a tiny end-to-end search."""

import csv
import json
import tomllib
from pathlib import Path

import pytest

import icarl.calibrate as cal
from icarl.calibrate import SPACE, CalibrateArgs, calibrate, start_params, meets_claims, score, to_config
from icarl.config import Config
from icarl.report import PAPER_CASE1


def test_start_params_are_the_starting_point():
    for system in SPACE:
        assert to_config(system, start_params(system)) == Config()


@pytest.mark.parametrize("system", ["baseline", "direct", "indexed"])
def test_defaults_are_the_documented_calibration_choice(system):
    best = Path(__file__).resolve().parent.parent / "docs" / "calibration" / f"best-{system}.toml"
    assert Config.load(best, system) == Config.defaults(system)


def test_to_config_applies_dotted_keys_and_sigma_fraction():
    c = to_config("indexed", {"learner.sigma.start": 0.1, "learner.sigma.end_fraction": 0.3,
                              "learner.beta.tau": 30.0})
    assert c.learner.sigma.start == 0.1 and c.learner.sigma.end == pytest.approx(0.03)
    assert c.learner.beta.tau == 30.0


def test_baseline_space_has_no_icarl_parameters():
    assert not any("alpha" in k or "beta" in k or "neighborhood" in k for k in SPACE["baseline"])


def test_score_is_mean_absolute_percentage_points_from_the_paper():
    exact = {n: PAPER_CASE1[n][2] / 100 for n in (2, 5, 8)}
    assert score(exact, "indexed") == pytest.approx(0.0)
    off = {2: exact[2] + 0.1, 5: exact[5] - 0.3, 8: exact[8]}
    assert score(off, "indexed") == pytest.approx((10 + 30 + 0) / 3)


def test_tiny_search_writes_its_evidence_and_choice(tmp_path):
    args = CalibrateArgs(systems=["baseline"], sizes=[2, 4], candidates=3, runs=2, confirm=2,
                         confirm_runs=3, trials=20, workers=1, out=tmp_path, progress=False)
    chosen = calibrate(args)["baseline"]
    rows = list(csv.DictReader((tmp_path / "candidates.csv").open()))
    assert [r["stage"] for r in rows] == ["search"] * 3 + ["confirm"] * 2
    assert sum(int(r["chosen"]) for r in rows) == 1
    picked = next(r for r in rows if r["chosen"] == "1")
    assert picked["stage"] == "confirm" and int(picked["candidate"]) == chosen.index
    confirm_scores = [float(r["score_mad_pp"]) for r in rows if r["stage"] == "confirm"]
    assert float(picked["score_mad_pp"]) == min(confirm_scores)
    best = tomllib.loads((tmp_path / "best-baseline.toml").read_text())
    loaded = Config.load(tmp_path / "best-baseline.toml", "baseline")
    assert loaded == to_config("baseline", chosen.params)
    assert best["learner"]["sigma"]["start"] == chosen.params["learner.sigma.start"]
    # the table names config keys: the search's sigma fraction as the sigma.end it sets
    table = (tmp_path / "calibration.md").read_text()
    assert "end_fraction" not in table
    assert f"| `learner.sigma.end` | {best['learner']['sigma']['end']} (`sigma.start` x " in table
    # Only case 1 was run.
    assert all(p.name.startswith("case1-") for p in tmp_path.glob("sweeps/*/cells/*.npz"))


@pytest.mark.parametrize("system", ["baseline", "direct", "indexed"])
def test_the_papers_table_meets_its_claims(system):
    col = ["baseline", "direct", "indexed"].index(system)
    assert meets_claims({n: row[col] / 100 for n, row in PAPER_CASE1.items()}, system)


def test_claims_reject_what_inverts_the_table():
    flat = {n: 0.95 for n in range(2, 11)}
    assert not meets_claims(flat, "baseline")  # no need for large sizes
    assert not meets_claims(flat, "direct")  # no degradation with size
    assert meets_claims(flat, "indexed")
    fading = {**flat, 9: 0.86, 10: 0.83}
    assert not meets_claims(fading, "indexed")
    assert meets_claims({2: 0.5}, "direct")  # nothing to check


@pytest.mark.parametrize("flags,message", [
    (["--candidates", "0"], "--candidates must be at least 1, got 0"),
    (["--confirm-runs", "0"], "--confirm-runs must be at least 1, got 0"),
    (["--workers", "0"], "--workers must be at least 1, got 0"),
    (["--workers", "100000"], "--workers must be at most "),
    (["--seed", "-1"], "--seed must be non-negative, got -1"),
    (["--confirm-runs", "200000"], "--confirm-runs must be at most 100,000, got 200000"),
    (["--trials", "2000000"], "--trials must be at most 1,000,000, got 2000000"),
])
def test_bad_flags_are_one_line_errors(tmp_path, capsys, flags, message):
    from icarl.cli import main

    assert main(["calibrate", "--out", str(tmp_path / "c"), "--no-progress", *flags]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err
    assert not (tmp_path / "c").exists()


def test_an_out_that_is_a_file_is_refused(tmp_path, capsys):
    from icarl.cli import main

    blocker = tmp_path / "afile"
    blocker.write_text("")
    assert main(["calibrate", "--out", str(blocker), "--no-progress", "--candidates", "1"]) == 2
    assert "exists and is not a directory" in capsys.readouterr().err


def test_the_search_ranks_by_the_claims_before_the_score_and_confirms_on_fresh_runs(tmp_path, monkeypatch):
    # Candidate 1 has the best score but breaks direct ICARL's claim (no
    # degradation at size 10): the claim-keeping candidates go first, at the
    # search and at the confirmation, which runs on the next seed.
    import icarl.calibrate as cal

    calls = []
    rates = {0: {5: 0.90, 10: 0.80}, 1: {5: 0.90, 10: 0.90}, 2: {5: 0.92, 10: 0.80}}
    scores = {0: 30.0, 1: 10.0, 2: 20.0}

    def evaluate(args, system, index, stage, params, runs, seed):
        calls.append((stage, index, runs, seed))
        return cal.Evaluation(system, index, stage, params, rates[index], scores[index])

    monkeypatch.setattr(cal, "evaluate", evaluate)
    args = CalibrateArgs(systems=["direct"], sizes=[5, 10], candidates=3, runs=4, confirm=2, confirm_runs=7,
                         trials=20, seed=5, workers=1, out=tmp_path, progress=False)
    chosen = cal.calibrate(args)["direct"]
    assert not cal.meets_claims(rates[1], "direct") and cal.meets_claims(rates[2], "direct")
    assert calls == [("search", 0, 4, 5), ("search", 1, 4, 5), ("search", 2, 4, 5),
                     ("confirm", 2, 7, 6), ("confirm", 0, 7, 6)]
    assert chosen.index == 2 and chosen.stage == "confirm"


def test_a_second_calibration_into_the_same_out_adds_its_systems_to_the_tables(tmp_path, capsys):
    tiny = dict(sizes=[2, 4], candidates=2, runs=2, confirm=1, confirm_runs=2, trials=20, workers=1, out=tmp_path,
                progress=False)
    calibrate(CalibrateArgs(systems=["direct"], **tiny))
    alone = (tmp_path / "best-direct.toml").read_text()
    chosen = calibrate(CalibrateArgs(systems=["baseline"], **tiny))
    assert list(chosen) == ["baseline", "direct"]
    rows = list(csv.DictReader((tmp_path / "candidates.csv").open()))
    assert [(r["system"], r["stage"]) for r in rows] == [("baseline", "search")] * 2 + [("baseline", "confirm")] + \
        [("direct", "search")] * 2 + [("direct", "confirm")]
    text = (tmp_path / "calibration.md").read_text()
    assert "## baseline: candidate" in text and "## direct: candidate" in text
    assert (tmp_path / "best-direct.toml").read_text() == alone  # read back from its sweeps: the same choice
    from icarl.cli import main

    assert main(["calibrate", "--systems", "indexed", "--sizes", "2,4", "--candidates", "2", "--runs", "3",
                 "--confirm", "1", "--confirm-runs", "2", "--trials", "20", "--workers", "1", "--out", str(tmp_path),
                 "--no-progress"]) == 2
    assert capsys.readouterr().err == (f"icarl calibrate: error: {tmp_path} holds a calibration of other settings "
                                       "(runs differs): give another --out\n")
    assert not list(tmp_path.glob("sweeps/*indexed*"))


def test_a_calibration_removes_the_temporary_files_of_one_killed_mid_write(tmp_path):
    from cli_helpers import killed_mid_write

    names = ("calibrate.json", "candidates.csv", "calibration.md", "best-baseline.toml", "notes.txt")
    for name in names:
        killed_mid_write(tmp_path / name)
    calibrate(CalibrateArgs(systems=["baseline"], sizes=[2], candidates=1, runs=1, confirm=1, confirm_runs=1,
                            trials=5, workers=1, out=tmp_path, progress=False))
    left = [p.name for p in tmp_path.glob("*.tmp")]
    assert len(left) == 1 and left[0].startswith(".notes.txt."), left  # no calibration's file


def test_a_calibration_stopped_before_any_cell_does_not_hold_its_out(tmp_path):
    """A first call with a mistaken setting, stopped (or refused) before any
    sweep saved a cell, leaves only its record: the corrected call replaces
    it rather than be refused for settings that computed nothing."""
    from icarl.io import write_json

    tiny = dict(sizes=[2], candidates=1, runs=2, confirm=1, confirm_runs=2, trials=10, workers=1, out=tmp_path,
                progress=False)
    write_json(tmp_path / cal.RECORD, {"settings": {"runs": 99}, "systems": ["indexed"]})
    (tmp_path / "sweeps" / "search-indexed-000" / "cells").mkdir(parents=True)
    assert list(calibrate(CalibrateArgs(systems=["baseline"], **tiny))) == ["baseline"]
    record = json.loads((tmp_path / cal.RECORD).read_text())
    assert record["systems"] == ["baseline"] and record["settings"]["runs"] == 2


def test_sweeps_with_cells_but_no_record_are_refused_and_left_as_they_are(tmp_path, capsys):
    """The record removed: a calibration of other settings wrote its own
    record before its sweeps refused it, and the one the cells were of was
    then refused as of other settings."""
    from icarl.cli import main

    flags = ["calibrate", "--systems", "baseline", "--sizes", "2", "--candidates", "1", "--confirm-runs", "2",
             "--trials", "10", "--workers", "1", "--out", str(tmp_path), "--no-progress"]
    assert main([*flags, "--runs", "2"]) == 0
    (tmp_path / cal.RECORD).unlink()
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    capsys.readouterr()
    assert main([*flags, "--runs", "3"]) == 2
    assert capsys.readouterr().err == (f"icarl calibrate: error: {tmp_path} holds a calibration's sweeps but no "
                                       "calibrate.json, which says what they are of: restore it, or give another "
                                       "--out\n")
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_more_to_confirm_than_candidates_confirms_each_and_records_that(tmp_path):
    args = CalibrateArgs(systems=["baseline"], sizes=[2], candidates=2, runs=1, confirm=5, confirm_runs=1,
                         trials=5, workers=1, out=tmp_path, progress=False)
    calibrate(args)
    rows = list(csv.DictReader((tmp_path / "candidates.csv").open()))
    assert [r["stage"] for r in rows] == ["search"] * 2 + ["confirm"] * 2
    assert json.loads((tmp_path / "calibrate.json").read_text())["settings"]["confirm"] == 2


def test_a_calibration_under_way_holds_its_out(tmp_path, capsys):
    """A second calibration into the same --out took up the first's systems
    from its record and met its sweeps' locks, naming a system it was never
    asked for; now it is refused at once, and the record is left alone."""
    from icarl.cli import main
    from icarl.io import directory_lock, write_json

    write_json(tmp_path / cal.RECORD, {"settings": {}, "systems": ["baseline"]})
    record = (tmp_path / cal.RECORD).read_text()
    with directory_lock(tmp_path):  # as a calibration under way holds it
        assert main(["calibrate", "--systems", "indexed", "--sizes", "2", "--candidates", "1", "--runs", "2",
                     "--confirm-runs", "2", "--trials", "10", "--workers", "1", "--out", str(tmp_path),
                     "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{tmp_path} is in use by another icarl process" in err
    assert (tmp_path / cal.RECORD).read_text() == record and not (tmp_path / "sweeps").exists()
