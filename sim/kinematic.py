"""The kinematic rig: spec section 1's equations behind the robot interface.

Dynamics: ``sim.kinematics`` (exact per control period). Readings are the
true hitch and goal angles (no noise). Start, action and termination follow
the :class:`icarl.task.Task` the rig is built for; see ``icarl.robot`` for the
contract.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from icarl.robot import InitialConditions, Observation, Outcome, Pose, Rig, step_refused
from icarl.task import Task
from sim import kinematics


@dataclass
class KinematicConfig:
    """Geometry and integration of the kinematic rig (inches)."""

    wheelbase: float = 7.0
    """L0: truck front axle to rear axle."""
    trailer_length: float = 11.0
    """L1: hitch (on the truck's rear axle) to trailer axle."""
    substeps: int = 1
    """Sub-periods per control period. The integration is exact per
    sub-period (see ``sim.kinematics``), so this changes only the rounding."""


class KinematicRig(Rig):
    """Noise-free kinematic truck and trailer. See ``icarl.robot``."""

    def __init__(self, task: Task, config: KinematicConfig | None = None) -> None:
        self.task = task
        from icarl.config import check  # (icarl.config imports this module)

        self.config = config or KinematicConfig()
        check(self.config, "kinematic.")  # as a config file's would be: ConfigError naming the key
        self.state = np.zeros(kinematics.STATE_SIZE)
        self.goal: tuple[float, float] | None = None  # until the first reset()
        self._steering_limit = task.steering_angle
        self._steps = 0
        self._outcome = Outcome.ABORTED  # no trial yet: stepping is an error

    def reset(self, initial: InitialConditions) -> Observation:
        self.goal = kinematics.place(
            self.state,
            initial.hitch_angle,
            initial.goal_angle,
            self.task.config.start_distance,
            self.config.trailer_length,
        )
        self._steps = 0
        return self._observe()

    def step(self, steering_angle: float) -> Observation:
        """One control period at ``steering_angle`` (radians), clipped to the
        task's +-steering angle as the MuJoCo rig's servo clips it; one that
        is not finite aborts the trial, as on the MuJoCo rig."""
        if self._outcome.ended:
            raise step_refused(self.goal is not None)
        self._steps += 1
        limit = self._steering_limit
        if not -limit <= steering_angle <= limit:  # (NaN fails it too) the learner's +-limit never do
            if not math.isfinite(steering_angle):
                self._outcome = Outcome.ABORTED
                return Observation(math.nan, math.nan, self._steps, Outcome.ABORTED,
                                   f"steering angle is not finite: {steering_angle}")
            steering_angle = limit if steering_angle > 0 else -limit
        tc, kc = self.task.config, self.config
        kinematics.drive(
            self.state, float(steering_angle), tc.speed, tc.control_period,
            kc.wheelbase, kc.trailer_length, kc.substeps,
        )
        return self._observe()

    def _observe(self) -> Observation:
        hitch, goal, distance = kinematics.sense(
            self.state, self.goal[0], self.goal[1], self.config.trailer_length
        )
        self._outcome = self.task.judge(hitch, goal, distance, self._steps)
        return Observation(hitch, goal, self._steps, self._outcome)

    def pose(self) -> Pose:
        if self.goal is None:
            raise RuntimeError("pose() before the first reset(): the rig is not placed yet")
        return Pose(*kinematics.pose(self.state, self.config.trailer_length), *self.goal)
