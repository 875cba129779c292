"""The trial loop's contract with a user's rig (``icarl.trial.run_trial``)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from icarl.config import Config
from icarl.robot import Observation, Outcome
from icarl.run import setup
from icarl.trial import run_trial
from sim.kinematic import KinematicRig


class IntegerOutcomes(KinematicRig):
    """Reports each outcome as its integer code, as a protocol's decoder would."""

    def _observe(self) -> Observation:
        obs = super()._observe()
        return Observation(obs.hitch_angle, obs.goal_angle, obs.step, int(obs.outcome))


class Faulty(KinematicRig):
    """Raises at step ``fault_at`` of its first trial, or reads NaN there."""

    def __init__(self, *args, fault_at: int, nan: bool = False, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.fault_at, self.nan, self.faulted = fault_at, nan, False

    def step(self, steering_angle: float) -> Observation:
        obs = super().step(steering_angle)
        if obs.step == self.fault_at and not self.faulted:
            self.faulted = True
            if not self.nan:
                raise OSError("motor driver fault")
            return dataclasses.replace(obs, hitch_angle=math.nan)
        return obs


def _trials(rig_type, trials: int, **kwargs) -> tuple[list, object]:
    config = Config.defaults("indexed")
    task, learner, rng = setup("indexed", 4, 1, config, 0)
    rig = rig_type(task, config.kinematic, **kwargs)
    results = []
    for _ in range(trials):
        initial = task.sample_initial(rng)
        try:
            results.append(run_trial(rig, learner, task, initial))
        except (OSError, ValueError) as err:
            results.append(err)
    return results, learner


def test_a_rig_that_reports_integer_outcomes_runs_as_one_that_reports_members():
    expected, learner = _trials(KinematicRig, 20)
    got, learner_got = _trials(IntegerOutcomes, 20)
    assert [(r.outcome, r.steps) for r in got] == [(r.outcome, r.steps) for r in expected]
    assert all(type(r.outcome) is Outcome for r in got) and min(r.steps for r in got) > 0
    np.testing.assert_array_equal(learner_got.w_hitch, learner.w_hitch)


@pytest.mark.parametrize("nan", [False, True], ids=["raises", "reads-nan"])
def test_a_trial_that_raises_is_dropped_and_the_learner_goes_on_as_after_an_abort(nan):
    """A rig that raises mid-trial, or reads NaN (which the learner refuses):
    the error reaches the caller, the learner learns nothing from the
    trial, and the next trial starts at step 0 with no eligibility."""
    results, learner = _trials(Faulty, 1, fault_at=10, nan=nan)
    assert isinstance(results[0], ValueError if nan else OSError)
    assert "hitch_angle reading is not finite" in str(results[0]) if nan else True
    assert learner.t == 0 and learner.trial == 0 and not learner.e.any() and not learner.e_time.any()
    assert np.all(np.isfinite(learner.w_hitch)) and np.all(np.isfinite(learner.log))


class AbortsAt(Faulty):
    """Reports its first trial aborted at step ``fault_at``, as a rig should."""

    def step(self, steering_angle: float) -> Observation:
        obs = KinematicRig.step(self, steering_angle)
        if obs.step == self.fault_at and not self.faulted:
            self.faulted = True
            self._outcome = Outcome.ABORTED
            return Observation(math.nan, math.nan, obs.step, Outcome.ABORTED, "sensor fault")
        return obs


def test_a_nan_reading_never_reaches_the_weights():
    """One NaN reading in trial 0 (refused), then 60 trials: every input
    weight stays finite, and the run is the run of a rig that aborted that
    trial."""
    faulty, learner = _trials(lambda *a, **k: Faulty(*a, fault_at=10, nan=True, **k), 60)
    aborting, reference = _trials(lambda *a, **k: AbortsAt(*a, fault_at=10, **k), 60)
    assert isinstance(faulty[0], ValueError) and aborting[0].outcome is Outcome.ABORTED
    assert [(r.outcome, r.steps) for r in faulty[1:]] == [(r.outcome, r.steps) for r in aborting[1:]]
    assert np.all(np.isfinite(learner.w_hitch)) and np.all(np.isfinite(learner.w_goal))
    assert all(np.array_equal(a, b) for a, b in zip(learner.arrays(), reference.arrays()))
    assert learner.trial == reference.trial == 59


def test_the_learner_takes_readings_as_one_value_arrays_and_refuses_others():
    config = Config.defaults("indexed")
    _, a, _ = setup("indexed", 4, 1, config, 0)
    _, b, _ = setup("indexed", 4, 1, config, 0)
    assert a.act(0.1, -0.2) == b.act(np.array([0.1]), np.float32(-0.2).astype(np.float64))
    for bad in [("x", 0.0), (0.0, None), (np.zeros(2), 0.0), (0.0, math.inf), (True, 0.0)]:
        with pytest.raises(ValueError, match="reading"):
            b.act(*bad)
    assert b.t == 1 and np.array_equal(a.e, b.e)
