"""The task: backing the trailer to a point goal, in the spec's two cases.

The task is separate from any rig: the same :class:`Task` runs on the
kinematic rig, the MuJoCo rig and the serial rig.

**Start.** Each trial draws the initial hitch and goal angles uniformly from
the case's ranges (:meth:`Task.sample_initial`); the rig places the trailer
reference point ``start_distance`` (72 in) from the goal.

**Each time step.** Observe; if success or failure holds the trial ends with
that signal; otherwise the learner acts and the rig moves one control period
(``control_period`` 0.05 s at ``speed`` -5 in/s, backing).

**Action.** Bang-bang: a learner output >= 0 steers +``steering_angle_deg``,
below 0 steers -``steering_angle_deg`` (:meth:`Task.steering`).

**Termination** (:func:`judge`, checked in this order):

* success: the trailer reference point is within ``goal_radius`` (3 in);
* failure: |hitch angle| > the case's hitch limit (90 deg);
* failure: |goal angle| > the case's goal limit (case 1: 90 deg; case 2: none);
* failure: ``max_steps`` (1000) steps taken without success.

========  ===============  ==============  ===========  ===========
case      initial hitch    initial goal    hitch limit  goal limit
========  ===============  ==============  ===========  ===========
1         +-15 deg         +-45 deg        90 deg       90 deg
2         +-65 deg         +-180 deg       90 deg       none
========  ===============  ==============  ===========  ===========
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from sim.jit import step_kernel

from icarl.robot import InitialConditions, Outcome

_RUNNING = int(Outcome.RUNNING)
_SUCCESS = int(Outcome.SUCCESS)
_FAILURE = int(Outcome.FAILURE)


@dataclass(frozen=True)
class Case:
    """One of the spec's simulation cases. Angles in degrees; a goal limit of
    ``None`` means the goal angle is unbounded (it wraps)."""

    number: int
    hitch_range_deg: float
    goal_range_deg: float
    hitch_limit_deg: float
    goal_limit_deg: float | None

    @property
    def input_bounds(self) -> tuple[float, float]:
        """The range (radians) of each learner input, which the learners
        scale their inputs by: +-(hitch limit, goal limit), beyond which a
        trial fails; without a goal limit (case 2) the goal angle's is 180
        deg, where it wraps, not where a trial fails."""
        goal = self.goal_limit_deg if self.goal_limit_deg is not None else 180.0
        return math.radians(self.hitch_limit_deg), math.radians(goal)


CASES: dict[int, Case] = {
    1: Case(1, hitch_range_deg=15.0, goal_range_deg=45.0, hitch_limit_deg=90.0, goal_limit_deg=90.0),
    2: Case(2, hitch_range_deg=65.0, goal_range_deg=180.0, hitch_limit_deg=90.0, goal_limit_deg=None),
}


@dataclass
class TaskConfig:
    """Task parameters the paper leaves open (spec section 1, **[ours]**)."""

    goal_radius: float = 3.0
    """Success radius around the goal point, inches."""
    start_distance: float = 72.0
    """Trailer reference point to goal at the start of a trial, inches."""
    max_steps: int = 1000
    """Step cap: a trial that has not succeeded after this many steps fails."""
    speed: float = -5.0
    """Signed speed of the truck, in/s; negative backs up."""
    control_period: float = 0.05
    """One time step, seconds."""
    steering_angle_deg: float = 45.0
    """Bang-bang steering magnitude, degrees."""


@step_kernel
def judge(
    hitch_angle: float,
    goal_angle: float,
    goal_distance: float,
    steps: int,
    goal_radius: float,
    hitch_limit: float,
    goal_limit: float,
    max_steps: int,
) -> int:
    """The termination rule; returns an :class:`Outcome` code. A reading
    that is NaN is out of its range, so the trial fails rather than runs
    on blind to the step cap (the rigs stop first on NaN from physics)."""
    if goal_distance <= goal_radius:
        return _SUCCESS
    if not (abs(hitch_angle) <= hitch_limit and abs(goal_angle) <= goal_limit):
        return _FAILURE
    if steps >= max_steps:
        return _FAILURE
    return _RUNNING


@step_kernel
def bang_bang(output: float, steering_angle: float) -> float:
    """Threshold a learner output at zero: >= 0 steers +angle, < 0 steers -angle."""
    return steering_angle if output >= 0.0 else -steering_angle


@dataclass(frozen=True)
class Task:
    """A case plus the task parameters: everything a rig needs to run trials."""

    case: Case
    config: TaskConfig = field(default_factory=TaskConfig)

    @classmethod
    def for_case(cls, number: int, config: TaskConfig | None = None) -> "Task":
        if number not in CASES:
            raise ValueError(f"unknown case {number!r}: choose 1 or 2")
        return cls(CASES[number], config or TaskConfig())

    @property
    def hitch_limit(self) -> float:
        return math.radians(self.case.hitch_limit_deg)

    @property
    def goal_limit(self) -> float:
        if self.case.goal_limit_deg is None:
            return math.inf
        return math.radians(self.case.goal_limit_deg)

    @property
    def steering_angle(self) -> float:
        return math.radians(self.config.steering_angle_deg)

    def sample_initial(self, rng: np.random.Generator) -> InitialConditions:
        """Draw one trial's initial hitch and goal angles, uniformly."""
        hitch = math.radians(self.case.hitch_range_deg)
        goal = math.radians(self.case.goal_range_deg)
        return InitialConditions(
            hitch_angle=float(rng.uniform(-hitch, hitch)),
            goal_angle=float(rng.uniform(-goal, goal)),
        )

    def sample_initials(self, rng: np.random.Generator, trials: int) -> np.ndarray:
        """``trials`` draws of :meth:`sample_initial`, as a (trials, 2) array."""
        out = np.empty((trials, 2))
        for k in range(trials):
            initial = self.sample_initial(rng)
            out[k] = initial.hitch_angle, initial.goal_angle
        return out

    def judge(self, hitch_angle: float, goal_angle: float, goal_distance: float, steps: int) -> Outcome:
        """Judge one ground-truth observation (see :func:`judge`)."""
        return Outcome(
            judge(
                hitch_angle,
                goal_angle,
                goal_distance,
                steps,
                self.config.goal_radius,
                self.hitch_limit,
                self.goal_limit,
                self.config.max_steps,
            )
        )

    def steering(self, output: float) -> float:
        """The steering angle (radians) for a learner output."""
        return float(bang_bang(output, self.steering_angle))
