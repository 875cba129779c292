"""The common robot interface: the one contract every rig implements.

A rig is a truck (wheelbase ``L0``) backing a one-axle trailer (hitch-to-axle
length ``L1``) toward a point goal. The kinematic rig (``sim.kinematic``), the
MuJoCo rig and the serial hardware rig all implement :class:`Rig`, and the
trial loop (``icarl.trial``) closes the loop through it whatever the rig.

**Units.** Lengths in inches, angles in radians, time in seconds, in every
value that crosses this interface.

**What the learner sees.** Only the two readings of an :class:`Observation`,
``hitch_angle`` and ``goal_angle``, each step; and, when a trial ends, the
outcome signal (success or failure). Readings may carry sensor noise.

* ``hitch_angle`` h = wrap(th0 - th1): truck heading less trailer heading.
* ``goal_angle`` g: the signed angle from the trailer's backward direction
  (th1 + pi) to the direction from the trailer reference point (the trailer
  axle midpoint) to the goal.

Both are wrapped to (-pi, pi].

**Ground truth.** :meth:`Rig.pose` reports the true :class:`Pose` (truck,
trailer, goal) for logging and fidelity checks. The learner never reads it.

**Episode rules.** The rig is built for one :class:`icarl.task.Task`, which
holds the case rules (initial ranges, failure bounds, step cap, goal radius).
The rig judges each observation from ground truth with
:meth:`icarl.task.Task.judge`, as a real robot's goal detector and hitch limit
switch would, and reports the result as ``Observation.outcome``:

* :attr:`Outcome.SUCCESS`: trailer reference point within the goal radius.
* :attr:`Outcome.FAILURE`: a failure bound was crossed or the step cap hit.
* :attr:`Outcome.ABORTED`: the trial could not be completed (physics
  divergence, a lost serial link). Neither success nor failure; the learner
  must not be updated from it. ``Observation.message`` says why.
* :attr:`Outcome.RUNNING`: none of these; the learner acts.

**Start.** :meth:`Rig.reset` places the rig for one trial from
:class:`InitialConditions`: the trailer reference point at the task's start
distance from the goal, with the drawn hitch and goal angles, and returns the
first observation (step 0).

**Step.** :meth:`Rig.step` applies one steering angle (radians, positive
turns the truck's heading counter-clockwise when driving forward) for one
control period at the task's constant speed, and returns the next observation.
An angle beyond the rig's steering range (the task's +-steering angle on
the kinematic rig, the servo's on the MuJoCo rig) is clipped to it; one
that is not finite aborts the trial. Calling ``step`` after the trial has
ended, or before the first ``reset``, is an error.

**Observations a rig of your own makes.** ``Observation.outcome`` may be
given as the integer code (it is stored as the :class:`Outcome`). The
learner refuses a reading that is not a finite number (``ValueError``), and
the trial loop then drops the trial, as it drops any trial whose rig
raises: report a reading the rig cannot make as an aborted trial.

**A lost rig.** A rig that cannot go on (a serial link lost, a robot that no
longer answers) raises :class:`RigDisconnected`; the run is saved to resume.
After a run's last trial, if trials just before it were aborted,
:meth:`Rig.confirm_alive` lets the rig say whether that was an outage.
"""

from __future__ import annotations

import abc
import enum
import math
from dataclasses import dataclass
from typing import NamedTuple

from sim.kinematics import wrap


class Outcome(enum.IntEnum):
    """How a trial stands after an observation. The integer codes are shared
    with the compiled kernels (``icarl.task.judge``) and the serial protocol."""

    RUNNING = 0
    SUCCESS = 1
    FAILURE = 2
    ABORTED = 3

    @property
    def ended(self) -> bool:
        return self is not Outcome.RUNNING


@dataclass(frozen=True)
class InitialConditions:
    """The drawn start of one trial: hitch and goal angle, radians."""

    hitch_angle: float
    goal_angle: float


@dataclass(frozen=True)
class Observation:
    """What the rig reports after reset and after each step."""

    hitch_angle: float
    goal_angle: float
    step: int
    outcome: Outcome = Outcome.RUNNING
    message: str = ""

    def __post_init__(self) -> None:
        # A rig may give the integer code (a protocol's decoder would): the
        # trial loop compares members, and code 1 is not Outcome.SUCCESS.
        if type(self.outcome) is not Outcome:
            object.__setattr__(self, "outcome", Outcome(self.outcome))


class Pose(NamedTuple):
    """Ground truth: truck rear-axle midpoint (= hitch point) and heading,
    trailer heading and reference point, goal; inches and radians. A named
    tuple, so that a pose is already a row of a pose array (its fields are
    the columns): recordings take one every step."""

    truck_x: float
    truck_y: float
    truck_heading: float
    trailer_heading: float
    trailer_x: float
    trailer_y: float
    goal_x: float
    goal_y: float

    @property
    def hitch_angle(self) -> float:
        return wrap_angle(self.truck_heading - self.trailer_heading)

    @property
    def goal_angle(self) -> float:
        bearing = math.atan2(self.goal_y - self.trailer_y, self.goal_x - self.trailer_x)
        return wrap_angle(bearing - self.trailer_heading - math.pi)

    @property
    def goal_distance(self) -> float:
        return math.hypot(self.goal_x - self.trailer_x, self.goal_y - self.trailer_y)


def wrap_angle(angle: float) -> float:
    """Wrap an angle to (-pi, pi] (``sim.kinematics.wrap``, from Python)."""
    return float(wrap(angle))


def step_refused(placed: bool) -> RuntimeError:
    """The error of a :meth:`Rig.step` the contract refuses: after the trial
    ended, or (``placed`` false) before the rig's first reset."""
    return RuntimeError("step() after the trial ended; call reset() first" if placed
                        else "step() before the first reset(); call reset() first")


class RigDisconnected(Exception):
    """The rig cannot go on (a serial link lost, a robot that no longer
    answers). Unlike an aborted trial this ends the run: the trainer saves the
    learner and the finished trials so that the same command resumes it.
    ``replay``: the trials aborted just before it were the outage that lost
    the rig, and are run again on resume; ``False`` keeps them as aborted
    trials of the run (starts a robot could not place)."""

    def __init__(self, message: str, *, replay: bool = True) -> None:
        super().__init__(message)
        self.replay = replay


class Rig(abc.ABC):
    """A truck-and-trailer rig; see the module docstring for the contract."""

    @abc.abstractmethod
    def reset(self, initial: InitialConditions) -> Observation:
        """Place the rig for a new trial and return the step-0 observation."""

    @abc.abstractmethod
    def step(self, steering_angle: float) -> Observation:
        """Steer for one control period and return the next observation."""

    @abc.abstractmethod
    def pose(self) -> Pose:
        """The current ground-truth pose."""

    def random_state(self) -> dict | None:
        """The state of the rig's own random generator (sensor noise), which
        runs on from trial to trial; a checkpoint keeps it so that a resumed
        run draws the same noise. ``None``: the rig has none."""
        return None

    def set_random_state(self, state: dict) -> None:
        """Put back a state from :meth:`random_state`."""
        raise ValueError(f"{type(self).__name__} has no random generator")

    def confirm_alive(self) -> None:
        """Called after a run's last trial when the trials just before it were
        aborted: raise :class:`RigDisconnected` if the rig is lost, so that
        those trials are the outage, undone and run again on resume, as they
        are when the rig is lost mid-run. A rig that cannot be lost does
        nothing."""

    def close(self) -> None:
        """Release whatever the rig holds (a port, a physics context)."""

    def __enter__(self) -> "Rig":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
