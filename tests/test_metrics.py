"""Run statistics: the ultimate success rate over completed trials."""

import numpy as np
import pytest

from icarl.metrics import completed_successes, ultimate_success_rate
from icarl.robot import Outcome

S, F, A = Outcome.SUCCESS, Outcome.FAILURE, Outcome.ABORTED


def test_aborted_trials_are_left_out_of_the_rate():
    outcomes = [F] * 10 + [S] * 49 + [A] * 3 + [S]
    done = completed_successes(outcomes)
    assert done.tolist() == [0] * 10 + [1] * 50
    # the last 50 completed trials all succeeded; counting the aborted ones
    # as failures would have given 47 / 50
    assert ultimate_success_rate(done) == 1.0
    assert ultimate_success_rate(np.array([o is S for o in outcomes], dtype=int)) == 47 / 50


def test_all_aborted_has_no_rate():
    assert completed_successes([A, A]).size == 0
    assert np.isnan(ultimate_success_rate(completed_successes([A, A])))


def test_the_trailing_mean_of_the_learning_curves():
    from icarl.metrics import rolling_rate

    np.testing.assert_allclose(rolling_rate(np.array([1, 0, 1, 1, 0]), 2), [1.0, 0.5, 0.5, 1.0, 0.5])
    np.testing.assert_allclose(rolling_rate(np.array([1, 0, 1, 1, 0]), 1), [1, 0, 1, 1, 0])


def _cell(successes: np.ndarray):
    from icarl.sweep import Cell, CellResult

    successes = np.asarray(successes, dtype=np.uint8)
    return CellResult(Cell(1, "indexed", 8), successes, np.ones_like(successes, dtype=np.int16))


def test_a_cell_is_summed_up_over_each_runs_last_50_trials_with_a_95_percent_t_interval():
    from scipy import stats

    from icarl.report import csv_text, markdown_text, summarize

    # three runs of 60 trials: the first 10 all succeed, the last 50 at 0.2, 0.4, 0.6
    runs = np.zeros((3, 60), dtype=np.uint8)
    runs[:, :10] = 1
    for r, wins in enumerate((10, 20, 30)):
        runs[r, 10:10 + wins] = 1
    row = summarize(_cell(runs))
    assert (row.runs, row.trials) == (3, 60)
    assert row.ultimate_success_rate == pytest.approx(0.4, abs=1e-12)
    half = 4.302652729911275 * 0.2 / np.sqrt(3)  # t(0.975, 2) times the standard error
    assert stats.t.ppf(0.975, 2) == pytest.approx(4.302652729911275)
    assert (row.ci95_low, row.ci95_high) == (0.0, pytest.approx(0.4 + half))  # clipped at 0
    # identical runs: no spread; one run: no interval at all
    same = summarize(_cell(np.tile(runs[1], (4, 1))))
    assert (same.ci95_low, same.ci95_high) == pytest.approx((0.4, 0.4))
    one = summarize(_cell(runs[:1]))
    assert one.ultimate_success_rate == pytest.approx(0.2) and np.isnan(one.ci95_low) and np.isnan(one.ci95_high)
    assert csv_text([one]).splitlines()[1] == "1,indexed,8,1,60,0.200000,nan,nan"
    assert "| 20.00 |" in markdown_text([one])  # no ± for a single run


def test_integer_outcome_codes_count_as_their_members():
    """``run_fast`` returns integer codes (int64), not the members:
    they count as the members."""
    members = [Outcome.SUCCESS, Outcome.FAILURE, Outcome.ABORTED, Outcome.SUCCESS]
    codes = np.array([int(o) for o in members], dtype=np.int8)
    np.testing.assert_array_equal(completed_successes(codes), completed_successes(members))
    assert completed_successes(codes).tolist() == [1, 0, 1]
    with pytest.raises(ValueError, match="not a valid Outcome"):
        completed_successes(["success"])
