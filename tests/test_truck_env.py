"""The dm_control environment: dm_env conformance, the case rules as
termination with +-1 reward, and determinism."""

from __future__ import annotations

import dataclasses
import math
import re
import unittest

import dm_env
import numpy as np
import pytest
from dm_control.rl.control import PhysicsError
from dm_env import test_utils

from icarl.robot import Outcome
from icarl.task import Task
from sim.truck_env import Physics, backing, get_model_and_assets


class BackingConformance(test_utils.EnvironmentTestMixin, unittest.TestCase):
    def make_object_under_test(self):
        return backing(case=1, random=11)

    def make_action_sequence(self):
        # Hard left backing jackknifes within ~2 s: the sequence reaches LAST.
        for _ in range(60):
            yield np.array([math.radians(45)])


def test_specs_name_the_spec_quantities():
    env = backing(random=0)
    assert set(env.observation_spec()) == {"hitch_angle", "goal_angle"}
    spec = env.action_spec()
    assert spec.shape == (1,)
    assert abs(math.degrees(float(np.max(spec.maximum))) - 45.0) < 1e-6
    assert env.control_timestep() == 0.05


def test_failure_ends_with_minus_one_and_success_with_plus_one():
    env = backing(random=5)
    ts = env.reset()
    rewards = []
    while not ts.last():
        ts = env.step([math.radians(45)])
        rewards.append(ts.reward)
    assert ts.reward == -1.0 and ts.discount == 0.0 and set(rewards[:-1]) <= {0.0}
    task = env.task
    assert task.outcome is Outcome.FAILURE and abs(ts.observation["hitch_angle"][0]) > math.radians(90)
    # The spec's fixed rule steer = sign(clip(g, +-0.5) + h) backs into the goal.
    ts = env.reset()
    while not ts.last():
        h, g = ts.observation["hitch_angle"][0], ts.observation["goal_angle"][0]
        ts = env.step([math.radians(45) if np.clip(g, -0.5, 0.5) + h >= 0 else -math.radians(45)])
    assert ts.reward == 1.0 and task.outcome is Outcome.SUCCESS and ts.step_type is dm_env.StepType.LAST


def test_same_seed_same_episode():
    def episode(seed: int) -> list:
        env = backing(random=seed)
        ts, out = env.reset(), []
        for k in range(40):
            out.append(np.concatenate([ts.observation["hitch_angle"], ts.observation["goal_angle"]]))
            ts = env.step([math.radians(45) * (1 if (k // 5) % 2 else -1)])
        return out

    a = episode(3)
    assert np.array_equal(np.array(a), np.array(episode(3)))
    assert not np.array_equal(a[0], episode(4)[0])


def test_suite_style_model_and_physics():
    xml, assets = get_model_and_assets()
    physics = Physics.from_xml_string(xml, assets)
    assert abs(physics.trailer_length() - 11.0) < 1e-9
    assert abs(physics.wheelbase() - 7.0) < 1e-9


def test_episode_runs_to_the_step_cap_and_reads_noise_as_the_rig_does():
    # The environment and MujocoRig share the task's rules and the noise
    # model: an episode capped at 5 steps takes 5 steps, and with the noise on
    # both read the same stream (one draw per observation, none extra at reset).
    from icarl.task import Task, TaskConfig
    from sim.mujoco_config import MujocoConfig
    from sim.mujoco_rig import MujocoRig
    from icarl.robot import InitialConditions

    task = Task.for_case(1, TaskConfig(max_steps=5))
    env = backing(task=task, config=MujocoConfig(), random=2)
    ts = env.reset()
    initial = InitialConditions(env.physics.hitch_angle(), env.physics.pose().goal_angle)
    env_readings = [(ts.observation["hitch_angle"][0], ts.observation["goal_angle"][0])]
    while not ts.last():
        ts = env.step([0.0])
        env_readings.append((ts.observation["hitch_angle"][0], ts.observation["goal_angle"][0]))
    assert env.task.steps == 5 and len(env_readings) == 6 and ts.reward == -1.0

    rig = MujocoRig(task, MujocoConfig())
    obs = rig.reset(initial)
    rig_readings = [(obs.hitch_angle, obs.goal_angle)]
    while not obs.outcome.ended:
        obs = rig.step(0.0)
        rig_readings.append((obs.hitch_angle, obs.goal_angle))
    rig.close()
    assert obs.step == 5 and obs.outcome is Outcome.FAILURE
    np.testing.assert_allclose(env_readings, rig_readings, rtol=0, atol=1e-9)


def test_a_non_finite_action_is_named():
    env = backing(random=0)
    env.reset()
    try:
        env.step([math.nan])
    except ValueError as err:
        assert "steering action is not finite" in str(err)
    else:
        raise AssertionError("a NaN action was accepted")


def test_an_action_that_is_not_a_number_is_named():
    """None was said to be NaN, "0.1" steered, and "x", 1j or a dict gave
    numpy's or Python's own words, or a TypeError."""
    env = backing(random=0)
    env.reset()
    for action in (None, [None], "0.1", ["x"], [1j], {"a": 1}, True, [False]):  # (True steered 1 rad)
        with pytest.raises(ValueError, match=re.escape("steering action must be a number (shape (1,)), got")):
            env.step(action)
    assert not env.step([1]).first() and not env.step(np.array([1], np.int8)).first()  # numbers, any kind


def test_a_case_given_with_a_task_of_another_case_is_refused():
    with pytest.raises(ValueError, match="case 2 was given with a task of case 1"):
        backing(case=2, task=Task.for_case(1))
    assert backing(case=2, random=0).task.task.case.number == 2
    assert backing(case=1, task=Task.for_case(1), random=0).task.task.case.number == 1
    assert backing(task=Task.for_case(2), random=0).task.task.case.number == 2


def test_an_action_that_is_not_one_value_is_refused():
    """Only the first element was read: [1.0, 2.0, 3.0] steered by 1.0, and
    an empty action was a raw IndexError."""
    env = backing(random=0)
    env.reset()
    for action in ([1.0, 2.0, 3.0], [], [[0.1, 0.2]]):
        try:
            env.step(action)
        except ValueError as err:
            assert "steering action must hold one value (shape (1,))" in str(err)
        else:
            raise AssertionError(f"the action {action!r} was accepted")
    assert not env.step([[0.1]]).first() and not env.step(np.array(0.2)).first()  # one value, any shape


def test_the_conformance_sequence_reaches_the_end_of_an_episode():
    """dm_env's mixin only logs when its action sequence never ends an
    episode, so the checks of LAST would stop running unseen."""
    env = BackingConformance().make_object_under_test()
    timestep = env.reset()
    for action in BackingConformance().make_action_sequence():
        timestep = env.step(action)
        if timestep.last():
            break
    assert timestep.last() and timestep.discount == 0.0


def test_visualize_reward_is_refused_as_the_model_has_no_reward_materials():
    """dm_control's suite recolours its self/effector/target materials: with
    the flag set, reset() died on a KeyError ('self_default')."""
    env = backing(random=0)
    env.task.visualize_reward = False
    try:
        env.task.visualize_reward = True
    except ValueError as err:
        assert "visualize_reward is not supported" in str(err)
    else:
        raise AssertionError("visualize_reward = True was accepted")
    for value in (None, 0, "no"):  # not booleans: dm_control's own setter refuses them too
        try:
            env.task.visualize_reward = value
        except ValueError as err:
            assert "Expected a boolean" in str(err)
        else:
            raise AssertionError(f"visualize_reward = {value!r} was accepted")
    assert env.task.visualize_reward is False and env.reset().first()


def test_a_time_limit_from_environment_kwargs_truncates_with_discount_one():
    # Driving straight back neither fails nor succeeds within 0.5 s (10 steps):
    # dm_control's own limit ends the episode, as a truncation.
    env = backing(random=0, environment_kwargs={"time_limit": 0.5, "flat_observation": True})
    ts, steps = env.reset(), 0
    assert ts.observation["observations"].shape == (2,)
    while not ts.last():
        ts = env.step([0.0])
        steps += 1
    assert steps == 10 and ts.discount == 1.0 and ts.reward == 0.0 and not env.task.outcome.ended


def test_an_outcome_on_the_time_limits_step_keeps_discount_zero():
    # dm_control alone gives discount 1 at the limit, outcome or not: the
    # step cap's failure would read as a truncation.
    base_task = Task.for_case(1)
    task = Task(base_task.case, dataclasses.replace(base_task.config, max_steps=5))
    period = task.config.control_period
    env = backing(task=task, random=0, environment_kwargs={"time_limit": 5 * period})
    ts, steps = env.reset(), 0
    while not ts.last():
        ts = env.step([0.0])
        steps += 1
    assert steps == 5 and env.task.outcome is Outcome.FAILURE
    assert ts.reward == -1.0 and ts.discount == 0.0


def test_a_time_limit_that_is_not_a_positive_number_is_refused():
    # dm_control would take each: NaN never truncates, 0 or -1 truncates the
    # first step, and a string fails inside its division.
    for limit in (math.nan, 0, -1.0, "10", True, None):
        try:
            backing(random=0, environment_kwargs={"time_limit": limit})
        except ValueError as err:
            assert "time_limit" in str(err) and repr(limit) in str(err)
        else:
            raise AssertionError(f"time_limit {limit!r} was accepted")
    assert backing(random=0, environment_kwargs={"time_limit": math.inf}).reset().first()


def test_environment_kwargs_may_not_change_the_control_period():
    for key, value in (("control_timestep", 0.01), ("n_sub_steps", 5)):
        try:
            backing(random=0, environment_kwargs={key: value})
        except ValueError as err:
            assert key in str(err) and "control_period" in str(err)
        else:
            raise AssertionError(f"{key} was accepted")


def test_after_a_physics_error_every_step_raises_until_reset():
    """MuJoCo resets diverged data to the model's rest pose with no drive:
    the next step went on from there, and the episode ran to the step cap
    as an ordinary failure."""
    env = backing(random=0)
    first = env.reset()
    env.step([0.0])
    env.physics.data.qvel[:] = 1e12
    with pytest.raises(PhysicsError):
        env.step([0.0])
    for _ in range(2):
        with pytest.raises(PhysicsError, match=r"diverged at the last step: call reset\(\)"):
            env.step([0.0])
    again = backing(random=0)
    again.reset()
    second = env.reset()  # the environment's second episode: the same as another's second
    assert second.first() and not env.step([0.0]).first()
    again_second = again.reset()
    np.testing.assert_array_equal(second.observation["goal_angle"], again_second.observation["goal_angle"])
    assert first.observation["goal_angle"][0] != second.observation["goal_angle"][0]
