"""The learners as wholes: which updates run when, persistence, determinism."""

import dataclasses
import math

import numpy as np
import pytest

from icarl.config import Config, ConfigError, Schedule
from icarl.learner import Learner
from icarl.robot import InitialConditions, Outcome
from icarl.run import setup
from icarl.task import Task, TaskConfig
from icarl.trial import run_trial
from sim.kinematic import KinematicRig


def make(system, size=4, seed=0, config=None):
    task = Task.for_case(1)
    config = config or Config.defaults(system)
    return Learner(system, size, task.case.input_bounds, config, np.random.default_rng(seed))


def drive(learner, steps=20, seed=5):
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        learner.act(*rng.uniform(-1.0, 1.0, 2))


@pytest.mark.parametrize("system", ["direct", "indexed"])
def test_partition_learns_after_failure_not_after_success(system):
    a = make(system)
    before = [x.copy() for x in (a.w_hitch, a.w_goal, a.w_grid)]
    drive(a)
    a.end_trial(success=True)
    for old, new in zip(before, (a.w_hitch, a.w_goal, a.w_grid)):
        np.testing.assert_array_equal(old, new)
    drive(a)
    a.end_trial(success=False)
    changed = [not np.array_equal(old, new) for old, new in zip(before, (a.w_hitch, a.w_goal, a.w_grid))]
    assert any(changed)


def test_baseline_partition_is_fixed_equal_width_boxes():
    b = make("baseline", size=4)
    np.testing.assert_allclose(b.w_hitch, [-0.75, -0.25, 0.25, 0.75])
    np.testing.assert_array_equal(b.w_goal, b.w_hitch)
    assert b.log.shape[0] == 0 and b.w_grid.shape[0] == 0
    for success in (False, True, False):
        drive(b)
        b.end_trial(success)
    np.testing.assert_allclose(b.w_hitch, [-0.75, -0.25, 0.25, 0.75])


def test_baseline_box_centres_are_exactly_antisymmetric():
    """A rule symmetric in the inputs must read the same off both halves of
    the grid (the spec's 6 x 6 sanity fact hangs on an exact tie at h = -g)."""
    for size in range(2, 101):
        centres = make("baseline", size=size).w_hitch
        np.testing.assert_array_equal(centres, -centres[::-1])
        np.testing.assert_allclose(np.diff(centres), 2.0 / size, rtol=1e-12)


def test_baseline_output_neurons_learn_alone():
    """No cooperation: a failure changes only the neurons that fired."""
    b = make("baseline", size=4)
    v0 = b.v.copy()
    b.act(0.0, 0.0)  # one neuron fires
    b.end_trial(False)
    assert np.count_nonzero(b.v != v0) == 1
    i = make("indexed", size=4)
    v0 = i.v.copy()
    i.act(0.0, 0.0)
    i.end_trial(False)
    assert np.count_nonzero(i.v != v0) > 1  # cooperation spreads the change


def test_selected_output_index_is_row_hitch_column_goal():
    b = make("baseline", size=4)
    b.v[:] = np.arange(1, 17)
    bounds = Task.for_case(1).case.input_bounds
    # hitch in the lowest box, goal in the highest: row 0, column 3.
    assert b.act(-0.9 * bounds[0], 0.9 * bounds[1]) == 4.0
    assert b.act(0.9 * bounds[0], -0.9 * bounds[1]) == 13.0


def test_abort_changes_nothing_and_keeps_the_trial_counter():
    a = make("indexed")
    snapshot = [x.copy() for x in a.arrays()]
    drive(a)
    a.abort_trial()
    assert a.trial == 0 and a.t == 0
    for old, new in zip(snapshot, a.arrays()):
        if old.ndim == 2 and old.shape[0] == a.config.learner.log_length:
            continue  # the log's stale rows are never replayed
        np.testing.assert_array_equal(old, new)


def test_frozen_learner_does_not_learn():
    a = make("direct")
    a.learning = False
    snapshot = [x.copy() for x in (a.w_grid, a.v)]
    drive(a)
    a.end_trial(False)
    for old, new in zip(snapshot, (a.w_grid, a.v)):
        np.testing.assert_array_equal(old, new)
    assert a.trial == 0


@pytest.mark.parametrize("system", ["baseline", "direct", "indexed"])
def test_save_load_round_trip_is_exact(tmp_path, system):
    a = make(system, size=5, seed=3)
    for success in (False, True, False):
        drive(a, seed=success + 1)
        a.end_trial(success)
    drive(a, steps=7)  # mid-trial state too
    a.save(tmp_path / "learner.npz")
    b = Learner.load(tmp_path / "learner.npz")
    assert (b.system, b.size, b.trial, b.t, b.input_bounds) == (a.system, a.size, a.trial, a.t, a.input_bounds)
    assert b.params == a.params
    for x, y in zip(a.arrays(), b.arrays()):
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)
    # And they go on identically.
    rng_a, rng_b = np.random.default_rng(9), np.random.default_rng(9)
    outs = [(a.act(*rng_a.uniform(-1, 1, 2)), b.act(*rng_b.uniform(-1, 1, 2))) for _ in range(30)]
    assert all(x == y for x, y in outs)


def test_load_rejects_a_file_that_is_not_a_learner(tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, x=np.zeros(3))
    with pytest.raises(ValueError, match="not a learner state"):
        Learner.load(bad)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a learner state"):
        Learner.load(junk)


def test_load_words_a_damaged_file_for_a_user(tmp_path):
    good = tmp_path / "good.npz"
    make("indexed").save(good)
    data = good.read_bytes()
    for name, content, problem in [("cut.npz", data[:len(data) // 2], "not a valid .npz file"),
                                   ("empty.npz", b"", "the file is empty"),
                                   ("junk.npz", b"not a zip", "not a valid .npz file")]:
        path = tmp_path / name
        path.write_bytes(content)
        with pytest.raises(ValueError) as caught:
            Learner.load(path)
        # numpy's own words for a non-zip file advise allow_pickle=, no help with a damaged file
        assert str(caught.value) == f"{path} is not a learner state: {problem}"
    np.savez(tmp_path / "partial.npz", meta=np.array("{}"), w_hitch=np.zeros(3))
    with pytest.raises(ValueError, match="partial.npz is not a learner state: it has no array 'w_goal'"):
        Learner.load(tmp_path / "partial.npz")
    with pytest.raises(FileNotFoundError):
        Learner.load(tmp_path / "missing.npz")


def test_invalid_system_and_size():
    with pytest.raises(ConfigError, match="unknown system"):
        make("fancy")
    for size in (1, 101, 8.0, True):
        with pytest.raises(ConfigError, match=r"size must be a whole number in 2\.\.100"):
            make("indexed", size=size)


def test_a_learner_built_in_python_checks_its_config_as_a_file_would_be():
    """Each of these was taken, then failed deep in a kernel (a division by
    zero), ran a learner whose weights grew to 1e13, or was saved to a file
    that ``Learner.load`` refuses."""
    config = Config.defaults("indexed")
    rng = np.random.default_rng(0)
    bad = {"log_every": 0, "eligibility_decay": 2.0, "sigma": Schedule(1.0, 0.1, 0.0), "log_every ": 2.5,
           "gamma": "1"}
    for key, value in bad.items():
        learner = dataclasses.replace(config.learner, **{key.strip(): value})
        with pytest.raises(ConfigError, match=f"learner.{key.strip()}"):
            Learner("indexed", 8, (1.0, 1.0), dataclasses.replace(config, learner=learner), rng)
    for bounds in ((0.0, 0.0), (1.0,), (1.0, math.inf), (1.0, math.nan)):
        with pytest.raises(ConfigError, match="input_bounds must be two positive finite numbers"):
            Learner("indexed", 8, bounds, config, rng)
    assert Learner("indexed", np.int64(8), (1, 1), config, rng).size == 8


def test_setup_is_deterministic_and_seed_dependent():
    config = Config.defaults("indexed")
    _, a, ra = setup("indexed", 6, 1, config, 11)
    _, b, rb = setup("indexed", 6, 1, config, 11)
    _, c, rc = setup("indexed", 6, 1, config, 12)
    np.testing.assert_array_equal(a.w_hitch, b.w_hitch)
    np.testing.assert_array_equal(a.v, b.v)
    assert ra.uniform() == rb.uniform()
    assert not np.array_equal(a.w_hitch, c.w_hitch)
    # The trials' initial conditions do not depend on the system.
    _, _, r_base = setup("baseline", 6, 1, Config.defaults("baseline"), 11)
    assert setup("indexed", 6, 1, config, 11)[2].uniform() == r_base.uniform()


def _schedule(schedule, trial):
    """The spec's schedule of trials, end + (start - end) exp(-T / tau)
    (``network.schedule``, written again here)."""
    return schedule.end + (schedule.start - schedule.end) * math.exp(-trial / schedule.tau)


def _width(schedule, trial):
    """A neighborhood width W(T): the schedule rounded half up (``network.width_schedule``)."""
    return int(math.floor(_schedule(schedule, trial) + 0.5))


# Trials 60 and 150 of the indexed and direct defaults (this test and the
# next): alpha(T) well below alpha(0), and W(60) = 1, W(150) = 0 for both
# (W(0) is 1 for indexed, 2 for direct); at T // 3 alpha is larger, and W(20)
# is 1 (indexed) or 2 (direct), W(50) is 1.
@pytest.mark.parametrize("trial", [0, 60, 150])
@pytest.mark.parametrize("log_every,steps", [(1, 10), (1, 100), (5, 7)])
def test_a_failure_moves_the_partition_by_alpha_gamma_over_the_logged_count(log_every, steps, trial):
    """A constant input x for ``steps`` steps, then failure on trial T: its n =
    ceil(steps / log_every) logged states replay at rate alpha(T) gamma / n, so
    every unit within W(T) of the winner ends at x + (w0 - x)(1 - alpha(T) gamma / n)^n
    and every other unit is where it was."""
    task = Task.for_case(1)
    config = Config.defaults("indexed")
    config.learner.log_every = log_every
    lc = config.learner
    learner = Learner("indexed", 6, task.case.input_bounds, config, np.random.default_rng(0))
    learner.trial = trial
    x = 0.3
    w0 = learner.w_hitch.copy()
    winner = int(np.argmin(np.abs(w0 - x)))
    for _ in range(steps):
        learner.act(x * task.case.input_bounds[0], 0.0)
    learner.end_trial(False)
    n = -(-steps // log_every)
    width = _width(lc.input_neighborhood, trial)
    factor = (1 - _schedule(lc.alpha, trial) * lc.gamma / n) ** n
    for u in range(6):
        want = x + (w0[u] - x) * factor if abs(u - winner) <= width else w0[u]
        assert learner.w_hitch[u] == pytest.approx(want, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("trial", [0, 60, 150])
@pytest.mark.parametrize("log_every,steps", [(1, 10), (1, 100), (5, 7)])
def test_a_failure_moves_the_direct_map_by_alpha_gamma_over_the_logged_count(log_every, steps, trial):
    """The direct analogue: a constant input x (a 2-vector) for ``steps``
    steps, then failure on trial T: every unit within Chebyshev distance
    W(T) of the winner on the grid ends at x + (w0 - x)(1 - alpha(T) gamma / n)^n,
    every other unit is where it was."""
    task = Task.for_case(1)
    config = Config.defaults("direct")
    config.learner.log_every = log_every
    lc = config.learner
    size = 6
    learner = Learner("direct", size, task.case.input_bounds, config, np.random.default_rng(0))
    learner.trial = trial
    x = np.array([0.3, -0.2])
    w0 = learner.w_grid.copy()
    winner = int(np.argmin(((w0 - x) ** 2).sum(axis=1)))
    for _ in range(steps):
        learner.act(x[0] * task.case.input_bounds[0], x[1] * task.case.input_bounds[1])
    learner.end_trial(False)
    n = -(-steps // log_every)
    width = _width(lc.input_neighborhood, trial)
    factor = (1 - _schedule(lc.alpha, trial) * lc.gamma / n) ** n
    rows, cols = np.divmod(np.arange(size * size), size)
    near = np.maximum(np.abs(rows - winner // size), np.abs(cols - winner % size)) <= width
    assert near.sum() >= (4 if width else 1)  # (a corner's neighborhood of width 1 has 4 units)
    want = np.where(near[:, None], x + (w0 - x) * factor, w0)
    np.testing.assert_allclose(learner.w_grid, want, rtol=1e-9, atol=1e-12)


_T = 90
"""The trial of the schedules test, with :func:`_moving_schedules`: every
schedule there is far from its value at 0, and the widths there differ
from those at 0 and at T // 3."""


def _moving_schedules(system):
    """``system``'s defaults with every schedule moving, each with its own
    time constant (so that one read in place of another shows). At T = 90:
    sigma 0.041 (0.2 at T = 0), alpha 0.32 (0.9), beta 0.14 (0.9), input
    width 2 (8; 5 at T = 30), output width 1 (3; 2 at T = 30)."""
    config = Config.defaults(system)
    lc = config.learner
    lc.sigma = Schedule(0.2, 0.01, 50.0)
    lc.alpha = Schedule(0.9, 0.1, 70.0)
    lc.beta = Schedule(0.9, 0.05, 40.0)
    lc.input_neighborhood = Schedule(8.0, 0.0, 60.0)
    lc.output_neighborhood = Schedule(3.0, 0.5, 80.0)
    return config


def _chebyshev_box(size, index, width):
    """Flat indices within Chebyshev distance ``width`` of ``index`` on a size x size grid."""
    rows, cols = np.divmod(np.arange(size * size), size)
    return np.flatnonzero(np.maximum(np.abs(rows - index // size), np.abs(cols - index % size)) <= width)


def _expected_end_of_trial(system, size, config, trial, v, e, e_time, steps, success, log, w_hitch, w_goal,
                           w_grid):
    """What the spec (section 2) says the end of trial ``trial`` after
    ``steps`` steps does, computed here from its formulas: decay of the
    eligibilities to the last step, v <- sign(v)(|v| + e sigma(T) f), then for
    ICARL cooperation v_i <- (1 - beta(T)) v_i + beta(T) mean_{N_i(T)} v_n
    and, after a failure only, partition learning: the log replayed, each
    input moving its winner's neighborhood by alpha(T) gamma / n (x - w)."""
    lc = config.learner
    f = 1.0 if success else -1.0
    e = e * lc.eligibility_decay ** (steps - e_time).astype(float)
    v = np.where(e != 0.0, np.sign(v) * (np.abs(v) + e * _schedule(lc.sigma, trial) * f), v)
    w_hitch, w_goal, w_grid = w_hitch.copy(), w_goal.copy(), w_grid.copy()
    if system == "baseline":
        return v, w_hitch, w_goal, w_grid
    beta, width = _schedule(lc.beta, trial), _width(lc.output_neighborhood, trial)
    v = np.array([(1 - beta) * v[i] + beta * v[_chebyshev_box(size, i, width)].mean() for i in range(v.size)])
    if not success:
        rate = _schedule(lc.alpha, trial) * lc.gamma / len(log)
        width = _width(lc.input_neighborhood, trial)
        for x in log:
            if system == "direct":
                near = _chebyshev_box(size, int(np.argmin(((w_grid - x) ** 2).sum(axis=1))), width)
                w_grid[near] += rate * (x - w_grid[near])
            else:
                for w, xi in ((w_hitch, x[0]), (w_goal, x[1])):
                    winner = int(np.argmin(np.abs(w - xi)))
                    near = slice(max(winner - width, 0), winner + width + 1)
                    w[near] += rate * (xi - w[near])
    return v, w_hitch, w_goal, w_grid


@pytest.mark.parametrize("trial", [0, _T])
@pytest.mark.parametrize("success", [False, True])
@pytest.mark.parametrize("system", ["baseline", "direct", "indexed"])
def test_the_end_of_a_trial_uses_the_schedules_at_its_trial(system, success, trial):
    """Known eligibilities (some decayed, some zero) and a known state log in
    place, trial counter T: the end of the trial changes the output weights
    and the input maps as the spec's formulas with sigma(T), alpha(T),
    beta(T) and the widths W(T) say (baseline: the output update alone;
    indexed: 1-D partition updates and cooperation; direct: the 2-D update
    with the Chebyshev neighborhood on the grid, and cooperation)."""
    config = _moving_schedules(system)
    lc = config.learner
    assert lc.log_every == 1  # n = steps
    if trial:
        for schedule in (lc.sigma, lc.alpha, lc.beta):
            assert _schedule(schedule, trial) < 0.4 * _schedule(schedule, 0)
        for schedule in (lc.input_neighborhood, lc.output_neighborhood):
            assert 1 <= _width(schedule, trial) != _width(schedule, 0)
            assert _width(schedule, trial) != _width(schedule, trial // 3)
    size, steps = 6, 25
    learner = Learner(system, size, Task.for_case(1).case.input_bounds, config, np.random.default_rng(3))
    rng = np.random.default_rng(8)
    n = size * size
    learner.v[:] = rng.choice([-1.0, 1.0], n) * rng.uniform(0.01, 0.3, n)  # e sigma f takes some past zero
    learner.e[:] = np.where(rng.random(n) < 0.3, 0.0, rng.uniform(0.1, 3.0, n))  # some never fired
    learner.e_time[:] = rng.integers(0, steps + 1, n)  # last fired at these steps: decayed since
    log = rng.uniform(-1.0, 1.0, (steps, 2))
    if system != "baseline":
        learner.log[:steps] = log
    learner.t, learner.trial = steps, trial
    want = _expected_end_of_trial(system, size, config, trial, learner.v.copy(), learner.e.copy(),
                                  learner.e_time.copy(), steps, success, log, learner.w_hitch, learner.w_goal,
                                  learner.w_grid)
    before = [x.copy() for x in (learner.v, learner.w_hitch, learner.w_goal, learner.w_grid)]
    learner.end_trial(success)
    assert learner.trial == trial + 1 and not learner.e.any()
    for name, got, expected, old in zip(("v", "w_hitch", "w_goal", "w_grid"),
                                        (learner.v, learner.w_hitch, learner.w_goal, learner.w_grid), want, before):
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12, err_msg=name)
        moves = name == "v" or (not success and system != "baseline" and old.size > 0)
        assert moves == (not np.array_equal(got, old)), name


# The ultimate success rates of docs/results/results.csv, case 1, size 8 (100
# runs each: 0.899 direct, 0.940 indexed), less 3 standard deviations of a mean of
# 20 runs. Measured with seeds 0-399 (run_fast, 500 trials, the defaults): overall
# means 0.902 and 0.933 (as the CSV's); per-run standard deviations 0.17 and 0.21;
# the 20 disjoint groups of 20 seeds gave means of 0.80-0.97 and 0.80-0.99, with
# standard deviations 0.043 and 0.055, the figures used (a little above 0.17 / sqrt(20)
# and 0.21 / sqrt(20)). Seeds 0-19, the test's, give 0.868 and 0.893. (Means of five
# seeds spread with standard deviations 0.075 and 0.098, lowest 0.71 and 0.59: a
# threshold they allow would guard little.) The analytic tests above catch the
# subtler mistakes; this one, gross ones (schedules at a third of their speed: 0.68
# for direct; no output update after failures: 0.18 and 0.01).
_LEARNS = {"direct": 0.8992 - 3 * 0.043, "indexed": 0.9402 - 3 * 0.055}


@pytest.mark.parametrize("system", ["direct", "indexed"])
def test_direct_and_indexed_icarl_learn_case_1_at_size_8(system):
    """500 trials of case 1 at size 8 (20 runs, under a second): the mean
    ultimate success rate (last 50 trials) is near the documented one."""
    from icarl.fast import run_fast
    from icarl.metrics import ultimate_success_rate

    config = Config.defaults(system)
    rates = []
    for seed in range(20):
        task, learner, rng = setup(system, 8, 1, config, seed)
        outcomes, _ = run_fast(learner, task, task.sample_initials(rng, 500))
        rates.append(ultimate_success_rate(outcomes == Outcome.SUCCESS))
    assert np.mean(rates) >= _LEARNS[system], rates


def _assert_cache_matches_weights(learner):
    """Every built square of the winner cache lists what building it from
    the current weights would list: the cache never answers for old weights."""
    from icarl import network

    out = np.zeros(network.CELL_CAPACITY, dtype=np.int32)
    built = np.flatnonzero(learner.counts != network.UNBUILT)
    for cell in built:
        count = network.cell_candidates(learner.w_grid, cell // network.CELLS, cell % network.CELLS, out)
        assert learner.counts[cell] == count
        if count > 0:
            np.testing.assert_array_equal(learner.cells[cell, :count], out[:count])
    return len(built)


_SURE = TaskConfig(goal_radius=TaskConfig().start_distance - 0.08)
"""Case 1 with a success radius 0.08 in short of the start distance, for
trials of one step whose outcome the kinematics decide, however the learner
steers (one step, so its two steerings cover every learner): from |hitch|, |goal| <= 45
deg the first step brings the trailer at least 0.12 in nearer (measured on a
61 x 61 grid of them, both steerings), a success; from hitch 0 and goal
+-89.99 deg (:data:`_SURE_FAILURES`) it takes the goal angle to 90.17-90.21
deg, past its limit, and the trailer no nearer, a failure."""
_SURE_FAILURES = np.radians([[0.0, 89.99], [0.0, -89.99]])


def _sure_successes(count, first=0):
    """Initial (hitch, goal) angles at the centres of ``count`` distinct
    squares of the winner cache's grid (of the 8 x 8 within +-45 deg, row by
    row from square ``first``): each a trial of :data:`_SURE` that succeeds
    after one step, having built that square."""
    from icarl import network

    centres = -1.0 + (np.arange(network.CELLS) + 0.5) * 2.0 / network.CELLS
    inner = centres[np.abs(centres) <= 0.5]
    squares = np.array([(a, b) for a in inner for b in inner])[first:first + count]
    assert len(squares) == count
    return squares * Task.for_case(1).case.input_bounds


def test_the_winner_cache_follows_every_change_of_the_weights(tmp_path):
    """learn() after a failure, restore_state and load all leave a cache
    that matches the weights; and the cache is not saved with the state."""
    from icarl.fast import run_fast

    task, learner, rng = setup("direct", 8, 1, Config.defaults("direct"), 2)
    sure = Task.for_case(1, _SURE)
    built = failures = 0
    for k in range(40):
        before = learner.w_grid.copy()
        outcomes, _ = run_fast(learner, task, task.sample_initials(rng, 1))
        failures += int(not np.array_equal(before, learner.w_grid))
        built += _assert_cache_matches_weights(learner)
        if k % 2:
            # 8 squares built that learn() after a success leaves standing; then
            # (every other time) a failure that moves the weights under them
            before = learner.w_grid.copy()
            initials = _sure_successes(8, first=8 * (k // 2 % 8))
            if k % 4 == 3:
                initials = np.concatenate([initials, _SURE_FAILURES[k // 4 % 2:][:1]])
            outcomes, lengths = run_fast(learner, sure, initials)
            assert outcomes.tolist() == [Outcome.SUCCESS] * 8 + [Outcome.FAILURE] * (k % 4 == 3)
            assert lengths.tolist() == [1] * len(initials)
            failures += int(not np.array_equal(before, learner.w_grid))
            built += _assert_cache_matches_weights(learner)
    assert failures > 5 and built > 50  # both paths were exercised (by construction: 10 and 80 at least)
    saved = learner.copy_state()
    drive(learner, steps=50)
    learner.end_trial(False)  # moves the weights and rebuilds squares from them
    drive(learner, steps=50, seed=6)
    learner.restore_state(saved)
    _assert_cache_matches_weights(learner)
    learner.save(tmp_path / "learner.npz")
    assert set(np.load(tmp_path / "learner.npz").files) == {"meta", "w_hitch", "w_goal", "w_grid", "v", "e",
                                                              "e_time", "log"}
    loaded = Learner.load(tmp_path / "learner.npz")
    assert loaded.counts.shape == learner.counts.shape and np.all(loaded.counts == -1)


@pytest.mark.parametrize("system, size, cached", [("direct", 4, False), ("direct", 5, True),
                                                  ("baseline", 8, False), ("indexed", 8, False)])
def test_only_direct_maps_of_25_neurons_or_more_have_a_winner_cache(system, size, cached):
    learner = make(system, size=size)
    assert (learner.counts.shape[0] > 0) == cached


def test_kernel_arrays_are_the_state_arrays_then_the_cache_then_the_powers():
    learner = make("direct", size=5)
    assert [id(a) for a in learner.kernel_arrays()] == [id(a) for a in (*learner.arrays(), learner.cells,
                                                                          learner.counts, learner.powers)]


def test_weights_changed_between_trials_outside_learn_clear_the_cache(tmp_path):
    """A script that rounds or moves the direct map's weights between trials
    (scripts/embedded_cost.py does) gets a cache of the new weights, on the
    fast path and on the step-by-step path: it runs as a learner loaded
    with those weights (an empty cache) does."""
    from icarl.fast import run_fast

    task, learner, rng = setup("direct", 8, 1, Config.defaults("direct"), 4)
    run_fast(learner, task, task.sample_initials(rng, 3))
    for _ in range(3):
        drive(learner, steps=40)
        learner.abort_trial()  # squares built, weights as they were
        assert np.any(learner.counts >= 0)
        learner.w_grid[...] = np.clip(learner.w_grid[::-1] + 0.3, -1, 1)  # moved outside learn()
        learner.save(tmp_path / "moved.npz")
        fresh = Learner.load(tmp_path / "moved.npz")
        initial = task.sample_initials(rng, 1)
        assert [list(x) for x in run_fast(learner, task, initial)] == [list(x) for x in run_fast(fresh, task, initial)]
        for x, y in zip(learner.arrays(), fresh.arrays()):
            np.testing.assert_array_equal(x, y)
    drive(learner, steps=40)
    learner.abort_trial()
    learner.w_grid[...] = -learner.w_grid
    drive(learner, steps=30)
    assert _assert_cache_matches_weights(learner) > 0


def test_weights_set_back_to_those_of_an_earlier_trial_get_their_own_cache():
    """The fast path's trials move the weights and build squares for the
    moved ones; weights then set back to those at its start are checked
    against the weights the cache stands for, not those it saw at the start.
    (After 30 trials of training, trials whose outcomes the kinematics
    decide: failures move the weights, and the successes after the last of
    them build squares that no learn() clears.)"""
    from icarl.fast import run_fast

    sure = Task.for_case(1, _SURE)
    initials = np.concatenate([_SURE_FAILURES[:1], _sure_successes(8), _SURE_FAILURES[1:], _sure_successes(16, 8)])
    for trained in ("fast", "interface"):
        task, learner, rng = setup("direct", 8, 1, Config.defaults("direct"), 0)
        if trained == "fast":
            run_fast(learner, task, task.sample_initials(rng, 30))
            start = learner.w_grid.copy()
            outcomes, lengths = run_fast(learner, sure, initials)
        else:
            for _ in range(30):
                run_trial(KinematicRig(task), learner, task, task.sample_initial(rng))
            start = learner.w_grid.copy()
            results = [run_trial(KinematicRig(sure), learner, sure, InitialConditions(*initial))
                       for initial in initials]
            outcomes, lengths = [r.outcome for r in results], [r.steps for r in results]
        assert list(outcomes) == [Outcome.FAILURE] + [Outcome.SUCCESS] * 8 + [Outcome.FAILURE] + [Outcome.SUCCESS] * 16
        assert list(lengths) == [1] * len(initials)
        assert not np.array_equal(learner.w_grid, start) and np.any(learner.counts >= 0)
        learner.w_grid[...] = start
        inputs = np.random.default_rng(1).uniform(-1.0, 1.0, (500, 2)) * learner.input_bounds
        expected = learner.selected_neurons(inputs[:, 0], inputs[:, 1])
        for (hitch, goal), neuron in zip(inputs, expected):
            learner.act(hitch, goal)
            assert np.flatnonzero(learner.e).tolist() == [neuron], trained
            learner.abort_trial()


def _edited_state(tmp_path, edit_meta=None, edit_arrays=None, system="direct"):
    import json

    a = make(system, size=4)
    a.save(tmp_path / "good.npz")
    data = dict(np.load(tmp_path / "good.npz"))
    meta = json.loads(str(data.pop("meta")))
    if edit_meta:
        edit_meta(meta)
    if edit_arrays:
        edit_arrays(data)
    path = tmp_path / "bad.npz"
    np.savez(path, meta=np.array(json.dumps(meta)), **data)
    return path


@pytest.mark.parametrize("edit_meta,edit_arrays,problem", [
    (lambda m: m.update(size=8), None, "array 'w_grid' is float64 (16, 2), not float64 (64, 2)"),
    (lambda m: m.update(size=10**6), None, "its size is 1000000, not in 2..100"),
    (lambda m: m.update(size=4.0), None, "its size is 4.0, not a count"),
    (lambda m: m.update(input_bounds=[1.0]), None, "its input_bounds are [1.0], not two positive numbers"),
    (lambda m: m.update(input_bounds=[0, 0]), None, "not two positive numbers"),
    (lambda m: m.update(config=5), None, "its config is int, not a table"),
    (lambda m: m["config"]["task"].update(goal_radius=float("nan")), None, "task.goal_radius must be positive"),
    (lambda m: m["config"]["task"].update(control_period=0), None, "task.control_period must be positive"),
    (lambda m: m.update(system="baseline"), None, "array 'w_hitch' is float64 (0,), not float64 (4,)"),
    (lambda m: m.update(system="nope"), None, "unknown system 'nope'"),
    (lambda m: m.update(learning="yes"), None, "its learning is 'yes', not true or false"),
    (lambda m: m.update(trial=-1), None, "its trial is -1, not a count"),
    (None, lambda d: d.update(v=d["v"][:3]), "array 'v' is float64 (3,), not float64 (16,)"),
    (None, lambda d: d.update(v=d["v"].reshape(4, 4)), "array 'v' is float64 (4, 4), not float64 (16,)"),
    (None, lambda d: d.update(e_time=d["e_time"].astype(np.int32)), "array 'e_time' is int32"),
    (None, lambda d: d["v"].__setitem__(0, np.nan), "array 'v' holds values that are not finite"),
    (None, lambda d: d["v"].__setitem__(0, 0.0), "array 'v' holds 0"),
    (None, lambda d: d["e"].__setitem__(0, -1.0), "the eligibilities or their steps are negative"),
])
def test_load_checks_every_value_of_the_state(tmp_path, edit_meta, edit_arrays, problem):
    path = _edited_state(tmp_path, edit_meta, edit_arrays)
    with pytest.raises(ValueError) as err:
        Learner.load(path)
    assert str(err.value).startswith(f"{path} is not a learner state: ") and problem in str(err.value)


def test_a_baseline_whose_partition_moved_is_not_a_baseline(tmp_path):
    path = _edited_state(tmp_path, edit_arrays=lambda d: d["w_hitch"].__setitem__(0, 0.5), system="baseline")
    with pytest.raises(ValueError, match="its baseline partition is not the fixed equal-width boxes"):
        Learner.load(path)


def test_a_flipped_bit_anywhere_in_a_state_file_is_a_value_error_or_harmless(tmp_path):
    """Every byte of a saved state, one bit flipped: loading either fails
    with ValueError (the one line the commands print) or gives a state that
    passes every check (a flip inside a weight's mantissa)."""
    a = make("direct", size=2, config=Config.defaults("direct"))
    a.config.learner.log_length = 4  # a small file: every byte is tried
    a.log = np.zeros((4, 2))
    a.save(tmp_path / "good.npz")
    good = (tmp_path / "good.npz").read_bytes()
    bad = tmp_path / "bad.npz"
    failures = 0
    for i in range(len(good)):
        data = bytearray(good)
        data[i] ^= 0x04
        bad.write_bytes(bytes(data))
        try:
            Learner.load(bad)
        except ValueError:
            failures += 1
    assert failures > len(good) // 2  # most flips are caught (zip CRCs cover the arrays)


def test_states_the_code_writes_load_even_when_odd(tmp_path):
    """Input maps driven past any bound (a config with gamma 1000 overflows
    them to inf and NaN, and the kernels cope), and baseline centres one ulp
    from today's (as an earlier version placed them), are states this code
    wrote: they load."""
    odd = _edited_state(tmp_path, edit_arrays=lambda d: d["w_grid"].__setitem__((0, 0), np.nan))
    assert np.isnan(Learner.load(odd).w_grid[0, 0])
    old = _edited_state(tmp_path, edit_arrays=lambda d: d["w_hitch"].__setitem__(1, np.nextafter(d["w_hitch"][1], 9)),
                        system="baseline")
    assert Learner.load(old).system == "baseline"


def test_a_state_too_big_for_memory_is_not_called_damaged(tmp_path, monkeypatch):
    from icarl import io

    a = make("direct")
    a.save(tmp_path / "s.npz")

    def too_big(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(io.np, "load", too_big)
    with pytest.raises(MemoryError):
        Learner.load(tmp_path / "s.npz")


@pytest.mark.parametrize("size, case", [(5, 2), (8, 1), (8, 2), (10, 2)])
def test_direct_icarl_with_the_winner_cache_trains_as_without_it(size, case):
    """The cache changes no selection: a learner stripped of it, which
    searches every neuron at each step, ends every trial and every weight
    the same, bit for bit."""
    from icarl.fast import run_fast

    config = Config.defaults("direct")
    task, cached, rng = setup("direct", size, case, config, 11)
    initials = task.sample_initials(rng, 200)
    task, full, _ = setup("direct", size, case, config, 11)
    full.cells, full.counts, full._cache_weights = cached.cells[:0], cached.counts[:0], np.zeros((0, 2))
    a, b = run_fast(cached, task, initials), run_fast(full, task, initials)
    assert a[0].tolist() == b[0].tolist() and a[1].tolist() == b[1].tolist()
    assert (a[0] == 2).sum() > 50  # failures: the partition moved
    for x, y in zip(cached.arrays(), full.arrays()):
        assert x.tobytes() == y.tobytes()


def test_a_direct_learner_resumed_from_its_file_trains_as_one_never_stopped(tmp_path):
    """A loaded learner starts with an empty winner cache where the one that
    ran on has squares built (it stopped after a success, which leaves them):
    their trials and weights still agree."""
    from icarl.fast import run_fast

    config = Config.defaults("direct")
    task, probe, rng = setup("direct", 8, 2, config, 5)
    initials = task.sample_initials(rng, 160)
    split = 1 + max(k for k, outcome in enumerate(run_fast(probe, task, initials[:80])[0]) if outcome == 1)
    task, whole, _ = setup("direct", 8, 2, config, 5)
    task, part, _ = setup("direct", 8, 2, config, 5)
    run_fast(whole, task, initials[:split]), run_fast(part, task, initials[:split])
    assert np.any(whole.counts >= 0)
    part.save(tmp_path / "part.npz")
    resumed = Learner.load(tmp_path / "part.npz")
    assert np.all(resumed.counts == -1)
    a, b = run_fast(whole, task, initials[split:]), run_fast(resumed, task, initials[split:])
    assert a[0].tolist() == b[0].tolist() and a[1].tolist() == b[1].tolist()
    assert (a[0] == 2).sum() > 10
    for x, y in zip(whole.arrays(), resumed.arrays()):
        assert x.tobytes() == y.tobytes()
