"""The spec's sanity facts (section 1), measured through the real rig and learner."""


import numpy as np
import pytest

from icarl.config import Config
from icarl.learner import Learner
from icarl.robot import Outcome
from icarl.task import Task
from icarl.trial import run_trial
from sim.kinematic import KinematicRig


def rule(hitch, goal):
    """The fixed rule steer = sign(clip(g, +-0.5 rad) + h)."""
    return np.clip(goal, -0.5, 0.5) + hitch


def run_rule(case, trials=300):
    task = Task.for_case(case)
    rig = KinematicRig(task)
    rng = np.random.default_rng(7)
    results = []
    for _ in range(trials):
        obs = rig.reset(task.sample_initial(rng))
        while obs.outcome is Outcome.RUNNING:
            obs = rig.step(task.steering(rule(obs.hitch_angle, obs.goal_angle)))
        results.append((obs.outcome is Outcome.SUCCESS, obs.step))
    return results


@pytest.mark.parametrize("case,mean_steps,max_steps", [(1, 283, 320), (2, 410, 700)])
def test_fixed_rule_succeeds_with_the_spec_trial_lengths(case, mean_steps, max_steps):
    results = run_rule(case)
    assert all(ok for ok, _ in results)
    lengths = [n for _, n in results]
    assert np.mean(lengths) == pytest.approx(mean_steps, rel=0.03)
    assert max(lengths) <= max_steps


def grid_rate(case, size, trials=250, ties_to_goal=True):
    """The rule read off at the centres of a size x size grid, frozen in a
    baseline learner; a centre on the rule's boundary steers toward the goal,
    or, without ``ties_to_goal``, as the learner's threshold does."""
    task = Task.for_case(case)
    learner = Learner("baseline", size, task.case.input_bounds, Config.defaults("baseline"),
                      np.random.default_rng(0))
    hitch_c = learner.w_hitch * task.case.input_bounds[0]
    goal_c = learner.w_goal * task.case.input_bounds[1]
    u = rule(hitch_c[:, None], goal_c[None, :])
    # The rule's boundary h = -g runs through centres of symmetric grids
    # (case 1 at 4 x 4: h = 22.5, g = -22.5); such a tie steers toward the goal.
    # It is an exact tie because the centres are exactly antisymmetric. The
    # spec gives no rule for sign(0); the learner's own (output >= 0 steers
    # +45 deg) does far worse on case 1 at 4 x 4 and 6 x 6 (the test below),
    # so the spec's ~100% cannot have meant it.
    if ties_to_goal:
        u = np.where(u == 0.0, np.sign(goal_c)[None, :] + 0.0 * u, u)
    learner.v[:] = np.where(u >= 0, 1.0, -1.0).ravel()
    learner.learning = False
    rig = KinematicRig(task)
    rng = np.random.default_rng(11)
    wins = [run_trial(rig, learner, task, task.sample_initial(rng)).outcome is Outcome.SUCCESS
            for _ in range(trials)]
    return float(np.mean(wins))


@pytest.mark.parametrize("case,size,low,high", [
    (1, 4, 0.97, 1.0), (1, 6, 0.97, 1.0), (1, 8, 0.97, 1.0), (2, 4, 0.97, 1.0), (2, 6, 0.97, 1.0), (2, 8, 0.97, 1.0),
    (1, 3, 0.80, 0.95), (2, 3, 0.0, 0.05), (1, 2, 0.0, 0.12), (2, 2, 0.0, 0.12),
])
def test_rule_read_off_a_grid(case, size, low, high):
    """The spec: ~100% at 4, 6 and 8; ~88% (case 1) and ~1% (case 2) at 3;
    ~5% and ~1% at 2."""
    assert low <= grid_rate(case, size) <= high


@pytest.mark.parametrize("size,high", [(4, 0.2), (6, 0.9)])
def test_the_rule_read_off_a_grid_needs_its_ties_steered_toward_the_goal(size, high):
    """Without the tie-break the case-1 grids whose centres lie on the rule's
    boundary fall short of the spec's ~100% (4.0% and 78.0%: docs/results.md)."""
    assert grid_rate(1, size, ties_to_goal=False) <= high
