"""Run statistics: the ultimate success rate over completed trials."""

import numpy as np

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
