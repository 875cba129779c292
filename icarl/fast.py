"""The compiled fast path: whole runs on the kinematic rig in one loop.

It calls the same kernels as the step-by-step interface path
(``sim.kinematics`` for the rig, ``icarl.task.judge`` and
``icarl.task.bang_bang`` for the task, ``icarl.learner.act``/``learn`` for
the learner), so for the same seed and config the per-trial outcomes are
identical (``tests/test_fast.py``). Many runs go in lockstep
(:func:`run_fast_many`): the learners step one after the other, then their
rigs move in one vectorized loop (``sim.kinematics.step_lanes``), which is
what makes the rig's step cheap; a run's numbers are those it has alone.
"""

from __future__ import annotations

from collections.abc import Sequence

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


LANES = 32
"""The most runs moved in lockstep. LLVM runs the rig's loop over lanes
(``sim.kinematics.step_lanes``) four lanes to an AVX2 instruction, but a
loop of few lanes as scalar code (8 lanes stepped little faster than one rig
alone). Whole runs at size 8 were fastest with 32 lanes of 16, 32 and 64
(with 64, the lanes' learners fit the cache less well)."""


@step_kernel
def run_lanes(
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
    first_trials: np.ndarray,
    initials: np.ndarray,
    values: np.ndarray,
    max_steps: int,
    substeps: int,
    outcomes: np.ndarray,
    lengths: np.ndarray,
    lanes: np.ndarray,
    steering: np.ndarray,
    goals: np.ndarray,
    sensed: np.ndarray,
    lane_run: np.ndarray,
    lane_trial: np.ndarray,
    lane_steps: np.ndarray,
) -> None:
    """Run ``initials.shape[1]`` trials of each of ``initials.shape[0]``
    runs; write each outcome code and length to ``outcomes[run, trial]`` and
    ``lengths[run, trial]``. Run r's learner is entry r of each learner array
    (stacked), its first trial's number ``first_trials[r]``, and they share
    one table of the decay's powers, ``powers`` (one set of constants: one
    table, which every lane reads every step, cached once); ``values`` are
    the task's and rig's (:func:`task_values`).

    The runs share ``lanes.shape[1]`` rigs: each lane takes the next run
    when its run is over, and when none is left, the last busy lane moves
    into it, so that the busy lanes are always the first. Every period, each
    busy lane's learner judges, acts or learns and starts the next trial,
    one lane after the other; then ``kinematics.step_lanes`` moves the busy
    lanes' rigs at once. A run meets exactly the kernels, in the order, that
    one run alone would: which lane it has, and the runs beside it, change
    none of its numbers. The other arrays are scratch, one column or entry
    per lane (a lane moved into another is served before the rigs move, so
    its steering is set anew). Compiled without numba's
    reference counting, like every kernel it calls, so that ``act`` inlines
    into this loop with no per-step bookkeeping."""
    goal_radius, hitch_limit, goal_limit = values[0], values[1], values[2]
    start_distance = values[3]
    steering_angle, trailer_length = values[6], values[8]
    left, right = bang_bang_maps(values, substeps)
    runs, trials = initials.shape[0], initials.shape[1]
    busy = min(lanes.shape[1], runs)  # lanes 0..busy-1 hold a run; a lane whose run ends takes the next
    next_run = busy
    for i in range(busy):
        lane_run[i] = i
        lane_trial[i] = -1  # its trial 0 is placed at the first pass
    while busy > 0:
        i = 0
        while i < busy:
            r, k, steps = lane_run[i], lane_trial[i], lane_steps[i]
            if k >= 0:
                hitch, goal = sensed[0, i], sensed[1, i]
                outcome = judge(hitch, goal, sensed[2, i], steps, goal_radius, hitch_limit, goal_limit, max_steps)
                if outcome == _RUNNING:
                    output, _ = act(p, w_hitch[r], w_goal[r], w_grid[r], v[r], e[r], e_time[r], log[r],
                                    cells[r], counts[r], powers, steps, hitch, goal)
                    steering[i] = bang_bang(output, steering_angle)
                    lane_steps[i] = steps + 1
                    i += 1
                    continue
                learn(p, w_hitch[r], w_goal[r], w_grid[r], v[r], e[r], e_time[r], log[r], cells[r],
                      counts[r], powers, steps, outcome == _SUCCESS, first_trials[r] + k)
                outcomes[r, k] = outcome
                lengths[r, k] = steps
            k += 1
            if k == trials:  # the run is over: the lane takes the next run, or the last busy lane's
                if next_run == runs:
                    busy -= 1
                    for row in range(lanes.shape[0]):
                        lanes[row, i] = lanes[row, busy]
                    goals[0, i], goals[1, i] = goals[0, busy], goals[1, busy]
                    sensed[0, i], sensed[1, i], sensed[2, i] = sensed[0, busy], sensed[1, busy], sensed[2, busy]
                    lane_run[i], lane_trial[i], lane_steps[i] = lane_run[busy], lane_trial[busy], lane_steps[busy]
                    continue  # (not yet served this period)
                r, k = next_run, 0
                next_run += 1
                lane_run[i] = r
            entries, goal_x, goal_y = kinematics.placement(
                initials[r, k, 0], initials[r, k, 1], start_distance, trailer_length)
            kinematics.set_lane(lanes, i, entries)
            x, y, _, c0, s0, q1, q2 = entries
            goals[0, i], goals[1, i] = goal_x, goal_y
            sensed[0, i], sensed[1, i], sensed[2, i] = kinematics.readings(
                x, y, c0, s0, q1, q2, goal_x, goal_y, trailer_length)
            lane_trial[i], lane_steps[i] = k, 0
        if busy > 0:
            kinematics.step_lanes(lanes, steering, busy, left, right, substeps, goals, trailer_length, sensed)


def task_values(task: Task, kinematic: KinematicConfig) -> np.ndarray:
    """The task's and the rig's numbers as :func:`run_lanes` takes them."""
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
    initials = _initials(initials, 2, "initials must hold one (hitch, goal) row per trial, shape (n, 2)")
    outcomes, lengths = run_fast_many([learner], task, initials[None], kinematic)
    return outcomes[0], lengths[0]


def run_fast_many(
    learners: Sequence[Learner],
    task: Task,
    initials: np.ndarray,
    kinematic: KinematicConfig | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`run_fast` for many runs at once, their rigs moved in lockstep
    (:func:`run_lanes`, up to :data:`LANES` at a time): learner r trains on
    the trials ``initials[r]`` (shape (runs, trials, 2)). Returns the outcome
    codes and lengths, shape (runs, trials): each run's are those that
    :func:`run_fast` gives it alone. The learners share one system, size and
    config (one set of constants)."""
    initials = _initials(initials, 3, "initials must hold one (hitch, goal) row per trial of each run, "
                                      "shape (runs, n, 2)")
    if initials.shape[0] != len(learners):
        raise ValueError(f"initials hold {initials.shape[0]} runs for {len(learners)} learners")
    if len({id(learner) for learner in learners}) != len(learners):
        raise ValueError("run_fast_many's learners must be distinct: one learner given twice would train twice")
    for learner in learners:
        if not learner.learning or learner.t != 0:
            raise ValueError("run_fast needs a learner between trials (t = 0) that is learning")
        if learner.params != learners[0].params or any(
                mine.shape != first.shape for mine, first in zip(learner.kernel_arrays(), learners[0].kernel_arrays())):
            raise ValueError("run_fast_many's learners must share their system, size, bounds and config")
    kc = kinematic or KinematicConfig()
    check(kc, "kinematic.")
    runs, n = initials.shape[0], initials.shape[1]
    outcomes = np.zeros((runs, n), dtype=np.int64)
    lengths = np.zeros((runs, n), dtype=np.int64)
    if runs == 0 or n == 0:
        return outcomes, lengths
    for learner in learners:
        learner.check_cache()
    if len(learners) == 1:  # (views: the kernel writes the learner's own arrays)
        stacked = [array[None] for array in learners[0].kernel_arrays()[:-1]]
    else:
        stacked = [np.stack(arrays) for arrays in zip(*(learner.kernel_arrays()[:-1] for learner in learners))]
    width = min(LANES, runs)
    run_lanes(
        learners[0].params, *stacked, learners[0].powers,
        np.array([learner.trial for learner in learners], dtype=np.int64), initials, task_values(task, kc),
        task.config.max_steps, kc.substeps, outcomes, lengths,
        np.zeros((kinematics.STATE_SIZE, width)), np.zeros(width), np.zeros((2, width)), np.zeros((3, width)),
        np.zeros(width, dtype=np.int64), np.zeros(width, dtype=np.int64), np.zeros(width, dtype=np.int64),
    )
    for r, learner in enumerate(learners):
        if len(learners) > 1:
            for mine, trained in zip(learner.kernel_arrays()[:-1], stacked, strict=True):
                mine[...] = trained[r]
        learner.trial += n
        learner.after_learning()
    return outcomes, lengths


def _initials(initials: np.ndarray, ndim: int, shape_problem: str) -> np.ndarray:
    initials = np.ascontiguousarray(initials, dtype=np.float64)
    if initials.ndim != ndim or initials.shape[-1] != 2:
        raise ValueError(f"{shape_problem}, not shape {initials.shape}")
    if not np.isfinite(initials).all():
        raise ValueError("initials must be finite angles (radians)")
    return initials
