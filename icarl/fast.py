"""The compiled fast path: whole runs on the kinematic rig in one loop.

It calls the same kernels as the step-by-step interface path
(``sim.kinematics`` for the rig, ``icarl.task.judge`` and
``icarl.task.bang_bang`` for the task, ``icarl.learner.act``/``learn`` for
the learner), so for the same seed and config the per-trial outcomes are
identical (``tests/test_fast.py``).
"""

from __future__ import annotations

import numpy as np
from sim.jit import step_kernel

from icarl.config import check
from icarl.learner import Learner, Params, act, learn
from icarl.task import Task, bang_bang, judge
from sim import kinematics
from sim.kinematic import KinematicConfig

_RUNNING = 0
_SUCCESS = 1


@step_kernel
def bang_bang_maps(
    values: np.ndarray, substeps: int
) -> tuple[tuple[float, float, float, float, float, float, float, float],
           tuple[float, float, float, float, float, float, float, float]]:
    """Bang-bang steering takes two values, so a run's rig has two fixed
    maps per period (``kinematics.steering_geometry``): steering left
    (+angle) and right, for the ``values`` of :func:`task_values`."""
    speed, period, steering_angle = values[4], values[5], values[6]
    wheelbase, trailer_length = values[7], values[8]
    return (kinematics.steering_geometry(steering_angle, speed, period, wheelbase, trailer_length, substeps),
            kinematics.steering_geometry(-steering_angle, speed, period, wheelbase, trailer_length, substeps))


@step_kernel
def run_trials(
    state: np.ndarray,
    p: Params,
    w_hitch: np.ndarray,
    w_goal: np.ndarray,
    w_grid: np.ndarray,
    v: np.ndarray,
    e: np.ndarray,
    e_time: np.ndarray,
    log: np.ndarray,
    cells: np.ndarray,
    counts: np.ndarray,
    powers: np.ndarray,
    first_trial: int,
    initials: np.ndarray,
    values: np.ndarray,
    max_steps: int,
    substeps: int,
    outcomes: np.ndarray,
    lengths: np.ndarray,
) -> None:
    """Run ``len(initials)`` trials; write each outcome code and length.
    ``values`` are the task's and rig's (:func:`task_values`); ``state`` is
    the rig's state vector (scratch). Compiled without numba's
    reference counting, like every kernel it calls, so that ``act`` inlines
    into this loop with no per-step bookkeeping."""
    goal_radius, hitch_limit, goal_limit = values[0], values[1], values[2]
    start_distance = values[3]
    steering_angle, trailer_length = values[6], values[8]
    left, right = bang_bang_maps(values, substeps)
    for k in range(initials.shape[0]):
        goal_x, goal_y = kinematics.place(
            state, initials[k, 0], initials[k, 1], start_distance, trailer_length
        )
        steps = 0
        while True:
            hitch, goal, distance = kinematics.sense(state, goal_x, goal_y, trailer_length)
            outcome = judge(hitch, goal, distance, steps, goal_radius, hitch_limit, goal_limit, max_steps)
            if outcome != _RUNNING:
                break
            output, _ = act(p, w_hitch, w_goal, w_grid, v, e, e_time, log, cells, counts, powers, steps, hitch, goal)
            geometry = left if bang_bang(output, steering_angle) > 0.0 else right
            kinematics.advance(state, geometry, substeps)
            steps += 1
        learn(p, w_hitch, w_goal, w_grid, v, e, e_time, log, cells, counts, powers, steps, outcome == _SUCCESS,
              first_trial + k)
        outcomes[k] = outcome
        lengths[k] = steps


def task_values(task: Task, kinematic: KinematicConfig) -> np.ndarray:
    """The task's and the rig's numbers as :func:`run_trials` takes them."""
    tc, kc = task.config, kinematic
    return np.array([
        tc.goal_radius, task.hitch_limit, task.goal_limit, tc.start_distance, tc.speed,
        tc.control_period, task.steering_angle, kc.wheelbase, kc.trailer_length,
    ])


def run_fast(
    learner: Learner,
    task: Task,
    initials: np.ndarray,
    kinematic: KinematicConfig | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Train ``learner`` in place on the kinematic rig over the trials whose
    initial (hitch, goal) angles are the rows of ``initials``. Returns the
    outcome codes (``Outcome``) and lengths per trial. The learner must be
    between trials and learning: every trial here ends with an update."""
    if not learner.learning or learner.t != 0:
        raise ValueError("run_fast needs a learner between trials (t = 0) that is learning")
    kc = kinematic or KinematicConfig()
    check(kc, "kinematic.")
    initials = np.ascontiguousarray(initials, dtype=np.float64)
    if initials.ndim != 2 or initials.shape[1] != 2:
        raise ValueError(f"initials must hold one (hitch, goal) row per trial, shape (n, 2), "
                         f"not shape {initials.shape}")
    if not np.isfinite(initials).all():
        raise ValueError("initials must be finite angles (radians)")
    tc = task.config
    learner.check_cache()
    n = initials.shape[0]
    outcomes = np.zeros(n, dtype=np.int64)
    lengths = np.zeros(n, dtype=np.int64)
    run_trials(
        np.zeros(kinematics.STATE_SIZE), learner.params, *learner.kernel_arrays(), learner.trial,
        initials, task_values(task, kc), tc.max_steps, kc.substeps,
        outcomes, lengths,
    )
    learner.trial += n
    learner.after_learning()
    return outcomes, lengths
