"""The MuJoCo rig: the physics truck and trailer behind the robot interface.

A drop-in for :class:`sim.kinematic.KinematicRig` (see ``icarl.robot`` for the
contract): the same :class:`icarl.task.Task` places it (``reset``), steers it
(``step``: one control period, ``control_period / timestep`` physics steps)
and judges it, from ground truth, as a goal detector and hitch limit switch
would. The learner's readings pass through the seeded noise model
(``sim.sensor_noise``); with the noise disabled they are the ground truth.

**Physics failure.** A divergence (NaN state, or any MuJoCo warning such as
bad accelerations or a full contact buffer, which MuJoCo answers by silently
resetting the state) ends the trial as :attr:`Outcome.ABORTED` with a message
naming it; it is never judged, so it can never count as a success.
"""

from __future__ import annotations

from sim.headless import require_mujoco

require_mujoco()  # before mujoco and dm_control: MUJOCO_GL=egl unless set

import math

import numpy as np

from dm_control.rl import control

from icarl.robot import InitialConditions, Observation, Outcome, Pose, Rig, step_refused
from icarl.task import Task
from sim.mujoco_config import MujocoConfig
from sim.sensor_noise import SensorNoise
from sim.truck_physics import TruckPhysics


class MujocoRig(Rig):
    """The MuJoCo truck and trailer (``models/truck_trailer.xml``)."""

    def __init__(self, task: Task, config: MujocoConfig | None = None, seed: int | None = None) -> None:
        """``seed``: the run's, mixed into the sensor noise's seed
        (:class:`sim.sensor_noise.SensorNoise`); ``None``: that alone."""
        self.task = task
        self.config = config or MujocoConfig()
        self.physics = TruckPhysics.for_task(self.config, task.config.speed, task.steering_angle,
                                             task.config.start_distance, task.config.control_period)
        self.substeps = round(task.config.control_period / self.physics.timestep())  # whole: for_task checked
        self.noise = SensorNoise(self.config.noise, seed)
        self._camera = None
        self._closed = False
        self._placed = False  # until the first reset()
        self._steps = 0
        self._outcome = Outcome.ABORTED  # no trial yet: stepping is an error

    def random_state(self) -> dict:
        return self.noise.rng.bit_generator.state

    def set_random_state(self, state: dict) -> None:
        self.noise.rng.bit_generator.state = state

    def reset(self, initial: InitialConditions) -> Observation:
        self._check_open()
        self._placed = True
        self.noise.reset()
        self._steps = 0
        try:
            self.physics.place(initial, self.task.config.start_distance, self.config.settle_time,
                               self.task.config.speed)
        except control.PhysicsError as err:
            return self._abort(f"MuJoCo physics diverged while the rig settled at reset: {err}".strip())
        return self._observe()

    def step(self, steering_angle: float) -> Observation:
        self._check_open()
        if self._outcome.ended:
            raise step_refused(self._placed)
        self._steps += 1
        if not math.isfinite(steering_angle):
            return self._abort(f"steering angle is not finite: {steering_angle}")
        self.physics.set_steering(steering_angle)
        try:
            self.physics.step(self.substeps)
        except control.PhysicsError as err:
            return self._abort(f"MuJoCo physics diverged at step {self._steps}: {err}".strip())
        return self._observe()

    def _abort(self, message: str) -> Observation:
        self._outcome = Outcome.ABORTED
        return Observation(math.nan, math.nan, self._steps, Outcome.ABORTED, message)

    def _observe(self) -> Observation:
        hitch = self.physics.hitch_angle()
        pose = self.physics.pose()
        goal = pose.goal_angle
        self._outcome = self.task.judge(hitch, goal, pose.goal_distance, self._steps)
        hitch_read, goal_read = self.noise.read(hitch, goal)
        return Observation(hitch_read, goal_read, self._steps, self._outcome)

    def pose(self) -> Pose:
        self._check_open()
        return self.physics.pose()

    def render_frame(self, width: int, height: int) -> np.ndarray:
        """The ``top`` camera's view now (or, after :meth:`aim`, the view from
        straight above the rectangle aimed at), RGB uint8 (height, width, 3):
        the frames of ``icarl render`` on this rig."""
        return self._top_camera().frame(width, height)

    def aim(self, centre: tuple[float, float], half: tuple[float, float]) -> None:
        """Film the ground rectangle ``centre`` +- ``half`` (inches) from
        straight above: ``icarl render`` frames each episode's start and goal."""
        self._top_camera().aim(centre, half)

    def _top_camera(self):
        self._check_open()
        if self._camera is None:
            from sim.render import Camera

            self.physics.show_goal_radius(self.task.config.goal_radius)
            self._camera = Camera(self.physics, "top")
        return self._camera

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._camera is not None:
            self._camera.close()
            self._camera = None
        self.physics.free()

    def _check_open(self) -> None:
        if self._closed:  # (its physics is freed: MuJoCo's data is gone)
            raise RuntimeError("the MuJoCo rig is closed")
