"""Benchmark of the sweep: fast path vs interface path, and the full sweep's time.

Prints:

1. rig-steps per second on one core for the compiled fast path
   (``icarl.fast.run_fast``) and for the step-by-step interface path
   (``KinematicRig`` + ``Learner.act`` + ``run_trial``), both running the
   same trials (their step counts are checked to agree), and their ratio;
   and both paths' cost per step of each system and case; the cost of
   one arctangent in compiled code (the rig's sensing takes two a step);
   and what passing the learner's constants costs a call from Python;
2. the wall time of a fixed slice of the default sweep: every one of its 54
   cells with ``--slice-runs`` runs instead of 100, on ``--workers`` processes;
3. the projected time of the full default sweep (100 runs per cell) on this
   machine, scaled from that slice.

    python scripts/bench_reproduce.py [--trials 500] [--slice-runs 4] [--workers N]
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from sim.jit import kernel

from icarl.config import SYSTEMS, Config
from icarl.fast import run_fast
from icarl.run import setup
from icarl.sweep import Cell, Settings, SweepStore, default_workers, sweep, warm_up
from icarl.trial import run_trial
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


def per_core_rates(trials: int) -> tuple[float, float, dict[tuple[str, int], tuple[float, float]]]:
    """Steps per CPU second of the fast and the interface path, each running
    the same ``trials`` trials (same seed, so the same trajectories: their
    step counts must agree) of the three systems at size 8 in both cases;
    and (fast, interface) ns per step of each system and case."""
    warm_up_interface()
    fast_time = slow_time = total = 0.0
    each = {}
    for system in SYSTEMS:
        for case in (1, 2):
            config = Config.defaults(system)
            task, learner, rng = setup(system, 8, case, config, 1)
            initials = task.sample_initials(rng, trials)
            t = time.process_time()
            _, lengths = run_fast(learner, task, initials, config.kinematic)
            fast = time.process_time() - t

            task, learner, rng = setup(system, 8, case, config, 1)
            rig = KinematicRig(task, config.kinematic)
            t = time.process_time()
            steps = sum(run_trial(rig, learner, task, task.sample_initial(rng)).steps for _ in range(trials))
            slow = time.process_time() - t
            if steps != lengths.sum():
                raise SystemExit(f"{system} case {case}: the paths disagree ({steps} vs {lengths.sum()} steps)")
            fast_time, slow_time, total = fast_time + fast, slow_time + slow, total + steps
            each[system, case] = (1e9 * fast / steps, 1e9 * slow / steps)
    return total / fast_time, total / slow_time, each


@kernel
def _arctangents(y: np.ndarray, x: np.ndarray, repeats: int) -> float:
    total = 0.0
    for _ in range(repeats):
        for i in range(y.shape[0]):
            total += math.atan2(y[i], x[i])
    return total


def arctangent_ns() -> float:
    """ns per ``math.atan2`` in compiled code, on readings like the rig's:
    the sensing (``sim.kinematics.sense``) takes two per step."""
    rng = np.random.default_rng(0)
    y, x = rng.uniform(-1.0, 1.0, 1024), rng.uniform(0.1, 1.0, 1024)
    _arctangents(y, x, 1)
    repeats = 2000
    t = time.process_time()
    _arctangents(y, x, repeats)
    return 1e9 * (time.process_time() - t) / (repeats * y.shape[0])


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
    parser.add_argument("--slice-runs", type=int, default=4, help="runs per cell in the timed slice (default 4)")
    parser.add_argument("--workers", type=int, default=default_workers(), help="worker processes (default: all cores)")
    parser.add_argument("--trials", type=int, default=500,
                        help="trials per run of the fast/interface comparison, both paths (default 500)")
    args = parser.parse_args()

    warm_up()
    print(f"machine: {os.cpu_count()} CPUs, {args.workers} workers")
    fast, slow, each = per_core_rates(args.trials)
    for (system, case), (fast_ns, slow_ns) in each.items():
        print(f"  {system:8s} size 8 case {case}: fast {fast_ns:4.0f} ns/step, "
              f"interface {slow_ns / 1e3:4.1f} us/step, ratio {slow_ns / fast_ns:3.0f}x")
    print(f"fast path:      {fast / 1e6:8.2f} M rig-steps/s per core ({1e9 / fast:6.0f} ns/step)")
    print(f"interface path: {slow / 1e6:8.4f} M rig-steps/s per core ({1e9 / slow:6.0f} ns/step)")
    print(f"ratio:          {fast / slow:8.0f}x")
    print(f"math.atan2 in compiled code: {arctangent_ns():.1f} ns (sensing takes two per step)")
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
