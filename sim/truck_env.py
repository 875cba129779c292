"""Truck-and-trailer backing as a dm_control environment (suite style).

A ``dm_control.rl.control.Environment`` over :class:`Physics` (the named
accessors of ``sim.truck_physics``) with the :class:`Backing` task, which
holds the episode rules of an :class:`icarl.task.Task`:

**Observation.** ``hitch_angle`` and ``goal_angle`` (radians, shape (1,)),
through the seeded noise model if one is given (default: ground truth).

**Action.** One steering angle, bounded to the servo's +-45 deg, radians.

**Reward.** +1 on the step that ends in success, -1 on the step that ends in
failure, 0 otherwise.

**Start.** Each episode draws initial hitch and goal angles from the case's
ranges (:meth:`icarl.task.Task.sample_initial`, fed from the task's
``random``) and places the rig as the kinematic rig does.

**Termination.** The case rules (:meth:`icarl.task.Task.judge`, from ground
truth): success, a failure bound, or the step cap; the discount is then 0.
No extra time limit unless ``environment_kwargs`` set one (:func:`backing`),
so the step cap ends an episode as the failure it is. A step whose physics
diverges raises ``dm_control.rl.control.PhysicsError``, and so does every
step after it until ``reset()``.

Example::

    env = sim.truck_env.backing(case=1, random=0)
    timestep = env.reset()
    while not timestep.last():
        timestep = env.step([0.785])
"""

from __future__ import annotations

from sim.headless import require_mujoco

require_mujoco()  # before mujoco and dm_control: MUJOCO_GL=egl unless set

import collections
import math
import numbers

import dm_env
import numpy as np
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from icarl.robot import Outcome
from icarl.task import Task
from sim.mujoco_config import MujocoConfig, NoiseConfig
from sim.sensor_noise import SensorNoise
from sim.truck_physics import TruckPhysics, packaged_model


def get_model_and_assets() -> tuple[str, dict]:
    """The model XML string and its assets (none), as in the dm_control suite."""
    return packaged_model().read_text(), {}


class Physics(TruckPhysics):
    """Physics with the accessors the task reads (see ``sim.truck_physics``)."""


class Backing(base.Task):
    """Back the trailer's reference point into the goal radius."""

    def __init__(self, task: Task, noise: NoiseConfig | None = None, settle_time: float = 0.1,
                 random: int | np.random.RandomState | None = None) -> None:
        super().__init__(random=random)
        self.task = task
        self.noise = SensorNoise(noise or NoiseConfig(enabled=False))
        self.settle_time = settle_time
        self.steps = 0
        self.outcome = Outcome.RUNNING
        self._reading = (0.0, 0.0)  # until the first episode (spec inference reads it)
        self._stepping = False  # between before_step and after_step

    def initialize_episode(self, physics: Physics) -> None:
        draws = np.random.default_rng(self.random.randint(2**32, dtype=np.uint64))
        physics.place(self.task.sample_initial(draws), self.task.config.start_distance, self.settle_time,
                      self.task.config.speed)
        self.noise.reset()
        self.steps = 0
        self._stepping = False
        self._judge(physics)
        # base.Task.initialize_episode would call our after_step, counting a
        # step and reading the noise twice; run only the base's own part.
        base.Task.after_step(self, physics)

    @property
    def visualize_reward(self) -> bool:
        return False

    @visualize_reward.setter
    def visualize_reward(self, value: bool) -> None:
        # dm_control recolours the suite's self/effector/target materials,
        # which this model does not have: reset() would die on a KeyError.
        if not isinstance(value, bool):
            raise ValueError(f"Expected a boolean, got {type(value)}.")  # (as dm_control's own setter says)
        if value:
            raise ValueError("visualize_reward is not supported: the truck model has none of the suite's "
                             "self, effector and target materials")

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        limit = physics.steering_limit
        return specs.BoundedArray((1,), np.float64, -limit, limit, name="steering")

    def before_step(self, action: np.ndarray, physics: Physics) -> None:
        if self._stepping:
            # The last step raised PhysicsError between here and after_step:
            # MuJoCo has reset the data to the model's rest pose, with no
            # drive, and stepping on would end the episode as a failure the
            # truck never had.
            raise control.PhysicsError("the physics diverged at the last step: call reset() "
                                       "to start a new episode")
        given = np.asarray(action)
        if given.dtype.kind not in "iuf":  # None became NaN, "0.1" a number, and True 1 rad
            raise ValueError(f"steering action must be a number (shape (1,)), got {action!r}")
        action = given.astype(np.float64)
        if action.size != 1:  # (dm_control's set_control would refuse it too)
            raise ValueError(f"steering action must hold one value (shape (1,)), got shape {action.shape}")
        steering = float(action.reshape(-1)[0])
        if not math.isfinite(steering):
            raise ValueError(f"steering action is not finite: {steering}")
        physics.set_steering(steering)
        self._stepping = True

    def after_step(self, physics: Physics) -> None:
        self._stepping = False
        self.steps += 1
        self._judge(physics)
        super().after_step(physics)

    def _judge(self, physics: Physics) -> None:
        pose = physics.pose()
        self._truth = physics.hitch_angle(), pose.goal_angle
        self.outcome = self.task.judge(self._truth[0], self._truth[1], pose.goal_distance, self.steps)
        self._reading = self.noise.read(*self._truth)

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        hitch, goal = self._reading
        return collections.OrderedDict(hitch_angle=np.array([hitch]), goal_angle=np.array([goal]))

    def get_reward(self, physics: Physics) -> float:
        return {Outcome.SUCCESS: 1.0, Outcome.FAILURE: -1.0}.get(self.outcome, 0.0)

    def get_termination(self, physics: Physics) -> float | None:
        return 0.0 if self.outcome.ended else None


class Environment(control.Environment):
    """dm_control's environment, but an outcome on the step that reaches a
    ``time_limit`` keeps the discount 0 of a terminal step: dm_control's own
    rule gives any step at the limit discount 1, which would report a
    failure or a success as a truncation to bootstrap from."""

    def step(self, action) -> dm_env.TimeStep:
        timestep = super().step(action)
        if timestep.last() and self.task.outcome.ended and timestep.discount != 0.0:
            timestep = timestep._replace(discount=0.0)
        return timestep


def backing(case: int | None = None, config: MujocoConfig | None = None, task: Task | None = None,
            random: int | np.random.RandomState | None = None,
            environment_kwargs: dict | None = None) -> control.Environment:
    """The backing environment for ``case`` (default 1), or a given
    :class:`Task` (a ``case`` given with it must be the task's).

    ``config`` defaults to the MuJoCo defaults with the sensor noise off
    (ground-truth observations); a ``MujocoConfig`` given has its own
    ``noise``, which is on by default.

    ``environment_kwargs`` go to ``control.Environment``: a ``time_limit``
    (seconds) there adds dm_control's truncation, which ends an episode
    with discount 1, to the task's own step cap (an outcome on the limit's
    step still ends with discount 0: :class:`Environment`); it must be
    positive (``math.inf``, the default, sets none). The control period is the
    task's (``TaskConfig.control_period``), so they may not set
    ``control_timestep`` or ``n_sub_steps``."""
    if task is not None and case is not None and case != task.case.number:
        raise ValueError(f"case {case} was given with a task of case {task.case.number}: give one of them")
    environment_kwargs = dict(environment_kwargs or {})
    fixed = sorted({"control_timestep", "n_sub_steps"} & environment_kwargs.keys())
    if fixed:
        raise ValueError(f"environment_kwargs may not set {' or '.join(fixed)}: the control period is the "
                         "task's (TaskConfig.control_period)")
    environment_kwargs.setdefault("time_limit", math.inf)
    limit = environment_kwargs["time_limit"]
    # dm_control takes any of these: NaN never truncates, and 0 or less
    # truncates the first step.
    if isinstance(limit, bool) or not isinstance(limit, numbers.Real) or not limit > 0:
        raise ValueError(f"environment_kwargs time_limit must be a positive number of seconds (or math.inf), "
                         f"got {limit!r}")
    config = config or MujocoConfig(noise=NoiseConfig(enabled=False))
    task = task or Task.for_case(1 if case is None else case)
    physics = Physics.for_task(config, task.config.speed, task.steering_angle, task.config.start_distance,
                               task.config.control_period)
    return Environment(
        physics, Backing(task, config.noise, config.settle_time, random=random),
        control_timestep=task.config.control_period, **environment_kwargs)
