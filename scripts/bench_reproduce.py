"""Benchmark of the sweep: fast path vs interface path, and the full sweep's time.

Prints:

1. rig-steps per second on one core for the compiled fast path, as a
   sweep's worker runs it (``icarl.fast.run_fast_many``: ``--runs`` runs
   in lockstep), and for the step-by-step interface path (``KinematicRig``
   + ``Learner.act`` + ``run_trial``) on the first of those runs (their step
   counts are checked to agree), and their ratio; and both paths' cost per
   step of each system and case; where the fast path's step goes (the rigs
   and their sensing alone, the learner's step, and the end-of-trial
   learning spread over the trial's steps); the cost of one arctangent in
   compiled code, the C library's and the rig's (its sensing takes two a
   step); and what passing the learner's constants costs a call from
   Python;
2. the wall time of a fixed slice of the default sweep: every one of its 54
   cells with ``--slice-runs`` runs instead of 100, on ``--workers`` processes;
3. the projected time of the full default sweep (100 runs per cell) on this
   machine, scaled from that slice.

    python scripts/bench_reproduce.py [--trials 500] [--runs 50] [--slice-runs 50] [--workers N]
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from sim.jit import kernel, rig_kernel

from icarl.config import SYSTEMS, Config
from icarl.fast import LANES, bang_bang_maps, run_fast_many, task_values
from icarl.learner import learn
from icarl.run import setup
from icarl.sweep import RUNS_PER_JOB, Cell, Settings, SweepStore, default_workers, sweep, warm_up
from icarl.trial import run_trial
from sim import kinematics
from sim.kinematic import KinematicRig

FULL_RUNS = 100
TRIALS = 500


def warm_up_interface() -> None:
    """One interface-path trial per system, so that numba's compile (or cache
    load) of the kernels it calls from Python is not timed."""
    for system in SYSTEMS:
        config = Config.defaults(system)
        task, learner, rng = setup(system, 8, 1, config, 0)
        run_trial(KinematicRig(task, config.kinematic), learner, task, task.sample_initial(rng))


class Recorder:
    """What :func:`icarl.learner.learn` reads and changes (of the winner
    cache, only the counts, which it clears), copied just before each
    trial's learning (``Learner.end_trial`` of the interface path): the
    learning is then timed apart from the steps."""

    ARRAYS = ("w_hitch", "w_goal", "w_grid", "v", "e", "e_time", "log", "counts")

    def __init__(self, learner) -> None:
        self.copies: list[tuple[np.ndarray, ...]] = []
        self.steps: list[int] = []
        self.successes: list[bool] = []
        end_trial = learner.end_trial

        def copying_end_trial(success: bool) -> None:
            self.copies.append(tuple(getattr(learner, name).copy() for name in self.ARRAYS))
            self.steps.append(learner.t)
            self.successes.append(bool(success))
            end_trial(success)

        learner.end_trial = copying_end_trial

    def stacked(self) -> tuple[np.ndarray, ...]:
        return tuple(np.stack([c[i] for c in self.copies]) for i in range(len(self.ARRAYS)))


@kernel
def _learn_from(p, arrays, stacked, steps, successes, first_trial, learning) -> None:
    """Put back each trial's copy and, if ``learning``, learn from it: the
    difference of the two timings is the learning alone."""
    w_hitch, w_goal, w_grid, v, e, e_time, log, cells, counts, powers = arrays
    s_hitch, s_goal, s_grid, s_v, s_e, s_time, s_log, s_counts = stacked
    for k in range(steps.shape[0]):
        w_hitch[:], w_goal[:], w_grid[:], v[:] = s_hitch[k], s_goal[k], s_grid[k], s_v[k]
        e[:], e_time[:], log[:], counts[:] = s_e[k], s_time[k], s_log[k], s_counts[k]
        if learning:
            learn(p, w_hitch, w_goal, w_grid, v, e, e_time, log, cells, counts, powers, steps[k], successes[k],
                  first_trial + k)


@kernel
def _rig_alone(lanes, goals, trailer_length, sensed, steering, values, substeps, periods) -> float:
    """The rigs' periods as ``icarl.fast.run_lanes`` takes them, with no
    learner: ``periods`` calls of ``kinematics.step_lanes`` on every lane,
    steered by the rows of ``steering`` in turn. Its arithmetic has no
    branch, so the steering does not change its cost."""
    left, right = bang_bang_maps(values, substeps)
    total = 0.0
    for k in range(periods):
        kinematics.step_lanes(lanes, steering[k % steering.shape[0]], lanes.shape[1], left, right, substeps,
                              goals, trailer_length, sensed)
        total += sensed[0, 0]
    return total


def _batch(system: str, case: int, trials: int, runs: int):
    """(task, learners, initials) of ``runs`` runs at size 8, seeds 1.. (run
    0 is the interface path's seed-1 run)."""
    config = Config.defaults(system)
    made = [setup(system, 8, case, config, seed) for seed in range(1, runs + 1)]
    task = made[0][0]
    initials = np.stack([task.sample_initials(rng, trials) for _, _, rng in made])
    return task, [learner for _, learner, _ in made], initials


def per_core_rates(trials: int, runs: int) -> tuple[float, float, dict]:
    """Steps per CPU second of the fast and the interface path, and (fast,
    interface) ns per step of each system and case, at size 8: the fast path
    as a sweep's worker runs it, ``runs`` runs in lockstep
    (``run_fast_many``), the interface path one rig at a time on the first
    of them (same seed, so the same trajectories: their step counts must
    agree)."""
    warm_up_interface()
    fast_time = slow_time = fast_total = slow_total = 0.0
    each = {}
    for system in SYSTEMS:
        for case in (1, 2):
            config = Config.defaults(system)
            task, learners, initials = _batch(system, case, trials, runs)
            t = time.process_time()
            _, lengths = run_fast_many(learners, task, initials, config.kinematic)
            fast = time.process_time() - t

            task, learner, rng = setup(system, 8, case, config, 1)
            rig = KinematicRig(task, config.kinematic)
            t = time.process_time()
            each_steps = [run_trial(rig, learner, task, task.sample_initial(rng)).steps for _ in range(trials)]
            slow = time.process_time() - t
            steps = sum(each_steps)
            if each_steps != lengths[0].tolist():
                raise SystemExit(f"{system} case {case}: the paths disagree ({steps} vs {lengths[0].sum()} steps)")
            fast_time, slow_time = fast_time + fast, slow_time + slow
            fast_total, slow_total = fast_total + lengths.sum(), slow_total + steps
            each[system, case] = (1e9 * fast / lengths.sum(), 1e9 * slow / steps)
    return fast_total / fast_time, slow_total / slow_time, each


def best_seconds(runs: dict, repeats: int = 7) -> dict:
    """The least CPU time of ``repeats`` calls ``run(repeat)`` of each of
    ``runs`` (name: run), their calls taken in turn so that they meet the
    same moments of this shared machine: its noise only adds."""
    best = dict.fromkeys(runs, math.inf)
    for repeat in range(repeats):
        for name, run in runs.items():
            started = time.process_time()
            run(repeat)
            best[name] = min(best[name], time.process_time() - started)
    return best


def step_parts(trials: int, runs: int) -> dict[tuple[str, int], tuple[float, float, float]]:
    """Where the fast path's step goes, for the runs of :func:`per_core_rates`:
    (rig and sensing, learner's step, end-of-trial learning) in ns per step
    of each system and case, from the best of seven timings of each of: the
    whole (``run_fast_many``); the learning, from copies taken before it in
    a run of the interface path on the first run's trials (less the time to
    put the copies back), per step of that run; and the rigs alone, every
    lane busy, per lane-step. The learner's step (with the lanes'
    bookkeeping) is what is left."""
    parts = {}
    rng = np.random.default_rng(0)
    steering = rng.choice([-1.0, 1.0], (4096, LANES))
    for system in SYSTEMS:
        for case in (1, 2):
            config = Config.defaults(system)
            batches = [_batch(system, case, trials, runs) for _ in range(7)]

            task, learner, initial_rng = setup(system, 8, case, config, 1)
            rig = KinematicRig(task, config.kinematic)
            recorder = Recorder(learner)
            for _ in range(trials):
                run_trial(rig, learner, task, task.sample_initial(initial_rng))
            arrays, stacked = learner.kernel_arrays(), recorder.stacked()
            lengths, successes = np.array(recorder.steps), np.array(recorder.successes)
            check_task, check_learners, check_initials = _batch(system, case, trials, runs)
            _, fast_lengths = run_fast_many(check_learners, check_task, check_initials, config.kinematic)
            if fast_lengths[0].tolist() != lengths.tolist():
                raise SystemExit(f"{system} case {case}: the recorded trials are not the fast path's")
            values, steps = task_values(task, config.kinematic), int(fast_lengths.sum())
            lanes, goals = np.zeros((kinematics.STATE_SIZE, LANES)), np.zeros((2, LANES))
            state = np.zeros(kinematics.STATE_SIZE)
            for i in range(LANES):
                goals[:, i] = kinematics.place(state, *check_initials[0, i % trials],
                                               task.config.start_distance, config.kinematic.trailer_length)
                lanes[:, i] = state
            periods = max(1, steps // LANES)
            best = best_seconds({
                "whole": lambda r: run_fast_many(batches[r][1], batches[r][0], batches[r][2], config.kinematic),
                "learn": lambda r: _learn_from(learner.params, arrays, stacked, lengths, successes, 0, True),
                "restore": lambda r: _learn_from(learner.params, arrays, stacked, lengths, successes, 0, False),
                "rig": lambda r: _rig_alone(lanes, goals, config.kinematic.trailer_length, np.zeros((3, LANES)),
                                            steering, values, config.kinematic.substeps, periods),
            })
            rig_ns = 1e9 * best["rig"] / (periods * LANES)
            learn_ns = 1e9 * max(best["learn"] - best["restore"], 0.0) / lengths.sum()
            parts[system, case] = (rig_ns, 1e9 * best["whole"] / steps - learn_ns - rig_ns, learn_ns)
    return parts


@kernel
def _library_arctangents(y: np.ndarray, x: np.ndarray, out: np.ndarray, repeats: int) -> None:
    for _ in range(repeats):
        for i in range(y.shape[0]):
            out[i] = math.atan2(y[i], x[i])


@rig_kernel
def _lane_arctangents(y: np.ndarray, x: np.ndarray, out: np.ndarray, repeats: int) -> None:
    for _ in range(repeats):
        for i in range(y.shape[0]):
            out[i] = kinematics.arctan2(y[i], x[i])


def arctangent_ns() -> tuple[float, float]:
    """ns per arctangent in compiled code, on readings like the rig's (the
    sensing takes two per step): the C library's ``math.atan2``, one call a
    lane, and ``sim.kinematics.arctan2`` over lanes, as ``step_lanes``
    takes it (``LANES`` of them at a time)."""
    rng = np.random.default_rng(0)
    y, x = rng.uniform(-1.0, 1.0, LANES), rng.uniform(0.1, 1.0, LANES)
    out = np.zeros(LANES)
    repeats = 100_000
    times = []
    for fn in (_library_arctangents, _lane_arctangents):
        fn(y, x, out, 1)
        t = time.process_time()
        fn(y, x, out, repeats)
        times.append(1e9 * (time.process_time() - t) / (repeats * LANES))
    return times[0], times[1]


@kernel
def _takes_params(p) -> int:
    return p.size


@kernel
def _takes_int(n: int) -> int:
    return n


def params_call_us() -> float:
    """µs that passing the learner's constants (``icarl.learner.Params``, 23
    fields) adds to a call from Python of a compiled kernel, as every
    interface-path step's ``Learner.act`` makes: numba types the named tuple
    at each call. The difference of two calls that do nothing else."""
    _, learner, _ = setup("indexed", 8, 1, Config.defaults("indexed"), 0)
    p = learner.params
    _takes_params(p), _takes_int(8)
    calls = 50000

    def per_call(fn, arg) -> float:
        t = time.perf_counter()
        for _ in range(calls):
            fn(arg)
        return (time.perf_counter() - t) / calls

    return 1e6 * (per_call(_takes_params, p) - per_call(_takes_int, 8))


def sweep_slice(runs: int, workers: int) -> tuple[float, int]:
    cells = [Cell(c, s, n) for c in (1, 2) for s in SYSTEMS for n in range(2, 11)]
    settings = Settings(runs, TRIALS, 12345, {s: Config.defaults(s) for s in SYSTEMS})
    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        results = sweep(SweepStore(Path(tmp)), cells, settings, workers, progress=False)
        wall = time.perf_counter() - started
    return wall, int(sum(int(r.lengths.sum()) for r in results))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--slice-runs", type=int, default=RUNS_PER_JOB,
                        help=f"runs per cell in the timed slice (default {RUNS_PER_JOB}, one job of a sweep's)")
    parser.add_argument("--workers", type=int, default=default_workers(), help="worker processes (default: all cores)")
    parser.add_argument("--trials", type=int, default=500,
                        help="trials per run of the fast/interface comparison, both paths (default 500)")
    parser.add_argument("--runs", type=int, default=RUNS_PER_JOB,
                        help=f"runs in lockstep on the fast path (default {RUNS_PER_JOB}, as a sweep's worker takes "
                             "them); the interface path runs the first")
    args = parser.parse_args()

    warm_up()
    print(f"machine: {os.cpu_count()} CPUs, {args.workers} workers")
    fast, slow, each = per_core_rates(args.trials, args.runs)
    for (system, case), (fast_ns, slow_ns) in each.items():
        print(f"  {system:8s} size 8 case {case}: fast {fast_ns:4.0f} ns/step, "
              f"interface {slow_ns / 1e3:4.1f} us/step, ratio {slow_ns / fast_ns:3.0f}x")
    print(f"fast path:      {fast / 1e6:8.2f} M rig-steps/s per core ({1e9 / fast:6.0f} ns/step)")
    print(f"interface path: {slow / 1e6:8.4f} M rig-steps/s per core ({1e9 / slow:6.0f} ns/step)")
    print(f"ratio:          {fast / slow:8.0f}x")
    print(f"where a fast-path step goes (ns, best of seven timings each; the learning timed from copies "
          f"taken before it on the first run, the rigs alone with all {LANES} lanes busy, the learner's step "
          "what is left):")
    parts = step_parts(args.trials, args.runs)
    for (system, case), (rig_ns, step_ns, learn_ns) in parts.items():
        print(f"  {system:8s} size 8 case {case}: rig and sensing {rig_ns:4.0f} + learner's step {step_ns:4.0f} "
              f"+ end-of-trial learning {learn_ns:4.0f} = {rig_ns + step_ns + learn_ns:4.0f}"
              + (" (below 0: a part was timed under other load; rerun)" if step_ns < 0 else ""))
    rig_ns = min(r for r, _, _ in parts.values())
    print(f"  the 100x target asks for {1e9 / slow / 100:.0f} ns per fast-path step at this interface path's speed; "
          f"the rig and sensing alone take {rig_ns:.0f}")
    library, lanes = arctangent_ns()
    print(f"arctangent in compiled code (sensing takes two per step): math.atan2 {library:.1f} ns, "
          f"sim.kinematics.arctan2 over {LANES} lanes {lanes:.1f} ns per lane")
    print(f"passing the learner's 23 constants to a kernel from Python: {params_call_us():.2f} us per call "
          "(each interface step's Learner.act makes one)")

    wall, steps = sweep_slice(args.slice_runs, args.workers)
    trials = 54 * args.slice_runs * TRIALS
    print(f"slice: 54 cells x {args.slice_runs} runs x {TRIALS} trials = {trials} trials, {steps / 1e6:.1f} M steps "
          f"in {wall:.1f} s wall ({steps / wall / 1e6:.1f} M steps/s)")
    scale = FULL_RUNS / args.slice_runs
    print(f"projected full default sweep (54 cells x {FULL_RUNS} runs x {TRIALS} trials, "
          f"~{steps * scale / 1e9:.2f} G steps): {wall * scale:.0f} s = {wall * scale / 60:.1f} min")


if __name__ == "__main__":
    main()
