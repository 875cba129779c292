"""The task rules: termination order, ranges, bang-bang steering."""

import math

import numpy as np
import pytest

from icarl.robot import Outcome
from icarl.task import CASES, Task

D = math.radians


def test_success_before_failure():
    task = Task.for_case(1)
    assert task.judge(D(100), D(120), 2.9, 5) is Outcome.SUCCESS
    assert task.judge(0.0, 0.0, 3.0, 5) is Outcome.SUCCESS  # within means <=
    assert task.judge(0.0, 0.0, 3.0001, 5) is Outcome.RUNNING


@pytest.mark.parametrize("case", [1, 2])
def test_hitch_limit(case):
    task = Task.for_case(case)
    assert task.judge(D(90), 0.0, 50.0, 1) is Outcome.RUNNING
    assert task.judge(D(90.01), 0.0, 50.0, 1) is Outcome.FAILURE
    assert task.judge(-D(90.01), 0.0, 50.0, 1) is Outcome.FAILURE


def test_goal_limit_only_in_case_1():
    assert Task.for_case(1).judge(0.0, D(90.01), 50.0, 1) is Outcome.FAILURE
    assert Task.for_case(1).judge(0.0, -D(89.9), 50.0, 1) is Outcome.RUNNING
    assert Task.for_case(2).judge(0.0, D(180), 50.0, 1) is Outcome.RUNNING


@pytest.mark.parametrize("case", [1, 2])
def test_a_nan_reading_fails_the_trial(case):
    task = Task.for_case(case)
    assert task.judge(math.nan, 0.0, 50.0, 1) is Outcome.FAILURE
    assert task.judge(0.0, math.nan, math.nan, 1) is Outcome.FAILURE


@pytest.mark.parametrize("case", [1, 2])
def test_step_cap(case):
    task = Task.for_case(case)
    assert task.judge(0.0, 0.0, 50.0, 999) is Outcome.RUNNING
    assert task.judge(0.0, 0.0, 50.0, 1000) is Outcome.FAILURE


@pytest.mark.parametrize("case", [1, 2])
def test_initial_draws_cover_the_case_ranges(case):
    task = Task.for_case(case)
    draws = task.sample_initials(np.random.default_rng(0), 5000)
    spec = CASES[case]
    assert np.abs(draws[:, 0]).max() <= D(spec.hitch_range_deg)
    assert np.abs(draws[:, 1]).max() <= D(spec.goal_range_deg)
    assert np.abs(draws[:, 0]).max() > 0.98 * D(spec.hitch_range_deg)
    assert np.abs(draws[:, 1]).max() > 0.98 * D(spec.goal_range_deg)
    assert abs(draws[:, 0].mean()) < 0.05 * D(spec.hitch_range_deg)


def test_bang_bang_thresholds_at_zero():
    task = Task.for_case(1)
    assert task.steering(0.0) == pytest.approx(D(45))
    assert task.steering(1e-300) == pytest.approx(D(45))
    assert task.steering(-1e-300) == pytest.approx(-D(45))


def test_unknown_case():
    with pytest.raises(ValueError, match="unknown case"):
        Task.for_case(3)
