"""The compiled fast path and the step-by-step interface path agree exactly."""

import dataclasses

import numpy as np
import pytest

from icarl.config import Config
from icarl.fast import run_fast
from icarl.robot import Outcome
from icarl.run import setup
from icarl.trial import run_trial
from sim.kinematic import KinematicRig


@pytest.mark.parametrize("system,case", [("baseline", 1), ("direct", 1), ("indexed", 1), ("indexed", 2)])
def test_fast_path_matches_interface_path(system, case):
    config = Config.defaults(system)
    trials = 60
    task, slow, rng = setup(system, 6, case, config, 4)
    rig = KinematicRig(task, config.kinematic)
    slow_results = [run_trial(rig, slow, task, task.sample_initial(rng)) for _ in range(trials)]
    task, fast, rng = setup(system, 6, case, config, 4)
    outcomes, lengths = run_fast(fast, task, task.sample_initials(rng, trials), config.kinematic)
    assert [r.outcome.value for r in slow_results] == outcomes.tolist()
    assert [r.steps for r in slow_results] == lengths.tolist()
    assert fast.trial == slow.trial == trials
    for x, y in zip(slow.arrays(), fast.arrays()):
        np.testing.assert_array_equal(x, y)
    assert {Outcome(o) for o in outcomes} <= {Outcome.SUCCESS, Outcome.FAILURE}


def test_fast_path_continues_a_run_in_chunks():
    config = Config.defaults("direct")
    task, a, rng = setup("direct", 5, 1, config, 2)
    whole, _ = run_fast(a, task, task.sample_initials(rng, 80))
    task, b, rng = setup("direct", 5, 1, config, 2)
    initials = task.sample_initials(rng, 80)
    first, _ = run_fast(b, task, initials[:30])
    second, _ = run_fast(b, task, initials[30:])
    assert whole.tolist() == first.tolist() + second.tolist()
    # and the learner ends where the whole run left it: the second chunk's
    # schedules go on from trial 30 (the outcomes alone can agree without it)
    assert a.trial == b.trial == 80
    for x, y in zip(a.arrays(), b.arrays()):
        np.testing.assert_array_equal(x, y)


def test_fast_path_refuses_a_learner_it_would_misuse():
    """Every fast-path trial learns from step 0: a frozen learner, or one in
    the middle of a trial, would silently be treated as neither."""
    config = Config.defaults("indexed")
    task, learner, rng = setup("indexed", 5, 1, config, 2)
    initials = task.sample_initials(rng, 3)
    learner.learning = False
    with pytest.raises(ValueError, match="learning"):
        run_fast(learner, task, initials)
    learner.learning = True
    learner.act(0.1, 0.2)
    with pytest.raises(ValueError, match="between trials"):
        run_fast(learner, task, initials)
    assert learner.trial == 0


def test_fast_path_refuses_initials_and_a_kinematic_config_it_would_misread():
    """Transposed initials ran 2 trials instead of 500; 1-D ones failed in
    numba's typing; NaN ran trials on NaN; a trailer of length 0 divided by 0."""
    from icarl.config import ConfigError
    from sim.kinematic import KinematicConfig

    config = Config.defaults("indexed")
    task, learner, rng = setup("indexed", 5, 1, config, 2)
    initials = task.sample_initials(rng, 500)
    for bad, match in ((initials.T, r"shape \(n, 2\), not shape \(2, 500\)"), (initials[:, 0], "not shape"),
                       (np.full((3, 2), np.nan), "finite")):
        with pytest.raises(ValueError, match=match):
            run_fast(learner, task, bad)
    with pytest.raises(ConfigError, match="kinematic lengths"):
        run_fast(learner, task, initials, KinematicConfig(trailer_length=0.0))
    assert learner.trial == 0


@pytest.mark.parametrize("system,size,case,substeps", [("direct", 6, 1, 1), ("indexed", 4, 2, 1),
                                                     ("baseline", 4, 2, 3)])
def test_runs_in_lockstep_are_each_run_alone(system, size, case, substeps):
    """More runs than lanes: lanes take the next run as theirs end, and the
    last busy lane moves into one whose run ends with none left; trials end
    at different steps in every lane, some at step 0 (a start past the
    hitch limit), one run at step 0 in every trial; the learners come in
    at different trials (their schedules' T), and direct ICARL at size 6
    has a winner cache per run. No run's numbers may depend on any of it."""
    from icarl.fast import LANES, run_fast_many
    from sim.kinematic import KinematicConfig

    config = Config.defaults(system)
    kinematic = KinematicConfig(substeps=substeps)
    runs, trials = LANES + 7, 25

    def made() -> tuple:
        out = [setup(system, size, case, config, seed) for seed in range(runs)]
        for seed, (task, learner, rng) in enumerate(out):  # seed % 3 trials before: T differs by run
            run_fast(learner, task, task.sample_initials(rng, seed % 3), kinematic)
        return out

    together, alone = made(), made()
    task = together[0][0]
    initials = np.stack([task.sample_initials(rng, trials) for _, _, rng in together])
    initials[0, :, 0] = 2.0 * task.hitch_limit  # run 0: every trial fails at step 0
    initials[1:, ::7, 0] = -2.0 * task.hitch_limit
    learners = [learner for _, learner, _ in together]
    outcomes, lengths = run_fast_many(learners, task, initials, kinematic)
    assert outcomes.shape == lengths.shape == (runs, trials)
    assert not lengths[0].any() and not lengths[1:, ::7].any() and lengths[1:, 1:7].all()
    assert len(set(lengths[:, -1].tolist())) > 1  # the runs' last trials end at different steps
    if system == "direct":
        assert learners[1].counts.shape[0] > 0  # (a winner cache is in play)
    for seed, (_, learner, _) in enumerate(alone):
        alone_outcomes, alone_lengths = run_fast(learner, task, initials[seed], kinematic)
        assert outcomes[seed].tolist() == alone_outcomes.tolist()
        assert lengths[seed].tolist() == alone_lengths.tolist()
        assert learners[seed].trial == learner.trial == seed % 3 + trials
        for x, y in zip(learners[seed].arrays(), learner.arrays()):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(learners[seed].counts, learner.counts)


def test_runs_in_lockstep_refuse_learners_or_initials_that_do_not_match():
    from icarl.fast import run_fast_many

    config = Config.defaults("indexed")
    task, a, rng = setup("indexed", 5, 1, config, 2)
    _, b, _ = setup("indexed", 6, 1, config, 3)
    initials = np.stack([task.sample_initials(rng, 3)] * 2)
    with pytest.raises(ValueError, match="share their system, size"):
        run_fast_many([a, b], task, initials)
    with pytest.raises(ValueError, match="one learner given twice"):
        run_fast_many([a, a], task, initials)
    shorter_log = dataclasses.replace(config, learner=dataclasses.replace(config.learner, log_length=50))
    _, b, _ = setup("indexed", 5, 1, shorter_log, 3)
    with pytest.raises(ValueError, match="share their system, size"):  # (a log of another length)
        run_fast_many([a, b], task, initials)
    _, b, _ = setup("indexed", 5, 1, config, 3)
    with pytest.raises(ValueError, match="initials hold 1 runs for 2 learners"):
        run_fast_many([a, b], task, initials[:1])
    with pytest.raises(ValueError, match=r"shape \(runs, n, 2\), not shape \(3, 2\)"):
        run_fast_many([a, b], task, initials[0])
    assert a.trial == b.trial == 0
    outcomes, lengths = run_fast_many([], task, np.zeros((0, 3, 2)))
    assert outcomes.shape == lengths.shape == (0, 3)
